"""
Encoder benchmark: the package's vectorized heatmaps against a per-point loop.

The reference draws one Gaussian per point with PYSKL's ``generate_a_heatmap``
rule (window ``[int(mu - 3 sigma), int(mu + 3 sigma)]``, merge by maximum),
joints and object centers alike, the way PYSKL's pipeline spends its time.
The reference is :mod:`skobj_ros.encoding.reference`, the one the tests
check the encoder against (to 1e-6).
"""

import time

import numpy as np

from skobj_ros.encoding import Compose, GenerateHeatmaps, HEATMAP_EPS, pipeline_for
from skobj_ros.encoding.reference import reference_heatmaps


def _interleaved_ms(fns, repeats, rounds):
    """
    Return the median ms of each of ``fns``, run in ``rounds`` rounds of ``repeats[i]`` calls.

    Interleaving the calls makes a burst of load from other jobs hit all of
    them alike, as the inference benchmark does for backends.
    """
    times = [[] for _ in fns]
    for _ in range(rounds):
        for fn, count, out in zip(fns, repeats, times):
            for _ in range(count):
                t0 = time.perf_counter()
                fn()
                out.append(time.perf_counter() - t0)
    return [1e3 * float(np.median(t)) for t in times]


def bench_encoder(meta, clip, repeats=4, rounds=5):
    """
    Time the encoder on ``clip`` against the reference; return a dict of figures.

    ``encoder_ms`` is the heatmap step alone (what the reference replaces),
    ``pipeline_ms`` the whole test pipeline a window goes through (sampling,
    object selection, crop, resize, heatmaps). Each of ``rounds`` rounds
    runs the reference once and the other two ``repeats`` times.
    """
    if meta.modality != 'both':
        raise ValueError('the encoder benchmark needs a model with both modalities')
    pipeline = pipeline_for(meta)
    heatmaps = pipeline.transforms[-1]
    if not isinstance(heatmaps, GenerateHeatmaps):
        raise ValueError('the pipeline does not end in GenerateHeatmaps')
    prepared = Compose(pipeline.transforms[:-1])(dict(clip))
    fast = heatmaps(prepared)['imgs']
    want = reference_heatmaps(prepared, meta.heatmap_size, len(meta.joint_names),
                              len(meta.object_classes), sigma=meta.sigma)
    points = int((prepared['keypoint_score'] >= HEATMAP_EPS).sum()
                 + ((prepared['object_score'] >= HEATMAP_EPS)
                    & (prepared['object_class'] >= 0)).sum())
    reference_ms, encoder_ms, pipeline_ms = _interleaved_ms(
        [lambda: reference_heatmaps(prepared, meta.heatmap_size, len(meta.joint_names),
                                    len(meta.object_classes), sigma=meta.sigma),
         lambda: heatmaps(prepared), lambda: pipeline(dict(clip))], [1, repeats, repeats], rounds)
    return {'reference_ms': reference_ms, 'encoder_ms': encoder_ms, 'pipeline_ms': pipeline_ms,
            'speedup': reference_ms / encoder_ms,
            'max_abs_diff': float(np.abs(fast - want).max()), 'points': points,
            'persons': int(clip['keypoint'].shape[0]),
            'objects': int(np.asarray(clip['object_xy']).shape[1])}
