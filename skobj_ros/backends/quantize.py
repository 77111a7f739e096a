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

``quantize CHECKPOINT --data ANNOTATIONS.pkl`` (the command:
:mod:`skobj_ros.tools.quantize`) calibrates on windows of the
data's train split, scores fp32 against int8 on its held-out split (top-1
agreement, mAcc of both) and writes ``<checkpoint>.int8.onnx`` beside the
checkpoint, with those figures and the checkpoint id in its
``metadata_props``. The node finds that file at configure time
(:func:`find_int8`), so int8 costs nothing at start-up, and refuses it in
``auto`` when its agreement is below :data:`MIN_AGREEMENT` or it belongs to
other weights.
"""

import os
from pathlib import Path
import tempfile
import time
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple, TYPE_CHECKING, Union

import numpy as np
from numpy.typing import ArrayLike
from skobj_ros.backends.base import Backend
from skobj_ros.backends.onnx_export import cached_export, INPUT, read_metadata, with_metadata
from skobj_ros.backends.peers import PEER_ENGINES, PeerBackend
from skobj_ros.encoding.factory import pipeline_for
from skobj_ros.networks.checkfile import beside
from skobj_ros.training.metrics import summarize
import torch
from torch import nn

if TYPE_CHECKING:  # types only: networks.checkpoint reads the family registry, which loads this
    from skobj_ros.networks.checkpoint import ModelMeta

#: ``auto`` refuses an int8 model whose top-1 agreement with fp32 (held-out) is below this.
MIN_AGREEMENT = 0.99
#: Calibration windows by default (held-out agreement on the bundled PC3D: 99.0-99.7 % with
#: 64 depending on which 64, 99.7 % with 128).
CALIBRATION_WINDOWS = 128
SUFFIX = '.int8.onnx'


def int8_path(checkpoint_path: Union[str, Path]) -> Path:
    """Return where the int8 model of a checkpoint lives: ``<stem>.int8.onnx`` beside it."""
    return beside(checkpoint_path, SUFFIX)


def find_int8(checkpoint_path: Optional[Union[str, Path]], checkpoint_id: Optional[str],
              min_agreement: float = MIN_AGREEMENT) -> Tuple[Optional[Path], Optional[str]]:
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

    def __init__(self, inputs: Iterable[np.ndarray]) -> None:
        self._inputs = iter(inputs)

    def get_next(self) -> Optional[Dict[str, np.ndarray]]:
        x = next(self._inputs, None)
        return None if x is None else {INPUT: np.ascontiguousarray(x, np.float32)}

    def rewind(self) -> None:  # noqa: D102 - part of ORT's reader interface
        pass


def part_inputs(backend: PeerBackend, windows: Sequence[np.ndarray]) -> List[np.ndarray]:
    """Return what ``backend``'s engine takes for each window (the stem output for PC3D)."""
    out = []
    with torch.inference_mode():
        for w in windows:
            x = torch.from_numpy(np.ascontiguousarray(w, np.float32))[None]
            out.append(backend._front(x, (1,) + tuple(w.shape)).numpy().copy())
    return out


def quantize_onnx(fp32_path: Union[str, Path], inputs: Sequence[np.ndarray]) -> bytes:
    """Return the QDQ int8 model (bytes) of an fp32 export calibrated on ``inputs``."""
    # The quantizer and onnx: optional and heavy, loaded only when a model is quantized.
    import onnx
    from onnxruntime.quantization import (CalibrationMethod, quant_pre_process, QuantFormat,
                                          quantize_static, QuantType)
    with tempfile.TemporaryDirectory(prefix='skobj_int8_') as tmp:
        pre = os.path.join(tmp, 'pre.onnx')
        out = os.path.join(tmp, 'int8.onnx')
        quant_pre_process(str(fp32_path), pre, skip_symbolic_shape=True)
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


def compare(fp32: Backend, int8: Backend, windows: Sequence[np.ndarray], labels: ArrayLike,
            class_names: Sequence[str]) -> Dict[str, Any]:
    """Return top-1 agreement of ``int8`` with ``fp32`` and the mAcc of both on ``windows``."""
    a = np.array([fp32.logits(w).argmax() for w in windows])
    b = np.array([int8.logits(w).argmax() for w in windows])
    labels = np.asarray(labels, np.int64)
    return {'top1_agreement': float(np.mean(a == b)), 'windows': len(windows),
            'macc_fp32': summarize(labels, a, class_names)['mAcc'],
            'macc_int8': summarize(labels, b, class_names)['mAcc']}


def encode_windows(meta: 'ModelMeta', clips: Iterable[Dict[str, Any]]) -> List[np.ndarray]:
    """Return the encoded windows of ``clips`` through ``meta``'s encoder (one each)."""
    pipeline = pipeline_for(meta)
    return [pipeline(dict(c))['imgs'] for c in clips]


def quantize_model(model: nn.Module, meta: 'ModelMeta', calibration: Sequence[np.ndarray],
                   held_out: Optional[Sequence[np.ndarray]] = None,
                   labels: Optional[ArrayLike] = None, engine: str = 'openvino',
                   stem: Optional[str] = None) -> Tuple[bytes, Dict[str, Any]]:
    """
    Quantize ``model``; return ``(int8 bytes, figures)`` (figures: agreement, mAcc, timing).

    ``calibration`` and ``held_out`` are encoded windows; the figures compare
    fp32 and int8 on ``held_out`` (with ``labels`` for mAcc) in ``engine``.
    """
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
