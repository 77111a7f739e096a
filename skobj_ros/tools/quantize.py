"""
``python -m skobj_ros quantize --model CHECKPOINT --data ANNOTATIONS.pkl``: its int8 model.

Calibrates on encoded windows of the data's train split, scores fp32
against int8 on its held-out split (top-1 agreement, mAcc of both) and
writes ``<checkpoint>.int8.onnx`` beside the checkpoint with those figures
and the checkpoint id in its ``metadata_props``, where the node finds it
(:func:`~skobj_ros.backends.quantize.find_int8`).  The work is
:func:`skobj_ros.training.quantize.quantize_checkpoint`'s; this is its
command line.
"""

import sys
from typing import Optional, Sequence

from skobj_ros.backends.quantize import CALIBRATION_WINDOWS, MIN_AGREEMENT
from skobj_ros.cli import aliased_argument, command_parser, positional_alias
from skobj_ros.datasets.annotations import DataError
from skobj_ros.networks.checkpoint import CheckpointError
from skobj_ros.training.quantize import quantize_checkpoint


def _pct(value: Optional[float]) -> str:
    return '-' if value is None else f'{100 * value:.1f} %'


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``python -m skobj_ros quantize --model CHECKPOINT --data ANNOTATIONS.pkl``."""
    parser = command_parser(
        'quantize',
        description='Post-training int8 quantization of a checkpoint, calibrated on encoded '
                    'windows of the train split, scored (top-1 agreement with fp32, mAcc) on '
                    'the held-out split; writes CHECKPOINT.int8.onnx, which the node uses '
                    'under backend auto (allow_int8) when agreement >= 99 %.')
    aliased_argument(parser, 'checkpoint', '--model', 'checkpoint (.safetensors)')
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
    args.checkpoint = positional_alias(parser, args, 'checkpoint', '--model', 'checkpoint')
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
