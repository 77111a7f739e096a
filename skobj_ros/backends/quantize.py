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

``quantize --model CHECKPOINT --data ANNOTATIONS.pkl`` (the command,
:mod:`skobj_ros.tools.quantize`, over :mod:`skobj_ros.training.quantize`,
which feeds this module encoded windows) calibrates on windows of the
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
from typing import Dict, Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np
from skobj_ros.backends.onnx_export import INPUT, read_metadata
from skobj_ros.backends.peers import PeerBackend
from skobj_ros.networks.checkfile import beside
import torch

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
