"""
A checkpoint's int8 model from data: calibrate, score against fp32, write the file.

The engines quantize an export (:mod:`skobj_ros.backends.quantize`: the
QDQ pass, where the node finds the file); this module feeds them encoded
windows of an annotation file and scores the result (top-1 agreement with
fp32, the mAcc of both: :mod:`skobj_ros.training.metrics`), which the
engines must not import.  ``quantize`` (:mod:`skobj_ros.tools.quantize`)
and the bench run it.
"""

import json
from pathlib import Path
import tempfile
import time
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import ArrayLike
from skobj_ros.backends.base import Backend
from skobj_ros.backends.onnx_export import cached_export, with_metadata
from skobj_ros.backends.peers import PEER_ENGINES
from skobj_ros.backends.quantize import CALIBRATION_WINDOWS, int8_path, part_inputs, quantize_onnx
from skobj_ros.datasets.annotations import load_annotations, split_clips
from skobj_ros.encoding.factory import pipeline_for
from skobj_ros.networks.checkfile import write_atomic
from skobj_ros.networks.checkpoint import load_checkpoint, ModelMeta
from skobj_ros.training.evaluate import file_sha256
from skobj_ros.training.metrics import summarize
from torch import nn


def compare(fp32: Backend, int8: Backend, windows: Sequence[np.ndarray], labels: ArrayLike,
            class_names: Sequence[str]) -> Dict[str, Any]:
    """Return top-1 agreement of ``int8`` with ``fp32`` and the mAcc of both on ``windows``."""
    a = np.array([fp32.logits(w).argmax() for w in windows])
    b = np.array([int8.logits(w).argmax() for w in windows])
    labels = np.asarray(labels, np.int64)
    return {'top1_agreement': float(np.mean(a == b)), 'windows': len(windows),
            'macc_fp32': summarize(labels, a, class_names)['mAcc'],
            'macc_int8': summarize(labels, b, class_names)['mAcc']}


def encode_windows(meta: ModelMeta, clips: Iterable[Dict[str, Any]]) -> List[np.ndarray]:
    """Return the encoded windows of ``clips`` through ``meta``'s encoder (one each)."""
    pipeline = pipeline_for(meta)
    return [pipeline(dict(c))['imgs'] for c in clips]


def quantize_model(model: nn.Module, meta: ModelMeta, calibration: Sequence[np.ndarray],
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
