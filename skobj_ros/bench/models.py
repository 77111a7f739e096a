"""
Inference benchmark: every backend on the same windows, eager measured in the same run.

Windows are timed one at a time, interleaved across backends, so a change
of load from other jobs during the run hits all of them alike; medians are
reported. The fp32-vs-bf16 top-1 agreement runs over the whole window set,
the eager comparisons (slow) over its first few windows.
"""

import time

import numpy as np

from skobj_ros.backends import cpu_features, make_backend, OneDNNBackend
from skobj_ros.encoding import pipeline_for
import torch


def encoded_windows(meta, count, seed=0):
    """
    Return ``count`` encoded windows ``[C, T, H, W]`` and where they came from.

    Clips of the synthetic test split (``skobj_ros.datasets.synth``) when it is
    available, else windows of the benchmark scene at random times.
    """
    pipeline = pipeline_for(meta)
    try:
        from skobj_ros.datasets import synth
        clips = synth.generate_dataset(0, count, seed=seed)['annotations']
        source = f'skobj_ros.datasets.synth test split (seed {seed})'
    except (ImportError, AttributeError):
        from skobj_ros.bench.scene import Scene
        rng = np.random.default_rng(seed)
        clips = [Scene(seed=int(s)).clip(start=float(t))
                 for s, t in zip(rng.integers(0, 1 << 30, count), rng.uniform(0, 60, count))]
        source = f'benchmark scene (seed {seed})'
    return [pipeline(dict(c))['imgs'] for c in clips], source


def _timed(backend, window):
    t0 = time.perf_counter()
    logits = backend.logits(window)
    return logits, 1e3 * (time.perf_counter() - t0)


def bench_backends(model, meta, windows, eager_runs=5, engine_runs=5, fallbacks=True,
                   log=print):
    """
    Build and time eager, fp32 and bf16 (+ dense-stem and channels-last variants); return figures.

    Start-up is the backend's construction with its first window (weight
    packing, warm-up). Keys end in ``_ms`` (median per window), ``_s``
    (start-up) or name the comparison. ``fallbacks`` adds the same plans
    with the dense stem (what a dense input, or a build without the sparse
    kernel, costs) and the channels-last engines, timed on ``engine_runs``
    windows.
    """
    shape = (meta.in_channels, meta.clip_len, *meta.heatmap_size)
    native = cpu_features()['native_bf16']
    out = {}
    built = {}
    kinds = ['fp32'] + (['bf16'] if native else [])
    plan = [('eager', lambda: make_backend('eager', model, shape))]
    plan += [(kind, lambda kind=kind: make_backend(kind, model, shape, engine='onednn'))
             for kind in kinds]
    if fallbacks:
        dtypes = {'fp32': torch.float32, 'bf16': torch.bfloat16}
        plan += [(f'dense_stem_{kind}', lambda kind=kind: OneDNNBackend(
            model, dtypes[kind], shape, sparse_stem=False)) for kind in kinds]
        plan += [(f'channels_last_{kind}', lambda kind=kind: make_backend(
            kind, model, shape, engine='channels_last')) for kind in kinds]
    for key, build in plan:
        t0 = time.perf_counter()
        built[key] = build()
        out[f'startup_{key}_s'] = time.perf_counter() - t0
    out['fp32_describe'] = built['fp32'].describe()
    out['window_density'] = float(np.mean([np.count_nonzero(w) / w.size for w in windows]))
    t0 = time.perf_counter()
    auto = make_backend('auto', model, shape)
    out['startup_auto_s'] = time.perf_counter() - t0
    out['auto_backend'] = auto.name
    out['auto_engine'] = auto.engine

    times = {key: [] for key in built}
    logits = {key: [] for key in built}
    log(f'  timing {len(windows)} windows ({", ".join(built)}) ...')
    for i, window in enumerate(windows):
        for key, backend in built.items():
            limit = eager_runs if key == 'eager' else (
                engine_runs if key.startswith(('channels_last', 'dense_stem')) else len(windows))
            if i < limit:
                value, ms = _timed(backend, window)
                logits[key].append(value)
                times[key].append(ms)
    for key, values in times.items():
        out[f'{key}_ms'] = float(np.median(values))
        if key != 'eager':
            # Same window, timed back to back: a drift of the load cancels out.
            pairs = [e / v for e, v in zip(times['eager'], values)]
            out[f'{key}_speedup_paired'] = float(np.median(pairs))
    eager = np.stack(logits['eager'])
    for key in built:
        if key == 'eager':
            continue
        n = min(len(eager), len(logits[key]))
        got, want = np.stack(logits[key][:n]), eager[:n]
        out[f'{key}_max_abs_diff_logits'] = float(np.abs(got - want).max())
        out[f'{key}_max_abs_diff_probs'] = float(np.abs(_softmax(got) - _softmax(want)).max())
    if native:
        fp32 = np.stack(logits['fp32']).argmax(axis=1)
        bf16 = np.stack(logits['bf16']).argmax(axis=1)
        out['bf16_top1_agreement'] = float(np.mean(fp32 == bf16))
        out['bf16_top1_disagreements'] = int(np.sum(fp32 != bf16))
    for key in kinds:
        out[f'{key}_stem_windows'] = dict(built[key].stem_counts)
    out['agreement_windows'] = len(windows)
    out['eager_windows'] = len(eager)
    return out


def _softmax(logits):
    e = np.exp(logits - logits.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)
