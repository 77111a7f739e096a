"""
ONNX export of a checkpoint's network: the file users take elsewhere, and the peer engines' input.

One exporter for both families: ``torch.onnx.export``'s classic
(TorchScript) path at opset :data:`OPSET`, batch dimension dynamic, the
checkpoint's metadata (model type, classes, encoder settings, the whole
:class:`~skobj_ros.networks.checkpoint.ModelMeta`) in the model's
``metadata_props`` so a consumer can encode windows the way the network
was trained. The classic exporter exports both networks as they are (the
dynamo exporter needs ``onnxscript`` and adds nothing here).

Two parts of a network can be exported (:data:`PARTS`): ``full`` (window
in, logits out) and, for PC3D, ``after_stem``: everything after the stem's
max pool, taking the stem output in the layout the sparse stem kernel
writes (``[N, T, H, W, C]``, channels last), so the peer engines can run
behind the sparse stem (:mod:`skobj_ros.backends.peers`).

Export costs seconds (10-15 s for the bundled PC3D on a loaded 2-core
machine), so the peer engines keep exported files in a cache keyed by the
weights' hash (:func:`cached_export`); ``export-onnx``
(:mod:`skobj_ros.tools.export_onnx`) writes a file atomically after
checking it against eager on a real encoded window (:func:`check_export`).
"""

import hashlib
import io
import json
import os
from pathlib import Path
from typing import Any, Dict, Optional, Sequence, Tuple, TYPE_CHECKING, Union
import warnings

import numpy as np
from numpy.typing import ArrayLike
from skobj_ros.networks.checkfile import write_atomic
import torch
from torch import nn

if TYPE_CHECKING:  # types only: networks.checkpoint reads the family registry, which loads this
    from skobj_ros.networks.checkpoint import ModelMeta

#: ONNX opset of every export (ONNX Runtime 1.32 and OpenVINO 2026.5 read it; PYSKL's too).
OPSET = 17
INPUT, OUTPUT = 'input', 'logits'
#: Parts of a network :func:`export_bytes` exports.
PARTS = ('full', 'after_stem')
#: Metadata fields that configure every family's encoder (beside the family's own settings).
ENCODER_FIELDS = ('modality', 'joint_names', 'object_classes', 'object_mode',
                  'object_score_threshold')
#: Largest |logit difference| to eager an exported fp32 model may show (summation order only).
MAX_LOGIT_DIFF = 1e-3


class ExportError(ValueError):
    """A network cannot be exported, or its export does not compute what eager does."""


def cache_dir() -> Path:
    """Return the exported-model cache, ``$XDG_CACHE_HOME/skobj_ros/onnx``."""
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'skobj_ros' / 'onnx'


class AfterStem(nn.Module):
    """PC3D after its stem and max pool, fed the stem output channels-last ``[N, T, H, W, C]``."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        backbone: Any = model.get_submodule('backbone')
        self.layers = nn.ModuleList(getattr(backbone, name) for name in backbone.res_layers)
        self.head = model.get_submodule('cls_head')

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Classify stem outputs ``[N, T, H, W, C]``."""
        x = x.permute(0, 4, 1, 2, 3)
        for layer in self.layers:
            x = layer(x)
        return self.head(x)


def _stem_and_pool(model: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """Return PC3D's stem + max pool output of ``x`` (``[N, C, T, H, W]``)."""
    backbone = model.get_submodule('backbone')
    return backbone.get_submodule('maxpool')(backbone.get_submodule('conv1')(x))


def stem_output_shape(model: nn.Module, input_shape: Sequence[int]) -> Tuple[int, ...]:
    """Return ``[T, H, W, C]`` of PC3D's stem + pool output for windows ``[C, T, H, W]``."""
    with torch.inference_mode():
        x = torch.zeros((1,) + tuple(input_shape))
        out = _stem_and_pool(model, x)
    return tuple(out.shape[2:]) + (out.shape[1],)


def part_module(model: nn.Module, part: str) -> nn.Module:
    """Return the module exported for ``part`` of ``model`` (see :data:`PARTS`)."""
    if part == 'full':
        return model.eval()
    if part == 'after_stem':
        if not hasattr(model, 'backbone'):
            raise ExportError(f'part after_stem is PC3D only, not {type(model).__name__}')
        return AfterStem(model).eval()
    raise ExportError(f'part={part!r}: must be one of {PARTS}')


def part_input_shape(model: nn.Module, part: str, input_shape: Sequence[int]
                     ) -> Tuple[int, ...]:
    """Return the per-window input shape of ``part`` for windows of ``input_shape``."""
    return tuple(input_shape) if part == 'full' else stem_output_shape(model, input_shape)


def export_bytes(model: nn.Module, input_shape: Sequence[int], part: str = 'full') -> bytes:
    """Return the ONNX of ``part`` of ``model`` for windows ``input_shape``, batch dynamic."""
    module = part_module(model, part)
    example = torch.zeros((1,) + part_input_shape(model, part, input_shape))
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')  # the classic exporter's deprecation and tracer notes
        try:
            # The classic exporter writes to any binary file object; torch annotates paths only.
            torch.onnx.export(module, (example,), buf,  # type: ignore[arg-type]
                              opset_version=OPSET, dynamo=False,
                              input_names=[INPUT], output_names=[OUTPUT],
                              dynamic_axes={INPUT: {0: 'batch'}, OUTPUT: {0: 'batch'}},
                              do_constant_folding=True)
        except Exception as exc:  # noqa: BLE001 - any exporter failure: one reason
            raise ExportError(f'torch.onnx.export failed: {str(exc).splitlines()[0]}') from exc
    return buf.getvalue()


def meta_props(meta: 'ModelMeta', checkpoint_id: Optional[str] = None,
               **extra: Any) -> Dict[str, str]:
    """Return the ``metadata_props`` of an export of a checkpoint with ``meta``."""
    d = meta.to_dict()
    props = {
        'skobj_ros.meta': json.dumps(d, sort_keys=True),
        'model_type': meta.model_type,
        'class_names': json.dumps(list(meta.class_names)),
        'encoder': json.dumps({k: d[k] for k in ENCODER_FIELDS + tuple(meta.family.settings)},
                              sort_keys=True),
        'input_shape': json.dumps(list(meta.input_shape)),
    }
    if checkpoint_id:
        props['checkpoint_id'] = checkpoint_id
    props.update({k: v if isinstance(v, str) else json.dumps(v) for k, v in extra.items()})
    return props


def with_metadata(onnx_bytes: bytes, props: Dict[str, Any]) -> bytes:
    """Return ``onnx_bytes`` with ``props`` (str -> str) set in its ``metadata_props``."""
    import onnx  # optional and heavy: only where an ONNX file is read or written
    proto = onnx.load_from_string(onnx_bytes)
    kept = [p for p in proto.metadata_props if p.key not in props]
    del proto.metadata_props[:]
    proto.metadata_props.extend(kept)
    for key, value in props.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, str(value)
    return proto.SerializeToString()


def read_metadata(path_or_bytes: Union[str, Path, bytes, bytearray]) -> Dict[str, str]:
    """Return the ``metadata_props`` of an ONNX model (file or bytes) as a dict."""
    import onnx  # optional and heavy: only where an ONNX file is read or written
    if isinstance(path_or_bytes, (bytes, bytearray)):
        proto = onnx.load_from_string(bytes(path_or_bytes))
    else:
        proto = onnx.load(str(path_or_bytes), load_external_data=False)
    return {p.key: p.value for p in proto.metadata_props}


def ort_logits(onnx_bytes: bytes, x: ArrayLike, threads: Optional[int] = None) -> np.ndarray:
    """Run an ONNX model once with ONNX Runtime on ``x`` [N, ...]; return float64 logits."""
    import onnxruntime as ort  # optional and heavy: only when an export is checked
    options = ort.SessionOptions()
    options.intra_op_num_threads = int(threads or torch.get_num_threads())
    options.add_session_config_entry('session.intra_op.allow_spinning', '0')
    session = ort.InferenceSession(onnx_bytes, options, providers=['CPUExecutionProvider'])
    return session.run(None, {INPUT: np.ascontiguousarray(x, np.float32)})[0].astype(np.float64)


def check_export(model: nn.Module, onnx_bytes: bytes, window: ArrayLike,
                 part: str = 'full') -> float:
    """
    Return the max |logit - eager| of an export on ``window`` (and on a batch of two).

    Raises :class:`ExportError` above :data:`MAX_LOGIT_DIFF` or when the
    batch dimension is not dynamic, so a wrong export is never written.
    """
    window = np.asarray(window, np.float32)
    x = torch.from_numpy(window)[None]
    with torch.inference_mode():
        if part == 'after_stem':
            x = _stem_and_pool(model, x).permute(0, 2, 3, 4, 1)
        want = part_module(model, part)(x).double().numpy()
    one = x.contiguous().numpy()
    batch = np.concatenate([one, one[:, ::-1].copy() if part == 'after_stem' else one * 0.5])
    with torch.inference_mode():
        want_batch = part_module(model, part)(torch.from_numpy(batch)).double().numpy()
    got = ort_logits(onnx_bytes, one)
    got_batch = ort_logits(onnx_bytes, batch)
    diff = float(max(np.abs(got - want).max(), np.abs(got_batch - want_batch).max()))
    if not diff <= MAX_LOGIT_DIFF:
        raise ExportError(f'the export differs from eager by {diff:.3g} in the logits '
                          f'(at most {MAX_LOGIT_DIFF} allowed)')
    return diff


def weights_key(model: nn.Module, *extra: Any) -> str:
    """Return a sha256 of ``model``'s class, state dict and ``extra`` (the cache key)."""
    digest = hashlib.sha256(type(model).__name__.encode())
    for name, tensor in model.state_dict().items():
        t = tensor.detach().cpu().contiguous()
        digest.update(f'{name}:{t.dtype}:{tuple(t.shape)}'.encode())
        digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    for item in extra + (torch.__version__, OPSET):
        digest.update(repr(item).encode())
    return digest.hexdigest()


def cached_export(model: nn.Module, input_shape: Sequence[int], part: str = 'full',
                  directory: Optional[Union[str, Path]] = None) -> Path:
    """
    Return the path of the ONNX export of ``part`` of ``model``, exporting on a cache miss.

    The key hashes the weights, the window shape, the part, torch's version
    and the opset, so a retrained checkpoint or another window size gets its
    own file and nothing stale is ever read.
    """
    directory = Path(directory) if directory else cache_dir()
    key = weights_key(model, tuple(input_shape), part)[:24]
    path = directory / f'{type(model).__name__.lower()}-{part}-{key}.onnx'
    if not path.is_file():
        write_atomic(path, export_bytes(model, input_shape, part))
    return path
