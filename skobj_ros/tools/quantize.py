"""
``python -m skobj_ros quantize CHECKPOINT --data ANNOTATIONS.pkl``: the checkpoint's int8 model.

Calibrates on encoded windows of the data's train split, scores fp32
against int8 on its held-out split (top-1 agreement, mAcc of both) and
writes ``<checkpoint>.int8.onnx`` beside the checkpoint with those figures
and the checkpoint id in its ``metadata_props``, where the node finds it
(:func:`~skobj_ros.backends.quantize.find_int8`).  The quantization itself
is the engines' (:mod:`skobj_ros.backends.quantize`); this command reads the
files.
"""

import json
from pathlib import Path
import sys
from typing import Any, Callable, Dict, Optional, Sequence, Union

import numpy as np
from skobj_ros.backends.onnx_export import with_metadata
from skobj_ros.backends.quantize import (CALIBRATION_WINDOWS, encode_windows, int8_path,
                                         MIN_AGREEMENT, quantize_model)
from skobj_ros.cli import command_parser
from skobj_ros.datasets.annotations import DataError, load_annotations, split_clips
from skobj_ros.networks.checkfile import write_atomic
from skobj_ros.networks.checkpoint import CheckpointError, load_checkpoint
from skobj_ros.training.evaluate import file_sha256


def quantize_checkpoint(checkpoint: Union[str, Path], data_path: Union[str, Path],
                        out: Optional[Union[str, Path]] = None, count: int = CALIBRATION_WINDOWS,
                        calibration_split: str = 'train', held_out_split: str = 'test',
                        held_out_count: Optional[int] = None, engine: str = 'openvino',
                        log: Callable[[str], Any] = print) -> Dict[str, Any]:
    """Run ``quantize`` on a checkpoint file; write the int8 model; return its figures."""
    model, meta, checkpoint_id = load_checkpoint(checkpoint)
    data = load_annotations(data_path)
    rng = np.random.default_rng(0)
    cal = split_clips(data, calibration_split)
    cal = [cal[i] for i in sorted(rng.choice(len(cal), min(count, len(cal)), replace=False))]
    held = split_clips(data, held_out_split)
    if held_out_count:
        held = held[:held_out_count]
    log(f'quantize: encoding {len(cal)} calibration windows ({calibration_split}) and '
        f'{len(held)} held-out windows ({held_out_split}) ...')
    blob, figures = quantize_model(model, meta, encode_windows(meta, cal),
                                   encode_windows(meta, held),
                                   [int(c['label']) for c in held], engine)
    figures.update(checkpoint_id=checkpoint_id, engine=engine,
                   calibration=json.dumps({'data': Path(data_path).name,
                                           'sha256': file_sha256(data_path),
                                           'split': calibration_split, 'windows': len(cal)}),
                   held_out_split=held_out_split)
    out = Path(out) if out else int8_path(checkpoint)
    write_atomic(out, with_metadata(blob, {k: v if isinstance(v, str) else json.dumps(v)
                                           for k, v in figures.items()}))
    figures['out'] = str(out)
    figures['bytes'] = out.stat().st_size
    return figures


def _pct(value: Optional[float]) -> str:
    return '-' if value is None else f'{100 * value:.1f} %'


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``python -m skobj_ros quantize CHECKPOINT --data ANNOTATIONS.pkl``."""
    parser = command_parser(
        'quantize',
        description='Post-training int8 quantization of a checkpoint, calibrated on encoded '
                    'windows of the train split, scored (top-1 agreement with fp32, mAcc) on '
                    'the held-out split; writes CHECKPOINT.int8.onnx, which the node uses '
                    'under backend auto (allow_int8) when agreement >= 99 %.')
    parser.add_argument('checkpoint', help='checkpoint (.safetensors)')
    parser.add_argument('--data', required=True, help='annotation pickle (trusted files only)')
    parser.add_argument('--out', help='output (default: <checkpoint>.int8.onnx beside it)')
    parser.add_argument('--windows', type=int, default=CALIBRATION_WINDOWS,
                        help=f'calibration windows (default {CALIBRATION_WINDOWS})')
    parser.add_argument('--calibration-split', default='train')
    parser.add_argument('--held-out-split', default='test')
    parser.add_argument('--held-out-windows', type=int, help='at most this many held-out clips')
    parser.add_argument('--engine', choices=('openvino', 'onnxruntime'), default='openvino',
                        help='runtime that scores fp32 against int8 (default openvino)')
    args = parser.parse_args(argv)
    try:
        f = quantize_checkpoint(args.checkpoint, args.data, args.out, args.windows,
                                args.calibration_split, args.held_out_split,
                                args.held_out_windows, args.engine,
                                log=lambda s: print(s, file=sys.stderr))
    except (CheckpointError, DataError, OSError, ValueError) as exc:
        print(f'quantize: {exc}', file=sys.stderr)
        return 2
    verdict = 'usable by auto' if f['top1_agreement'] >= MIN_AGREEMENT else \
        f'NOT used by auto (< {100 * MIN_AGREEMENT:.0f} %)'
    print(f'wrote {f["out"]} ({f["bytes"] / 1e6:.2f} MB, {f["part"]}, {f["quantize_s"]} s); '
          f'held-out {f["windows"]} windows: top-1 agreement with fp32 '
          f'{_pct(f["top1_agreement"])}, mAcc fp32 {_pct(f["macc_fp32"])} int8 '
          f'{_pct(f["macc_int8"])}; {verdict}')
    return 0
