"""
``auto`` measures instead of assuming: its candidates timed on this CPU for this model.

Which engine is fastest depends on the CPU (AVX2, AVX-512, AMX), the
model (the paper's PC3D gains most from the sparse stem, a small 2D-CNN
from OpenVINO's fused kernels) and even the window's density, so ``auto``
builds every candidate that can run here (the package's own plan, ONNX
Runtime, OpenVINO with and without the sparse stem in front, int8 where
allowed), times them on a real encoded window, interleaved round by round
with a pause between engines (a runtime's idle threads must not slow the
next one), within a time budget, and keeps the one with the fastest round. One log line says
what it measured: ``auto: fp32 11.6 ms, openvino 5.4 ms, onnxruntime
4.5 ms -> onnxruntime``. A candidate that fails to build or to run is
dropped with one line in the notes; the package's own chain stays behind
the winner as its fallback.

``SKOBJ_ROS_AUTO_PEERS=0`` leaves the peers out (the own chain only, as
before they existed): the test suite sets it so that every node it starts
does not pay the timing; tests of the timing itself turn it back on.
"""

import os
import time

import numpy as np
from skobj_ros.errors import one_line

#: Environment switch: ``0`` keeps ``auto`` to the package's own chain.
PEERS_ENV = 'SKOBJ_ROS_AUTO_PEERS'
#: Seconds of timing after the first rounds (more rounds only while within it).
BUDGET_S = 2.0
MIN_ROUNDS, MAX_ROUNDS = 3, 15
#: Pause before each timed call: ONNX Runtime's and OpenVINO's pools idle-spin after a call.
PAUSE_S = 0.07


def peers_enabled():
    """Return whether ``auto`` times the peer engines (``SKOBJ_ROS_AUTO_PEERS``, default on)."""
    return os.environ.get(PEERS_ENV, '1').strip().lower() not in ('0', 'false', 'no', 'off')


def peer_candidates(model, input_shape, native_bf16, int8_model=None):
    """
    Return ``[(label, builder)]`` of the peer engines ``auto`` times for ``model``.

    A family with the sparse stem in front (PC3D) gets OpenVINO both behind
    it and on the whole network (which wins depends on the model's size); ``int8_model`` (a usable
    quantized export, see :func:`~skobj_ros.backends.quantize.find_int8`)
    adds OpenVINO int8.
    """
    import torch
    from skobj_ros import families
    from skobj_ros.backends.peers import OpenVINOBackend, OrtBackend
    behind_stem = families.of_network(model).sparse_stem_front
    out = [('onnxruntime', lambda: OrtBackend(model, input_shape=input_shape)),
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


def best_times(backends, window, budget_s=BUDGET_S, min_rounds=MIN_ROUNDS,
               max_rounds=MAX_ROUNDS, pause_s=PAUSE_S, notes=None):
    """
    Return ``{label: fastest ms}`` of ``backends`` on ``window``, interleaved round by round.

    The fastest round, not the median: other processes' load only adds
    time, so on a shared machine the minimum of a few rounds ranks engines
    by their own speed where a median of so few still carries the load
    (measured on a 2-core machine at load 11-14: medians of 3-5 rounds
    ranked OpenVINO int8 behind fp32 OpenVINO on the bundled PC3D, which the
    bench's nine rounds then put first). A backend that raises is dropped
    (a line in ``notes``). At least ``min_rounds`` rounds, more while within
    ``budget_s``.
    """
    times = {label: [] for label in backends}
    alive = dict(backends)
    end = time.perf_counter() + budget_s
    for rounds in range(1, max_rounds + 1):
        for label, backend in list(alive.items()):
            time.sleep(pause_s)
            t0 = time.perf_counter()
            try:
                backend.logits(window)
            except Exception as exc:  # noqa: BLE001 - a failing candidate is dropped
                if notes is not None:
                    notes.append(f'{label}: {one_line(exc)}')
                del alive[label]
                times.pop(label)
                continue
            times[label].append(1e3 * (time.perf_counter() - t0))
        if rounds >= min_rounds and time.perf_counter() >= end:
            break
    return {label: float(np.min(v)) for label, v in times.items() if v}


def timing_line(ms, winner):
    """Return the one log line: ``auto: fp32 11.6 ms, openvino 5.4 ms -> openvino``."""
    return 'auto: ' + ', '.join(f'{k} {v:.1f} ms' for k, v in ms.items()) + f' -> {winner}'


def pick_fastest(auto, model, input_shape, window, int8_model=None, native_bf16=False,
                 budget_s=BUDGET_S):
    """
    Time ``auto``'s own backend against the peers; put the fastest first in ``auto``.

    ``auto`` is the package's own chain (an
    :class:`~skobj_ros.backends.auto.AutoBackend`), already warmed up on
    ``input_shape``. Returns the timing line (also ``auto.timing``).
    """
    own = auto.current
    label = own.name if own.engine in ('onednn', 'eager') else f'{own.name}/{own.engine}'
    built = {label: own}
    for name, build in peer_candidates(model, input_shape, native_bf16, int8_model):
        try:
            backend = build()
            backend.logits(window)
            built[name] = backend
        except Exception as exc:  # noqa: BLE001 - a peer that cannot run here is passed over
            auto.notes.append(f'{name}: {one_line(exc)}')
    ms = best_times(built, window, budget_s, notes=auto.notes)
    if not ms:
        return None
    winner = min(ms, key=ms.get)
    auto.timing = timing_line(ms, winner)
    auto.timings = ms
    if built[winner] is not own:
        auto.put_first(built[winner])
    return auto.timing
