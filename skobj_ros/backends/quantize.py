"""
int8: post-training static quantization of the exported network, calibrated on encoded windows.

ONNX Runtime's static quantizer (``onnxruntime.quantization``) writes a QDQ
model: int8 weights per output channel (symmetric), uint8 activations with
ranges from min/max over the calibration windows, the classifier left in
fp32. The same file runs in both peer runtimes (OpenVINO turns the QDQ
pairs into its own int8 kernels); OpenVINO ran it faster here (bundled
PC3D, same run: 13.3 vs 18.8 ms), so the ``int8`` backend is OpenVINO. It
needs no package beyond the runtimes already pinned (NNCF would add scipy,
scikit-learn and eight more packages for the same QDQ result).

PC3D is quantized behind the sparse stem (the ``after_stem`` export): the
stem stays the fp32 sparse kernel, everything after it runs int8.

``quantize CHECKPOINT --data ANNOTATIONS.pkl`` calibrates on windows of the
data's train split, scores fp32 against int8 on its held-out split (top-1
agreement, mAcc of both) and writes ``<checkpoint>.int8.onnx`` beside the
checkpoint, with those figures and the checkpoint id in its
``metadata_props``. The node finds that file at configure time
(:func:`find_int8`), so int8 costs nothing at start-up, and refuses it in
``auto`` when its agreement is below :data:`MIN_AGREEMENT` or it belongs to
other weights.
"""

import json
import os
from pathlib import Path
import sys
import tempfile
import time

import numpy as np
from skobj_ros.backends.onnx_export import cached_export, INPUT, read_metadata, with_metadata
from skobj_ros.networks.checkfile import beside, write_atomic
import torch

#: ``auto`` refuses an int8 model whose top-1 agreement with fp32 (held-out) is below this.
MIN_AGREEMENT = 0.99
#: Calibration windows by default (held-out agreement on the bundled PC3D: 99.0-99.7 % with
#: 64 depending on which 64, 99.7 % with 128).
CALIBRATION_WINDOWS = 128
SUFFIX = '.int8.onnx'


def int8_path(checkpoint_path):
    """Return where the int8 model of a checkpoint lives: ``<stem>.int8.onnx`` beside it."""
    return beside(checkpoint_path, SUFFIX)


def find_int8(checkpoint_path, checkpoint_id, min_agreement=MIN_AGREEMENT):
    """
    Return ``(path, None)`` of the usable int8 model of a checkpoint, else ``(None, reason)``.

    Usable: the file exists, was made from these weights (its
    ``checkpoint_id``), and its held-out top-1 agreement is at least
    ``min_agreement`` (``auto``'s :data:`MIN_AGREEMENT`).
    """
    if not checkpoint_path:
        return None, 'no checkpoint path'
    path = int8_path(checkpoint_path)
    if not path.is_file():
        return None, f'no int8 model ({path.name}; make one with: python -m skobj_ros quantize)'
    try:
        props = read_metadata(path)
    except Exception as exc:  # noqa: BLE001 - an unreadable file is a reason, not a crash
        return None, f'{path.name} is unreadable ({type(exc).__name__})'
    if props.get('checkpoint_id') != checkpoint_id:
        return None, (f'{path.name} was made from {props.get("checkpoint_id")}, not '
                      f'{checkpoint_id}')
    agreement = float(props.get('top1_agreement', 'nan'))
    if not agreement >= min_agreement:
        return None, (f'{path.name}: top-1 agreement with fp32 {100 * agreement:.1f} % < '
                      f'{100 * min_agreement:.0f} %')
    return path, None


class _Reader:
    """ONNX Runtime's CalibrationDataReader over a list of inputs ``[1, ...]``."""

    def __init__(self, inputs):
        self._inputs = iter(inputs)

    def get_next(self):
        x = next(self._inputs, None)
        return None if x is None else {INPUT: np.ascontiguousarray(x, np.float32)}

    def rewind(self):  # noqa: D102 - part of ORT's reader interface
        pass


def part_inputs(backend, windows):
    """Return what ``backend``'s engine takes for each window (the stem output for PC3D)."""
    out = []
    with torch.inference_mode():
        for w in windows:
            x = torch.from_numpy(np.ascontiguousarray(w, np.float32))[None]
            out.append(backend._front(x, (1,) + tuple(w.shape)).numpy().copy())
    return out


def quantize_onnx(fp32_path, inputs):
    """Return the QDQ int8 model (bytes) of an fp32 export calibrated on ``inputs``."""
    from onnxruntime.quantization import (CalibrationMethod, quant_pre_process, QuantFormat,
                                          quantize_static, QuantType)
    with tempfile.TemporaryDirectory(prefix='skobj_int8_') as tmp:
        pre = os.path.join(tmp, 'pre.onnx')
        out = os.path.join(tmp, 'int8.onnx')
        quant_pre_process(str(fp32_path), pre, skip_symbolic_shape=True)
        import onnx
        # The classifier stays fp32: a fraction of a percent of the work, and the one layer
        # whose error goes straight into the ranking (measured on the bundled PC3D, 300
        # held-out windows: top-1 agreement 99.0 % with it in int8, 99.7 % without).
        head = [n.name for n in onnx.load(pre).graph.node if n.op_type in ('Gemm', 'MatMul')]
        quantize_static(pre, out, _Reader(inputs), quant_format=QuantFormat.QDQ,
                        per_channel=True, activation_type=QuantType.QUInt8,
                        weight_type=QuantType.QInt8, calibrate_method=CalibrationMethod.MinMax,
                        nodes_to_exclude=head,
                        # No CalibMaxIntermediateOutputs: the MinMax calibrator keeps only
                        # per-tensor minima / maxima per window (ReduceMin / ReduceMax outputs),
                        # and in ORT 1.32 that option drops the windows before the last chunk.
                        extra_options={'WeightSymmetric': True, 'ActivationSymmetric': False})
        return Path(out).read_bytes()


def compare(fp32, int8, windows, labels, class_names):
    """Return top-1 agreement of ``int8`` with ``fp32`` and the mAcc of both on ``windows``."""
    from skobj_ros.training.metrics import summarize
    a = np.array([fp32.logits(w).argmax() for w in windows])
    b = np.array([int8.logits(w).argmax() for w in windows])
    labels = np.asarray(labels, np.int64)
    return {'top1_agreement': float(np.mean(a == b)), 'windows': len(windows),
            'macc_fp32': summarize(labels, a, class_names)['mAcc'],
            'macc_int8': summarize(labels, b, class_names)['mAcc']}


def _encode(meta, clips):
    from skobj_ros.encoding import pipeline_for
    pipeline = pipeline_for(meta)
    return [pipeline(dict(c))['imgs'] for c in clips]


def quantize_model(model, meta, calibration, held_out=None, labels=None, engine='openvino',
                   stem=None):
    """
    Quantize ``model``; return ``(int8 bytes, figures)`` (figures: agreement, mAcc, timing).

    ``calibration`` and ``held_out`` are encoded windows; the figures compare
    fp32 and int8 on ``held_out`` (with ``labels`` for mAcc) in ``engine``.
    """
    from skobj_ros.backends.peers import PEER_ENGINES
    shape = tuple(calibration[0].shape)
    t0 = time.perf_counter()
    fp32 = PEER_ENGINES[engine](model, input_shape=shape, stem=stem)
    inputs = part_inputs(fp32, calibration)
    data = quantize_onnx(cached_export(model, shape, fp32.part), inputs)
    figures = {'part': fp32.part, 'precision': 'int8', 'calibration_windows': len(calibration),
               'quantize_s': round(time.perf_counter() - t0, 1)}
    if held_out:
        with tempfile.TemporaryDirectory(prefix='skobj_int8_') as tmp:
            path = Path(tmp) / 'm.int8.onnx'
            path.write_bytes(with_metadata(data, {'part': fp32.part, 'precision': 'int8'}))
            int8 = PEER_ENGINES[engine](model, input_shape=shape, onnx_path=path, stem=stem)
            labels = labels if labels is not None else [0] * len(held_out)
            figures.update(compare(fp32, int8, held_out, labels, meta.class_names))
    return data, figures


def quantize_checkpoint(checkpoint, data_path, out=None, count=CALIBRATION_WINDOWS,
                        calibration_split='train', held_out_split='test', held_out_count=None,
                        engine='openvino', log=print):
    """Run ``quantize`` on a checkpoint file; write the int8 model; return its figures."""
    from skobj_ros.datasets.annotations import load_annotations, split_clips
    from skobj_ros.networks.checkpoint import load_checkpoint
    from skobj_ros.training.evaluate import file_sha256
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
    blob, figures = quantize_model(model, meta, _encode(meta, cal), _encode(meta, held),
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


def main(argv=None):
    """Run ``python -m skobj_ros quantize CHECKPOINT --data ANNOTATIONS.pkl``."""
    from skobj_ros.cli import command_parser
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
    from skobj_ros.datasets.annotations import DataError
    from skobj_ros.networks.checkpoint import CheckpointError
    try:
        f = quantize_checkpoint(args.checkpoint, args.data, args.out, args.windows,
                                args.calibration_split, args.held_out_split,
                                args.held_out_windows, args.engine,
                                log=lambda s: print(s, file=sys.stderr))
    except (CheckpointError, DataError, OSError, ValueError) as exc:
        print(f'quantize: {exc}', file=sys.stderr)
        return 2

    def pct(v):
        return '-' if v is None else f'{100 * v:.1f} %'
    verdict = 'usable by auto' if f['top1_agreement'] >= MIN_AGREEMENT else \
        f'NOT used by auto (< {100 * MIN_AGREEMENT:.0f} %)'
    print(f'wrote {f["out"]} ({f["bytes"] / 1e6:.2f} MB, {f["part"]}, {f["quantize_s"]} s); '
          f'held-out {f["windows"]} windows: top-1 agreement with fp32 '
          f'{pct(f["top1_agreement"])}, mAcc fp32 {pct(f["macc_fp32"])} int8 '
          f'{pct(f["macc_int8"])}; {verdict}')
    return 0
