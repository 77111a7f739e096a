"""
Bench section ``cnn2d``: the 2D-CNN's window against the paper-size PC3D window, same run.

The full-width ResNet-50 (random weights) classifies the skeleton image of a
2 s window of the benchmark scene (2 persons, 70 objects) at 224 x 224; the
paper-size PC3D (SlowOnly-R50, 24 x 48 x 56 x 56, random weights) encodes
and classifies the same window with its fastest backend here (``auto``).
All of them are timed one window at a time, interleaved round by round, so
a change of load from other jobs hits every figure alike; medians are
reported.  Keys start with ``cnn2d_``; the goals are
:data:`GOALS` (checked by :func:`goals`).
"""

import os
import tempfile
import time

import numpy as np

#: (key, description) of the 2D-CNN's goals.
GOALS = (
    ('cnn2d_fp32', '2D-CNN fp32 >= 3x eager, |probs - eager| <= 1e-4'),
    ('cnn2d_window', '2D-CNN window (encode + classify) <= 1/4 of the paper-size PC3D window'),
)

INPUT_SIZE = (224, 224)


def _median_ms(times):
    return float(np.median(times)) * 1e3 if times else None


def bench_cnn2d(rounds=5, seconds=2.0, log=print):
    """Return the ``cnn2d_*`` figures (see module doc); ``rounds`` windows per candidate."""
    from skobj_ros.backends import BackendUnavailable, make_backend
    from skobj_ros.bench.machine import network_gflop
    from skobj_ros.bench.scene import Scene
    from skobj_ros.encoding import pipeline_for
    from skobj_ros.networks.checkpoint import load_checkpoint, make_random_checkpoint
    clip = Scene(seed=0).clip(seconds=seconds)
    out = {'cnn2d_window_frames': int(clip['total_frames'])}
    with tempfile.TemporaryDirectory(prefix='skobj_cnn2d_bench_') as tmp:
        cnn_path = os.path.join(tmp, 'resnet50.safetensors')
        pc3d_path = os.path.join(tmp, 'pc3d.safetensors')
        make_random_checkpoint(cnn_path, seed=0, model_type='cnn2d', input_size=INPUT_SIZE)
        make_random_checkpoint(pc3d_path, seed=0)
        cnn, cnn_meta, _ = load_checkpoint(cnn_path)
        pc3d, pc3d_meta, _ = load_checkpoint(pc3d_path)
    cnn_encode, pc3d_encode = pipeline_for(cnn_meta), pipeline_for(pc3d_meta)
    image = cnn_encode(dict(clip))['imgs']
    heatmaps = pc3d_encode(dict(clip))['imgs']
    out['cnn2d_input_shape'] = 'x'.join(str(s) for s in image.shape)
    out['cnn2d_parameters'] = sum(p.numel() for p in cnn.parameters())
    out['cnn2d_gflop'] = network_gflop(cnn, image.shape)

    backends = {'eager': make_backend('eager', cnn, input_shape=image.shape),
                'fp32': make_backend('fp32', cnn, input_shape=image.shape)}
    try:
        backends['channels_last_fp32'] = make_backend('fp32', cnn, input_shape=image.shape,
                                                      engine='channels_last')
    except BackendUnavailable as exc:
        out['cnn2d_channels_last_fp32_reason'] = str(exc)
    try:
        backends['bf16'] = make_backend('bf16', cnn, input_shape=image.shape)
    except BackendUnavailable as exc:
        out['cnn2d_bf16_ms'] = None
        out['cnn2d_bf16_reason'] = str(exc)
    pc3d_backend = make_backend('auto', pc3d, input_shape=heatmaps.shape)
    out['cnn2d_fp32_describe'] = backends['fp32'].describe()
    out['cnn2d_pc3d_backend'] = pc3d_backend.describe()

    ref = backends['eager'](image)
    for name, backend in backends.items():
        if name != 'eager':
            out[f'cnn2d_{name}_max_abs_diff_probs'] = float(np.abs(backend(image) - ref).max())
    times = {name: [] for name in list(backends) + ['encode', 'pc3d_encode', 'pc3d']}
    for i in range(int(rounds)):
        t0 = time.perf_counter()
        image = cnn_encode(dict(clip))['imgs']
        times['encode'].append(time.perf_counter() - t0)
        for name, backend in backends.items():
            t0 = time.perf_counter()
            backend(image)
            times[name].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        heatmaps = pc3d_encode(dict(clip))['imgs']
        times['pc3d_encode'].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        pc3d_backend(heatmaps)
        times['pc3d'].append(time.perf_counter() - t0)
        log(f'  cnn2d round {i + 1}/{rounds}: ' + ', '.join(
            f'{k} {1e3 * v[-1]:.1f}' for k, v in times.items()))
    for name in backends:
        out[f'cnn2d_{name}_ms'] = _median_ms(times[name])
    out['cnn2d_encoder_ms'] = _median_ms(times['encode'])
    out['cnn2d_pc3d_encoder_ms'] = _median_ms(times['pc3d_encode'])
    out['cnn2d_pc3d_classify_ms'] = _median_ms(times['pc3d'])
    fastest = min((k for k in ('fp32', 'bf16') if out.get(f'cnn2d_{k}_ms') is not None),
                  key=lambda k: out[f'cnn2d_{k}_ms'])
    out['cnn2d_window_backend'] = fastest
    # Per round: encode + classify of one window, so both sums see the same load.
    cnn_window = [a + b for a, b in zip(times['encode'], times[fastest])]
    pc3d_window = [a + b for a, b in zip(times['pc3d_encode'], times['pc3d'])]
    out['cnn2d_window_ms'] = _median_ms(cnn_window)
    out['cnn2d_pc3d_window_ms'] = _median_ms(pc3d_window)
    out['cnn2d_fp32_speedup'] = out['cnn2d_eager_ms'] / out['cnn2d_fp32_ms']
    out['cnn2d_window_fraction'] = out['cnn2d_window_ms'] / out['cnn2d_pc3d_window_ms']
    return out


def derive(r):
    """
    Add the 2D-CNN's share of the fp32 matmul peak and the speed-up the peak allows (in place).

    The fp32 goal is a ratio to eager; when eager itself runs near the peak,
    ``cnn2d_fp32_speedup_ceiling`` (eager time / the dense floor at the
    measured peak) says how far any fp32 plan could go on this CPU.
    """
    peak, gflop = r.get('peak_fp32_gflops'), r.get('cnn2d_gflop')
    if not peak or not gflop:
        return r
    floor_ms = 1e3 * gflop / peak
    r['cnn2d_fp32_floor_ms'] = floor_ms
    if r.get('cnn2d_fp32_ms'):
        r['cnn2d_fp32_gflops'] = gflop / (r['cnn2d_fp32_ms'] / 1e3)
        r['cnn2d_fp32_peak_fraction'] = r['cnn2d_fp32_gflops'] / peak
    if r.get('cnn2d_eager_ms'):
        r['cnn2d_eager_gflops'] = gflop / (r['cnn2d_eager_ms'] / 1e3)
        r['cnn2d_fp32_speedup_ceiling'] = r['cnn2d_eager_ms'] / floor_ms
    return r


def goals(r):
    """Return ``{goal key: met}`` for the ``cnn2d_*`` figures present in the report ``r``."""
    met = {}
    if r.get('cnn2d_fp32_speedup') is not None:
        met['cnn2d_fp32'] = (r['cnn2d_fp32_speedup'] >= 3.0
                             and r['cnn2d_fp32_max_abs_diff_probs'] <= 1e-4)
    if r.get('cnn2d_window_fraction') is not None:
        met['cnn2d_window'] = r['cnn2d_window_fraction'] <= 0.25
    return met


def rows(r):
    """Return the section's table rows ``(what, value, vs baseline, note)``."""
    def ms(key):
        value = r.get(key)
        return '-' if value is None else f'{value:.1f} ms'
    if r.get('cnn2d_eager_ms') is None or r.get('cnn2d_fp32_speedup') is None:
        return []
    out = [
        ('2D-CNN eager (ResNet-50)', ms('cnn2d_eager_ms'), '',
         f'{r.get("cnn2d_input_shape")} image, {r.get("cnn2d_window_frames")} frames, '
         f'{r.get("cnn2d_parameters")} parameters'),
        ('2D-CNN fp32 (oneDNN plan)', ms('cnn2d_fp32_ms'),
         f'{r["cnn2d_fp32_speedup"]:.2f}x',
         f'{r.get("cnn2d_fp32_describe")}; |d probs| '
         f'{r.get("cnn2d_fp32_max_abs_diff_probs") or 0:.1e}'),
    ]
    if r.get('cnn2d_fp32_peak_fraction') is not None:
        out.append(('2D-CNN fp32 share of the fp32 matmul peak',
                    f'{r["cnn2d_fp32_peak_fraction"]:.2f}',
                    f'ceiling {r["cnn2d_fp32_speedup_ceiling"]:.2f}x',
                    f'{r["cnn2d_gflop"]:.1f} GFLOP; floor {r["cnn2d_fp32_floor_ms"]:.1f} ms at '
                    f'{r["peak_fp32_gflops"]:.0f} GFLOP/s; eager at '
                    f'{r["cnn2d_eager_gflops"] / r["peak_fp32_gflops"]:.2f} of the peak'))
    if r.get('cnn2d_channels_last_fp32_ms') is not None:
        out.append(('2D-CNN fp32 channels-last eager', ms('cnn2d_channels_last_fp32_ms'),
                    f'{r["cnn2d_eager_ms"] / r["cnn2d_channels_last_fp32_ms"]:.2f}x',
                    'fallback engine'))
    if r.get('cnn2d_bf16_ms') is not None:
        out.append(('2D-CNN bf16', ms('cnn2d_bf16_ms'),
                    f'{r["cnn2d_eager_ms"] / r["cnn2d_bf16_ms"]:.2f}x',
                    f'|d probs| {r.get("cnn2d_bf16_max_abs_diff_probs") or 0:.1e}'))
    else:
        out.append(('2D-CNN bf16', 'null', '', r.get('cnn2d_bf16_reason') or ''))
    out += [
        ('2D-CNN encoder (skeleton image)', ms('cnn2d_encoder_ms'), '',
         'main person, most relevant objects, OpenCV resize'),
        ('2D-CNN window (encode + classify)', ms('cnn2d_window_ms'),
         '-' if r.get('cnn2d_window_fraction') is None
         else f'{r["cnn2d_window_fraction"]:.3f} of PC3D',
         f'{r.get("cnn2d_window_backend")}; paper-size PC3D window '
         f'{ms("cnn2d_pc3d_window_ms")} (encode {ms("cnn2d_pc3d_encoder_ms")}, '
         f'{r.get("cnn2d_pc3d_backend")})'),
    ]
    return out
