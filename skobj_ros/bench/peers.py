"""
Bench section ``peers``: the package's engines against the ones a user would pick instead.

Four models (:data:`MODELS`: the paper-size PC3D and ResNet-50 2D-CNN with
random weights, the two bundled models) times six engines
(:data:`ENGINES`: eager, the own fp32 plan, ONNX Runtime, OpenVINO,
OpenVINO int8 and what ``auto`` picks), plus OpenVINO on the whole PC3D
network (``openvino_full``: the dense stem inside OpenVINO) to show where the
sparse stem in front wins. Per model every engine runs the same real
encoded windows one at a time, interleaved round by round, each call after
the idle gap the node leaves (its default ``stride_sec`` less the call's
time, at least the pause ONNX Runtime's and OpenVINO's idle threads need),
medians reported: the cost of a window as the node pays it.

int8 uses the shipped ``<model>.int8.onnx`` of a bundled model when it
belongs to it, else quantizes here on synthetic windows (the figure then
includes no held-out mAcc); its top-1 agreement with the fp32 plan is
measured on this run's windows. ``auto`` is built as the node builds it
(timing at configure, int8 allowed when agreement >= 99 %).

Keys: ``peers_<model>_<engine>_ms``, ``auto_vs_best_engine_<model>`` (the
fastest engine auto may choose -- the own plan, the fp32 peers, int8 where
its agreement allows -- over auto's ms; goal >= 0.95), ``auto_vs_best_peer_<model>``
(fastest fp32 peer's ms / auto's ms), ``int8_speedup_<model>`` (the fastest fp32 engine / int8),
``int8_top1_agreement_<model>``, ``peers_<model>_auto_choice``,
``peers_<model>_auto_startup_s`` (building and timing every candidate, the
exports already cached); a figure
that cannot be measured is None with ``peers_<model>_<engine>_unavailable``.
"""

import os
import tempfile
import time

import numpy as np
from skobj_ros.backends.timing import MIN_PAUSE_S

MODELS = ('paper_pc3d', 'bundled_pc3d', 'paper_cnn2d', 'bundled_cnn2d')
ENGINES = ('eager', 'fp32', 'onnxruntime', 'openvino', 'openvino_int8', 'auto')
#: Extra engine timed for PC3D: OpenVINO on the whole network (no sparse stem in front).
EXTRA = ('openvino_full',)
#: The fp32 peers ``auto_vs_best_peer`` compares with.
FP32_PEERS = ('onnxruntime', 'openvino', 'openvino_full')
GOALS = (
    ('peers_auto', 'auto >= 0.95x the best engine it may choose (auto_vs_best_engine), all four '
                   'models'),
    ('peers_int8', 'int8 >= 1.6x the fp32 auto on both PC3D models, top-1 agreement >= 99 %'),
)


def report_keys():
    """Return every key :func:`bench_peers` reports (see :mod:`skobj_ros.bench.keys`)."""
    keys = []
    for m in MODELS:
        keys += [f'auto_vs_best_peer_{m}', f'auto_vs_best_engine_{m}',
                 f'peers_{m}_auto_may_choose', f'int8_speedup_{m}', f'int8_top1_agreement_{m}',
                 f'peers_{m}_auto_choice', f'peers_{m}_auto_timing', f'peers_{m}_windows',
                 f'peers_{m}_window_shape', f'peers_{m}_int8_source', f'peers_{m}_unavailable',
                 f'peers_{m}_int8_macc_fp32', f'peers_{m}_int8_macc_int8',
                 f'peers_{m}_auto_startup_s', f'peers_{m}_agreement_windows']
        for e in ENGINES + EXTRA:
            keys += [f'peers_{m}_{e}_ms', f'peers_{m}_{e}_unavailable',
                     f'peers_{m}_{e}_max_abs_diff_probs']
    return tuple(keys)


def _checkpoints(tmp):
    from skobj_ros.networks.checkpoint import make_random_checkpoint
    from skobj_ros.paths import default_model_path, find_share_file
    paper_pc3d = os.path.join(tmp, 'paper_pc3d.safetensors')
    paper_cnn2d = os.path.join(tmp, 'paper_cnn2d.safetensors')
    make_random_checkpoint(paper_pc3d, seed=0)
    make_random_checkpoint(paper_cnn2d, seed=0, model_type='cnn2d', input_size=(224, 224))
    bundled_cnn2d = find_share_file(os.path.join('models', 'cnn2d_synth.safetensors'))
    return {'paper_pc3d': paper_pc3d, 'bundled_pc3d': default_model_path(),
            'paper_cnn2d': paper_cnn2d, 'bundled_cnn2d': bundled_cnn2d}


def _int8(path, model, meta, checkpoint_id, windows, calibration, log):
    """Return ``(int8 path or None, source, figures)`` for a model: shipped, else made here."""
    from skobj_ros.backends.onnx_export import read_metadata, with_metadata
    from skobj_ros.networks.checkfile import write_atomic
    from skobj_ros.backends.quantize import find_int8
    from skobj_ros.training.quantize import quantize_model
    found, _ = find_int8(path, checkpoint_id, 0.0)
    if found is not None:
        props = read_metadata(found)
        figures = {k: props.get(k) for k in ('macc_fp32', 'macc_int8')}
        return found, f'shipped {found.name}', figures
    log(f'  quantizing on {len(calibration)} synthetic windows ...')
    blob, figures = quantize_model(model, meta, calibration)
    out = os.path.join(os.path.dirname(path), f'{checkpoint_id}.int8.onnx')
    write_atomic(out, with_metadata(blob, {'part': figures['part'], 'precision': 'int8',
                                           'checkpoint_id': checkpoint_id}))
    return out, f'quantized here on {len(calibration)} synthetic windows', {}


def bench_model(name, path, rounds, log=print, calibration_count=32, agreement_count=30):
    """
    Return the ``peers_<name>_*`` figures of one checkpoint.

    ``rounds`` windows are timed; int8's top-1 agreement with the fp32 plan
    runs over ``agreement_count`` windows (at least ``rounds``).
    """
    from skobj_ros.backends import make_backend
    from skobj_ros.backends.quantize import find_int8, MIN_AGREEMENT
    from skobj_ros.datasets import synth
    from skobj_ros.errors import one_line
    from skobj_ros.networks.checkpoint import load_checkpoint
    from skobj_ros.training.quantize import encode_windows
    p = f'peers_{name}'
    model, meta, checkpoint_id = load_checkpoint(path)
    clips = synth.generate_dataset(calibration_count, max(rounds, agreement_count), seed=7)
    train = set(clips['split']['train'])
    held_out = encode_windows(meta, [c for c in clips['annotations']
                                     if c['frame_dir'] not in train])
    windows = held_out[:rounds]
    out = {f'{p}_windows': len(windows), f'{p}_agreement_windows': len(held_out),
           f'{p}_window_shape': 'x'.join(str(s) for s in meta.input_shape)}
    shape = meta.input_shape
    int8_path, source, int8_figures = None, None, {}
    try:
        calibration = encode_windows(meta, [c for c in clips['annotations']
                                            if c['frame_dir'] in train])
        int8_path, source, int8_figures = _int8(str(path), model, meta, checkpoint_id, windows,
                                                calibration, log)
        out[f'{p}_int8_source'] = source
        out[f'{p}_int8_macc_fp32'] = int8_figures.get('macc_fp32')
        out[f'{p}_int8_macc_int8'] = int8_figures.get('macc_int8')
    except Exception as exc:  # noqa: BLE001 - int8 missing is a reason, not a failed section
        out[f'{p}_openvino_int8_unavailable'] = one_line(exc)
    builders = {
        'eager': lambda: make_backend('eager', model, shape),
        'fp32': lambda: make_backend('fp32', model, shape),
        'onnxruntime': lambda: make_backend('onnxruntime', model, shape),
        'openvino': lambda: make_backend('openvino', model, shape),
    }
    if len(shape) == 4:
        from skobj_ros.backends.peers import OpenVINOBackend
        builders['openvino_full'] = lambda: OpenVINOBackend(model, input_shape=shape,
                                                            stem='full')
    else:
        out[f'{p}_openvino_full_unavailable'] = 'the 2D-CNN has no sparse stem to leave out'
    if int8_path is not None:
        builders['openvino_int8'] = lambda: make_backend('int8', model, shape,
                                                         int8_model=int8_path)
    built = {}
    for key, build in builders.items():
        try:
            built[key] = build()
        except Exception as exc:  # noqa: BLE001 - one engine that cannot run here
            out[f'{p}_{key}_unavailable'] = one_line(exc)
    agreement = None
    if 'openvino_int8' in built:
        a = [built['fp32'].logits(w).argmax() for w in held_out]
        b = [built['openvino_int8'].logits(w).argmax() for w in held_out]
        agreement = float(np.mean(np.array(a) == np.array(b)))
        out[f'int8_top1_agreement_{name}'] = agreement
    # As the node decides: a shipped model by its own held-out figure, one made here by this run's.
    if source and source.startswith('shipped'):
        allow = find_int8(path, checkpoint_id)[0]
    else:
        allow = int8_path if agreement is not None and agreement >= MIN_AGREEMENT else None
    os.environ.setdefault('SKOBJ_ROS_AUTO_PEERS', '1')
    cadence = node_cadence_s()
    t0 = time.perf_counter()
    auto = make_backend('auto', model, window=windows[0], int8_model=allow, cadence_s=cadence)
    out[f'{p}_auto_startup_s'] = time.perf_counter() - t0
    built['auto'] = auto
    out[f'{p}_auto_choice'] = f'{auto.name}/{auto.engine}'
    out[f'{p}_auto_may_choose'] = ','.join(
        k for k in built if k not in ('eager', 'auto') and (k != 'openvino_int8' or allow))
    out[f'{p}_auto_timing'] = auto.timing
    log(f'  {auto.timing}')
    ref = [built['eager'](w) for w in windows[:2]]
    for key, backend in built.items():
        if key != 'eager':
            out[f'{p}_{key}_max_abs_diff_probs'] = float(max(
                np.abs(backend(w) - r).max() for w, r in zip(windows, ref)))
    times = {key: [] for key in built}
    for i, window in enumerate(windows):
        for key, backend in built.items():
            if key == 'eager' and i >= max(3, rounds // 2):
                continue
            last = times[key][-1] / 1e3 if times[key] else 0.0
            time.sleep(max(MIN_PAUSE_S, cadence - last))
            t0 = time.perf_counter()
            backend.logits(window)
            times[key].append(1e3 * (time.perf_counter() - t0))
        log(f'  {name} round {i + 1}/{len(windows)}: ' + ', '.join(
            f'{k} {v[-1]:.1f}' for k, v in times.items() if v))
    for key, values in times.items():
        out[f'{p}_{key}_ms'] = float(np.median(values))
    return out


def node_cadence_s():
    """Return the node's default stride: the cadence at which the section times every engine."""
    from skobj_ros.core.params import PARAMS_BY_NAME
    return float(PARAMS_BY_NAME['stride_sec'].default)


def derive(r):
    """Add ``auto_vs_best_*`` and ``int8_speedup_*`` to the report ``r`` (in place)."""
    for m in MODELS:
        auto = r.get(f'peers_{m}_auto_ms')
        allowed = [r.get(f'peers_{m}_{e}_ms')
                   for e in (r.get(f'peers_{m}_auto_may_choose') or '').split(',') if e]
        allowed = [v for v in allowed if v]
        if auto and allowed:
            r[f'auto_vs_best_engine_{m}'] = min(allowed) / auto
        peers = [r[f'peers_{m}_{e}_ms'] for e in FP32_PEERS if r.get(f'peers_{m}_{e}_ms')]
        if auto and peers:
            r[f'auto_vs_best_peer_{m}'] = min(peers) / auto
        fp32 = [r[f'peers_{m}_{e}_ms'] for e in ('fp32',) + FP32_PEERS
                if r.get(f'peers_{m}_{e}_ms')]
        int8 = r.get(f'peers_{m}_openvino_int8_ms')
        if fp32 and int8:
            r[f'int8_speedup_{m}'] = min(fp32) / int8
    return r


def goals(r):
    """Return ``{goal key: met}`` of the section's figures present in ``r``."""
    met = {}
    ratios = [r.get(f'auto_vs_best_engine_{m}') for m in MODELS]
    if all(v is not None for v in ratios):
        met['peers_auto'] = min(ratios) >= 0.95
    pc3d = [(r.get(f'int8_speedup_{m}'), r.get(f'int8_top1_agreement_{m}'))
            for m in ('paper_pc3d', 'bundled_pc3d')]
    if all(s is not None and a is not None for s, a in pc3d):
        met['peers_int8'] = all(s >= 1.6 and a >= 0.99 for s, a in pc3d)
    return met


def rows(r):
    """Return the section's table rows: one per model, ms per engine."""
    out = []
    for m in MODELS:
        if r.get(f'peers_{m}_fp32_ms') is None:
            continue

        def ms(e):
            v = r.get(f'peers_{m}_{e}_ms')
            return '-' if v is None else f'{v:.1f}'
        ratio = r.get(f'auto_vs_best_engine_{m}')
        agreement = r.get(f'int8_top1_agreement_{m}')
        out.append((f'peers {m} ({r.get(f"peers_{m}_window_shape")})',
                    f'auto {ms("auto")} ms',
                    '' if ratio is None else f'{ratio:.2f}x best engine',
                    ', '.join(f'{e} {ms(e)}' for e in ENGINES[:-1] + EXTRA)
                    + f' ms; int8 {_fmt(r.get(f"int8_speedup_{m}"))}x fp32, top-1 = fp32 on '
                    + ('-' if agreement is None else f'{100 * agreement:.1f}')
                    + f' %; auto -> {r.get(f"peers_{m}_auto_choice")}'))
    return out


def _fmt(value):
    return '-' if value is None else f'{value:.2f}'


def bench_peers(rounds=8, log=print, models=MODELS):
    """Return the section's figures for ``models`` (a model that cannot be built says why)."""
    out = {}
    with tempfile.TemporaryDirectory(prefix='skobj_peers_') as tmp:
        paths = _checkpoints(tmp)
        for name in models:
            if not paths.get(name):
                out[f'peers_{name}_unavailable'] = 'no such model in this install'
                continue
            log(f'  peers: {name} ...')
            try:
                out.update(bench_model(name, str(paths[name]), rounds, log))
            except Exception as exc:  # noqa: BLE001 - one model must not hide the others
                from skobj_ros.errors import one_line
                out[f'peers_{name}_unavailable'] = one_line(exc)
                log(f'  peers: {name} failed: {one_line(exc)}')
    return out
