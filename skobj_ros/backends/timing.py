"""
``auto`` measures instead of assuming: its candidates timed here, the way the node calls them.

Which engine is fastest depends on the CPU (AVX2, AVX-512, AMX), the
model (the paper's PC3D gains most from the sparse stem, a small 2D-CNN
from OpenVINO's fused kernels) and even the window's density, so ``auto``
builds every candidate that can run here (the package's own plan, ONNX
Runtime, OpenVINO with and without the sparse stem in front, int8 where
allowed) and times them on a real encoded window at the node's cadence:
one window, then the rest of the stride idle (``cadence_s``, the node's
``stride_sec``; at least :data:`MIN_PAUSE_S`, since ONNX Runtime's and
OpenVINO's pools idle-spin after a call), candidates interleaved round by
round.  A window after an idle gap is what the node pays -- threads asleep,
caches cold -- and engines differ in how much that costs, so a candidate is
ranked by its median at that cadence, not by its best back-to-back call.
After :data:`MIN_ROUNDS` rounds only the contenders (within
:data:`CONTENDER_RATIO` of the best median) go on, for up to
:data:`MAX_ROUNDS` rounds or :data:`BUDGET_S` more seconds, so engines a few
milliseconds apart get the rounds that rank them and clearly slower ones
no more.  One log line says what it measured: ``auto: fp32 11.6 ms,
openvino 5.4 ms, onnxruntime 4.5 ms -> onnxruntime``.  A candidate that
fails to build or to run is dropped with one line in the notes; the
package's own chain stays behind the winner as its fallback.

``SKOBJ_ROS_AUTO_PEERS=0`` leaves the peers out (the own chain only, as
before they existed): the test suite sets it so that every node it starts
does not pay the timing; tests of the timing itself turn it back on.
"""

import os
from pathlib import Path
import time
from typing import Callable, Dict, List, Optional, Protocol, Sequence, Tuple, Union

import numpy as np
from skobj_ros import families
from skobj_ros.backends.base import Backend
from skobj_ros.backends.peers import OpenVINOBackend, OrtBackend
from skobj_ros.errors import one_line
import torch
from torch import nn

#: Environment switch: ``0`` keeps ``auto`` to the package's own chain.
PEERS_ENV = 'SKOBJ_ROS_AUTO_PEERS'
#: Rounds every candidate gets; the contenders get more, up to MAX_ROUNDS.
MIN_ROUNDS, MAX_ROUNDS = 5, 15
#: Seconds of timing the contenders may take after the first MIN_ROUNDS rounds.
BUDGET_S = 6.0
#: A candidate whose median is more than this times the best one's stops being timed.
CONTENDER_RATIO = 1.15
#: Shortest idle gap before a timed call: ONNX Runtime's and OpenVINO's pools idle-spin
#: ~65 ms after a call, which must not slow the next candidate.
MIN_PAUSE_S = 0.07


class TimedChain(Protocol):
    """What :func:`pick_fastest` uses of an :class:`~skobj_ros.backends.auto.AutoBackend`."""

    current: Backend
    notes: List[str]
    timing: Optional[str]
    timings: Dict[str, float]

    def put_first(self, backend: Backend) -> None:
        """Run ``backend`` from now on; the current one becomes the first fallback."""


def peers_enabled() -> bool:
    """Return whether ``auto`` times the peer engines (``SKOBJ_ROS_AUTO_PEERS``, default on)."""
    return os.environ.get(PEERS_ENV, '1').strip().lower() not in ('0', 'false', 'no', 'off')


def peer_candidates(model: nn.Module, input_shape: Sequence[int], native_bf16: bool,
                    int8_model: Optional[Union[str, Path]] = None
                    ) -> List[Tuple[str, Callable[[], Backend]]]:
    """
    Return ``[(label, builder)]`` of the peer engines ``auto`` times for ``model``.

    A family with the sparse stem in front (PC3D) gets OpenVINO both behind
    it and on the whole network (which wins depends on the model's size); ``int8_model`` (a usable
    quantized export, see :func:`~skobj_ros.backends.quantize.find_int8`)
    adds OpenVINO int8.
    """
    behind_stem = families.of_network(model).sparse_stem_front
    out: List[Tuple[str, Callable[[], Backend]]] = [
        ('onnxruntime', lambda: OrtBackend(model, input_shape=input_shape)),
        ('openvino', lambda: OpenVINOBackend(model, input_shape=input_shape))]
    if behind_stem:
        out.append(('openvino/full', lambda: OpenVINOBackend(model, input_shape=input_shape,
                                                             stem='full')))
    if native_bf16:
        out.append(('openvino_bf16', lambda: OpenVINOBackend(
            model, torch.bfloat16, input_shape=input_shape)))
    if int8_model is not None:
        out.append(('openvino_int8', lambda: OpenVINOBackend(
            model, input_shape=input_shape, onnx_path=int8_model)))
    return out


def cadence_times(backends: Dict[str, Backend], window: np.ndarray, cadence_s: float = 0.0,
                  min_rounds: int = MIN_ROUNDS, max_rounds: int = MAX_ROUNDS,
                  budget_s: float = BUDGET_S, contender_ratio: float = CONTENDER_RATIO,
                  notes: Optional[List[str]] = None,
                  sleep: Callable[[float], None] = time.sleep) -> Dict[str, float]:
    """
    Return ``{label: median ms}`` of ``backends`` on ``window``, timed at the node's cadence.

    Each call follows an idle gap of ``cadence_s`` less that candidate's last
    call (at least :data:`MIN_PAUSE_S`): the node's stride.  Every candidate
    gets ``min_rounds`` rounds; then only those within ``contender_ratio`` of
    the best median go on, until one is left, ``max_rounds`` or ``budget_s``.
    A backend that raises is dropped (a line in ``notes``).
    """
    times: Dict[str, List[float]] = {label: [] for label in backends}
    contenders = list(backends)
    deadline: Optional[float] = None
    for rounds in range(1, max_rounds + 1):
        for label in list(contenders):
            last = times[label][-1] / 1e3 if times[label] else 0.0
            sleep(max(MIN_PAUSE_S, cadence_s - last))
            t0 = time.perf_counter()
            try:
                backends[label].logits(window)
            except Exception as exc:  # noqa: BLE001 - a failing candidate is dropped
                if notes is not None:
                    notes.append(f'{label}: {one_line(exc)}')
                contenders.remove(label)
                times.pop(label)
                continue
            times[label].append(1e3 * (time.perf_counter() - t0))
        if rounds < min_rounds or not contenders:
            continue
        deadline = deadline or time.perf_counter() + budget_s
        medians = {label: float(np.median(times[label])) for label in contenders}
        best = min(medians.values())
        contenders = [label for label in contenders if medians[label] <= best * contender_ratio]
        if len(contenders) <= 1 or time.perf_counter() >= deadline:
            break
    return {label: float(np.median(v)) for label, v in times.items() if v}


def timing_line(ms: Dict[str, float], winner: str) -> str:
    """Return the one log line: ``auto: fp32 11.6 ms, openvino 5.4 ms -> openvino``."""
    return 'auto: ' + ', '.join(f'{k} {v:.1f} ms' for k, v in ms.items()) + f' -> {winner}'


def pick_fastest(auto: TimedChain, model: nn.Module, input_shape: Sequence[int],
                 window: np.ndarray, int8_model: Optional[Union[str, Path]] = None,
                 native_bf16: bool = False, cadence_s: float = 0.0,
                 budget_s: float = BUDGET_S) -> Optional[str]:
    """
    Time ``auto``'s own backend against the peers; put the fastest first in ``auto``.

    ``auto`` is the package's own chain (an
    :class:`~skobj_ros.backends.auto.AutoBackend`), already warmed up on
    ``input_shape``; ``cadence_s`` is the node's stride (0: windows back to
    back, as offline inference runs them). Returns the timing line (also
    ``auto.timing``).
    """
    own = auto.current
    label = own.name if own.engine in ('onednn', 'eager') else f'{own.name}/{own.engine}'
    built: Dict[str, Backend] = {label: own}
    for name, build in peer_candidates(model, input_shape, native_bf16, int8_model):
        try:
            backend = build()
            backend.logits(window)
            built[name] = backend
        except Exception as exc:  # noqa: BLE001 - a peer that cannot run here is passed over
            auto.notes.append(f'{name}: {one_line(exc)}')
    ms = cadence_times(built, window, cadence_s, budget_s=budget_s, notes=auto.notes)
    if not ms:
        return None
    winner = min(ms, key=lambda name: ms[name])
    auto.timing = timing_line(ms, winner)
    auto.timings = ms
    if built[winner] is not own:
        auto.put_first(built[winner])
    return auto.timing
