"""
The peer engines: ONNX Runtime and OpenVINO run the exported network behind the same interface.

A user who ships CPU inference would try these two first, so the package
offers them as backends (``onnxruntime``, ``openvino``) and lets ``auto``
time them against its own plan on this CPU for this model
(:mod:`skobj_ros.backends.timing`). Both are built from the model in the
process at configure time: the network is exported to ONNX once per weights
(:func:`~skobj_ros.backends.onnx_export.cached_export`, a cache keyed by
the weights' hash) and compiled for the window shape.

PC3D runs the sparse stem (:mod:`skobj_ros.backends.sparse_stem`) in front
of the peer engine where the kernel fits: the engine gets the ``after_stem``
export, fed the stem output in the kernel's channels-last layout, so the
stem's third of the multiply-adds stays at 1/100 of its dense work. A window
too dense for the kernel gets the same stem from a dense convolution
(``stem='dense'`` forces that for every window).

Precisions: ``fp32`` (OpenVINO's inference precision is set to f32
explicitly: it would pick bf16 on AMX CPUs by itself), ``bf16`` on OpenVINO
only where the CPU has it natively, and ``int8`` for a quantized export
(:mod:`skobj_ros.backends.quantize`) passed as ``onnx_path``. The runtimes
are imported when a backend is built, never on the node's import path.
"""

import os
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Type, Union

import numpy as np
from skobj_ros import families
from skobj_ros.backends.base import Backend, BackendUnavailable, Shape
from skobj_ros.backends.cpu import cpu_features
from skobj_ros.backends.fold import plan_of
from skobj_ros.backends.onnx_export import (cached_export, INPUT, OUTPUT, read_metadata,
                                            stem_output_shape)
from skobj_ros.backends.sparse_stem import SparseStem
import torch
from torch import nn
import torch.nn.functional as F

#: Largest |difference| to eager on the probabilities, per precision (int8: see quantize).
TOLERANCE = {'fp32': 1e-4, 'bf16': 2e-2, 'int8': 0.25}
#: ``stem`` choices of the PC3D peer backends; None = sparse where the kernel fits.
STEMS = (None, 'sparse', 'dense', 'full')


def _precision(dtype: torch.dtype, engine: str) -> str:
    if dtype == torch.float32:
        return 'fp32'
    if dtype == torch.bfloat16:
        if engine != 'openvino':
            raise BackendUnavailable(f'{engine}: no bf16 on the CPU execution provider')
        features = cpu_features()
        if not features['native_bf16']:
            raise BackendUnavailable(f'openvino bf16: this CPU has no native bf16 '
                                     f'({features["capability"]}); use fp32')
        return 'bf16'
    raise BackendUnavailable(f'{engine}: dtype {dtype} is not offered')


class PeerBackend(Backend):
    """
    An exported network run by a peer runtime; subclasses open the runtime's session.

    ``onnx_path`` runs a given export (an int8 model from ``quantize``) whose
    ``metadata_props['part']`` says what it takes; otherwise the model is
    exported (cached) per window shape.
    """

    batched = True
    engine = 'peer'

    def __init__(self, model: nn.Module, dtype: torch.dtype = torch.float32,
                 input_shape: Optional[Sequence[int]] = None, stem: Optional[str] = None,
                 onnx_path: Optional[Union[str, Path]] = None,
                 cache_dir: Optional[Union[str, Path]] = None) -> None:
        if stem not in STEMS:
            raise ValueError(f'stem={stem!r}: must be one of {STEMS}')
        self.precision = _precision(dtype, self.engine)
        self.name = self.precision
        self.onnx_path = onnx_path
        self.cache_dir = cache_dir
        self.input_ndim = families.of_network(model).window_ndim
        part = 'full'
        if onnx_path is not None:
            meta = read_metadata(onnx_path)
            part = meta.get('part', 'full')
            self.name = meta.get('precision', 'int8')
        self.tolerance = TOLERANCE[self.name]
        self.stem_note = 'full network'
        self.sparse: Optional[SparseStem] = None
        self._stem: Optional[Tuple[Dict[str, Any], Dict[str, Any]]] = None
        front = families.of_network(model).sparse_stem_front
        if front and (stem != 'full' if onnx_path is None else part == 'after_stem'):
            self._stem_front(model, stem, onnx_path is not None)
        self.part = 'after_stem' if self._stem is not None else 'full'
        if onnx_path is not None and part != self.part:
            raise BackendUnavailable(f'{onnx_path} takes part {part!r}, this model needs '
                                     f'{self.part!r}')
        #: Windows whose stem ran sparse / dense (PC3D behind the stem).
        self.stem_counts = {'sparse': 0, 'dense': 0}
        self._sessions: Dict[Shape, Any] = {}
        self._outs: Dict[Shape, torch.Tensor] = {}
        super().__init__(model, input_shape)

    def _stem_front(self, model: nn.Module, stem: Optional[str], forced: bool) -> None:
        """Set up the stem in front of the engine: sparse kernel where it fits, else dense."""
        try:
            plan = plan_of(model)
        except BackendUnavailable as exc:
            if forced:
                raise
            self.stem_note = f'full network ({exc})'
            return
        self._stem = plan['stem'], plan['pool']
        self._stem_weight = plan['stem']['weight'].float()
        self._stem_bias = plan['stem']['bias'].float()
        if stem != 'dense':
            try:
                self.sparse = SparseStem(plan['stem'], plan['pool'])
                self.stem_note = 'sparse stem'
            except ValueError as exc:
                self.stem_note = f'dense stem ({exc})'
        else:
            self.stem_note = 'dense stem'

    def describe(self) -> str:
        """Return a one-line summary for logs: precision, engine, stem, start-up time."""
        return f'{self.name} ({self.engine}, {self.stem_note}, start-up {self.startup_s:.2f} s)'

    def _path(self, shape: Shape) -> str:
        if self.onnx_path is not None:
            return str(self.onnx_path)
        return str(cached_export(self.model, shape, self.part, self.cache_dir))

    def _part_shape(self, shape: Shape) -> Shape:
        if self.part == 'full':
            return tuple(shape)
        return stem_output_shape(self.model, shape)

    def _prepare(self, shape: Shape) -> None:
        self._prepare_batch(1, shape)

    def _open(self, path: str, shape: Shape) -> Any:
        """Return the runtime's session (or request) for ``path`` compiled for inputs ``shape``."""
        raise NotImplementedError(f'{type(self).__name__} must open a session')

    @staticmethod
    def _run(session: Any, x: np.ndarray) -> np.ndarray:
        """Return the logits of inputs ``x`` run by ``session``."""
        raise NotImplementedError('a peer backend must run its session')

    def _prepare_batch(self, n: int, shape: Shape) -> None:
        key = (n,) + tuple(shape)
        part_shape = self._part_shape(shape)
        self._sessions[key] = self._open(self._path(shape), (n,) + part_shape)
        if self.sparse is not None:
            self._outs[key] = torch.stack([self.sparse.new_out(*part_shape[:3])
                                           for _ in range(n)])

    def _dense_stem(self, x: torch.Tensor, stem: Dict[str, Any], pool: Dict[str, Any]
                    ) -> torch.Tensor:
        y = F.conv3d(x, self._stem_weight, self._stem_bias, stem['stride'], stem['padding'],
                     stem['dilation'])
        y = F.max_pool3d(torch.relu_(y), pool['kernel_size'], pool['stride'], pool['padding'])
        return y.permute(0, 2, 3, 4, 1).contiguous()

    def _front(self, x: torch.Tensor, key: Shape) -> torch.Tensor:
        """Return the engine's input for windows ``x``: the stem output, or ``x`` itself."""
        if self._stem is None:
            return x
        frames = x.shape[2]
        if self.sparse is not None and all(self.sparse.worth_it(w, 0, frames) for w in x):
            self.stem_counts['sparse'] += len(x)
            out = self._outs[key]
            for w, o in zip(x, out):
                self.sparse(w, 0, frames, out=o)
            return out
        self.stem_counts['dense'] += len(x)
        return self._dense_stem(x, *self._stem)

    def _logits(self, x: torch.Tensor) -> torch.Tensor:
        key = tuple(x.shape)
        if key not in self._sessions:  # a batch size the base class prepared as one window
            self._prepare_batch(x.shape[0], tuple(x.shape[1:]))
        inputs = np.ascontiguousarray(self._front(x.contiguous(), key).numpy(), np.float32)
        return torch.from_numpy(np.asarray(self._run(self._sessions[key], inputs), np.float32))


class OrtBackend(PeerBackend):
    """The export in ONNX Runtime's CPU execution provider (all graph optimizations)."""

    engine = 'onnxruntime'

    def _open(self, path: str, shape: Shape) -> Any:
        try:  # the runtimes load only when a peer backend is built (optional, heavy)
            import onnxruntime as ort
        except ImportError as exc:
            raise BackendUnavailable(f'onnxruntime is not installed ({exc})') from None
        options = ort.SessionOptions()
        options.intra_op_num_threads = torch.get_num_threads()
        options.inter_op_num_threads = 1
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        # Its pool spins ~65 ms after each call by default, stealing a core from the encoder
        # and the other engines; a node's windows are 0.2-1 s apart, so it would only burn.
        options.add_session_config_entry('session.intra_op.allow_spinning', '0')
        return ort.InferenceSession(path, options, providers=['CPUExecutionProvider'])

    @staticmethod
    def _run(session: Any, x: np.ndarray) -> np.ndarray:
        return session.run([OUTPUT], {INPUT: x})[0]


_OV_CORE: List[Any] = []


#: OpenVINO's usage telemetry off unless the user set the variable: it would try to reach the
#: network from a robot cell's node, and its sender thread, still running when the process
#: exits, crashed the interpreter's teardown (SIGSEGV on Ctrl-C, about 1 exit in 15 under load).
TELEMETRY_ENV = 'OPENVINO_TELEMETRY_OPTOUT'


def _ov_core() -> Any:
    if not _OV_CORE:
        os.environ.setdefault(TELEMETRY_ENV, '1')
        try:  # optional and heavy: only when an OpenVINO backend is built
            import openvino
        except ImportError as exc:
            raise BackendUnavailable(f'openvino is not installed ({exc})') from None
        _OV_CORE.append(openvino.Core())
    return _OV_CORE[0]


class OpenVINOBackend(PeerBackend):
    """The export compiled by OpenVINO's CPU plugin for one static shape per batch size."""

    engine = 'openvino'

    def _open(self, path: str, shape: Shape) -> Any:
        core = _ov_core()
        network = core.read_model(path)
        network.reshape({network.inputs[0]: list(shape)})
        config = {'INFERENCE_PRECISION_HINT': 'bf16' if self.precision == 'bf16' else 'f32',
                  'INFERENCE_NUM_THREADS': torch.get_num_threads(),
                  'PERFORMANCE_HINT': 'LATENCY', 'NUM_STREAMS': 1}
        return core.compile_model(network, 'CPU', config).create_infer_request()

    @staticmethod
    def _run(request: Any, x: np.ndarray) -> np.ndarray:
        request.infer({0: x})
        return request.get_output_tensor(0).data.copy()


#: Peer engines by name (the ``backend`` / ``engine`` names).
PEER_ENGINES: Dict[str, Type[PeerBackend]] = {'onnxruntime': OrtBackend,
                                              'openvino': OpenVINOBackend}


def make_peer_backend(kind: str, model: nn.Module, input_shape: Optional[Sequence[int]] = None,
                      int8_model: Optional[Union[str, Path]] = None) -> PeerBackend:
    """Return the peer backend ``kind`` (``onnxruntime``, ``openvino`` fp32, or ``int8``)."""
    if kind == 'int8':
        if int8_model is None:
            raise BackendUnavailable('backend=int8: this checkpoint has no usable int8 model '
                                     '(make one: python -m skobj_ros quantize --model CHECKPOINT '
                                     '--data ANNOTATIONS.pkl)')
        return OpenVINOBackend(model, input_shape=input_shape, onnx_path=int8_model)
    if kind not in PEER_ENGINES:
        raise ValueError(f'backend={kind!r}: not a peer engine ({tuple(PEER_ENGINES)})')
    return PEER_ENGINES[kind](model, input_shape=input_shape)
