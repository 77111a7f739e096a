"""
Cost per window as the work grows, one factor at a time, per model: the bench's scaling table.

A window's cost is its encoding plus its forward pass (the node's
``encode_ms + inference_ms``), measured on the benchmark scene
(:class:`skobj_ros.bench.scene.Scene`) with the backend ``auto`` picks
here. From the base case (2 persons, 7 objects, a 2 s window, one camera)
one factor changes at a time: persons 1 / 2 / 4, objects 0 / 7 / 70,
window 1 / 2 / 4 s, cameras 1 / 2 / 3. Cameras are timed two ways: their
windows as one batched forward pass (what the node does when windows are
due at the same tick) and one at a time. Every case is reported as wall ms
per window (``_ms``) and as CPU ms per window (``_cpu_ms``,
``time.process_time``: all threads of this process), which other jobs on
shared cores inflate far less than wall time; for cameras also as windows
per CPU-second (``_wpcs``), whose ratio (batched / one at a time) at three
cameras is ``camera_batch_gain``. Repeats are
interleaved so a change of load hits every case alike, and the best of
them is kept: other jobs on shared cores only ever slow a case down.
The number of repeats follows a time budget per model (:func:`repeats_for`):
a 10 ms window timed twice is noise (one camera "batched" and "one at a
time", the same code, differed by 45 % in a quick run), a 300 ms one is not.
"""

import os
import time

import numpy as np

#: Factor -> the values the table walks through; the base case is BASE.
FACTORS = {'persons': (1, 2, 4), 'objects': (0, 7, 70), 'window': (1, 2, 4),
           'cameras': (1, 2, 3)}
BASE = {'persons': 2, 'objects': 7, 'window': 2, 'cameras': 1}
#: Models of the table: paper-size PC3D, the bundled PC3D, the 2D-CNN (when built here).
MODELS = ('paper', 'bundled', 'cnn2d')
FPS = 30.0


def report_keys():
    """Return every key :func:`bench_scaling` reports (see :mod:`skobj_ros.bench.keys`)."""
    keys = ['camera_batch_gain', 'camera_batch_gain_model']
    for m in MODELS:
        keys += [f'scaling_{m}_backend', f'scaling_{m}_repeats', f'scaling_{m}_unavailable',
                 f'scaling_{m}_camera_batch_gain']
        for factor, values in FACTORS.items():
            if factor == 'cameras':
                for n in values:
                    keys += [f'scaling_{m}_cameras{n}_{how}_{what}'
                             for how in ('batched', 'sequential')
                             for what in ('ms', 'cpu_ms', 'wpcs')]
            else:
                keys += [f'scaling_{m}_{factor}{v}_{what}' for v in values
                         for what in ('ms', 'cpu_ms')]
    return tuple(keys)


def scene_clip(persons, objects, window_sec, seed=0):
    """Return one window of the benchmark scene with ``persons`` people and ``objects`` parts."""
    from skobj_ros.bench.scene import Scene
    from skobj_ros.layout import IKEA_OBJECT_CLASSES
    per_class = max(1, -(-objects // len(IKEA_OBJECT_CLASSES)))
    scene = Scene(seed=seed, persons=persons, per_class=per_class)
    clip = scene.clip(seconds=window_sec, fps=FPS)
    for key in ('object_xy', 'object_score', 'object_class'):
        clip[key] = np.ascontiguousarray(clip[key][:, :objects])
    return clip


class _Case:
    """One model's pipeline + backend, timing windows of a given kind."""

    def __init__(self, path):
        from skobj_ros.backends import make_backend
        from skobj_ros.encoding import pipeline_for
        from skobj_ros.networks.checkpoint import load_checkpoint
        model, meta, _ = load_checkpoint(str(path))
        # Prepared at the first window (the warm-up): PC3D and the 2D-CNN take other shapes.
        self.backend = make_backend('auto', model)
        self.pipeline = pipeline_for(meta)
        self.clips = {}

    def clips_for(self, persons, objects, window, cameras):
        key = (persons, objects, window, cameras)
        if key not in self.clips:  # cameras see the same work: one scene per camera seed
            self.clips[key] = [scene_clip(persons, objects, window, seed=c)
                               for c in range(cameras)]
        return self.clips[key]

    def run(self, clips, batched):
        """Encode and classify ``clips``; return (wall s, CPU s)."""
        w0, c0 = time.perf_counter(), time.process_time()
        imgs = [self.pipeline(dict(c))['imgs'] for c in clips]
        if batched and len(imgs) > 1:
            self.backend.logits_batch(np.stack(imgs))
        else:
            for x in imgs:
                self.backend.logits(x)
        return time.perf_counter() - w0, time.process_time() - c0


def _cases():
    """Return the list of (name, factor settings, batched) the table measures."""
    cases = []
    for factor, values in FACTORS.items():
        for v in values:
            settings = dict(BASE, **{factor: v})
            if factor == 'cameras':
                cases += [(f'cameras{v}_batched', settings, True),
                          (f'cameras{v}_sequential', settings, False)]
            else:
                cases.append((f'{factor}{v}', settings, False))
    return cases


def repeats_for(window_s, windows_per_round, budget_s, low=3, high=30):
    """Return how many interleaved rounds of ``windows_per_round`` windows fit ``budget_s``."""
    rounds = budget_s / max(window_s * windows_per_round, 1e-9)
    return int(min(high, max(low, rounds)))


def scale_model(path, repeats=None, log=print, name='model', budget_s=20.0):
    """
    Return the scaling keys (without the ``scaling_<model>_`` prefix) for one checkpoint.

    ``repeats`` None: as many rounds as :func:`repeats_for` fits in ``budget_s``.
    """
    case = _Case(path)
    cases = _cases()
    wall = {c[0]: [] for c in cases}
    cpu = {c[0]: [] for c in cases}
    case.run(case.clips_for(**BASE), False)  # warm-up
    if repeats is None:
        window_s = min(case.run(case.clips_for(**BASE), False)[0] for _ in range(2))
        repeats = repeats_for(window_s, sum(s['cameras'] for _, s, _ in cases), budget_s)
    for _ in range(repeats):
        for label, s, batched in cases:
            clips = case.clips_for(s['persons'], s['objects'], s['window'], s['cameras'])
            if label.startswith('cameras') and batched:
                case.run(clips, True)  # a new batch size prepares its plan first: not timed
            w, c = case.run(clips, batched)
            wall[label].append(w / len(clips))
            cpu[label].append(c)
    out = {'backend': case.backend.describe(), 'repeats': repeats}
    for label, s, batched in cases:
        out[f'{label}_ms'] = 1e3 * float(np.min(wall[label]))
        out[f'{label}_cpu_ms'] = 1e3 * float(np.min(cpu[label])) / s['cameras']
        if label.startswith('cameras'):
            out[f'{label}_wpcs'] = s['cameras'] / max(float(np.min(cpu[label])), 1e-9)
    top = max(FACTORS['cameras'])
    out['camera_batch_gain'] = (out[f'cameras{top}_batched_wpcs']
                                / out[f'cameras{top}_sequential_wpcs'])
    log(f'  scaling {name} (CPU ms / window): ' + ', '.join(
        f'{k[:-7]} {v:.1f}' for k, v in out.items() if k.endswith('_cpu_ms')) +
        f'; camera batch gain x{out["camera_batch_gain"]:.2f}')
    return out


def cnn2d_checkpoint(tmp):
    """Return a random-weight 2D-CNN checkpoint path, or (None, why) when this build has none."""
    try:
        from skobj_ros.networks.checkpoint import make_random_checkpoint
        path = os.path.join(tmp, 'random_cnn2d.safetensors')
        make_random_checkpoint(path, seed=0, model_type='cnn2d')
        return path, None
    except (ImportError, TypeError, ValueError) as exc:
        return None, f'no 2D-CNN model type in this build ({type(exc).__name__})'


def bench_scaling(paths, quick=False, log=print, tmp=None):
    """
    Return the scaling keys for the models in ``paths`` ({'paper': path, 'bundled': path}).

    A model without a path (no bundled model, no 2D-CNN in this build) gets
    ``scaling_<model>_unavailable`` and no figures.
    """
    import tempfile
    paths = dict(paths)
    out = {}
    with tempfile.TemporaryDirectory(prefix='skobj_scaling_', dir=tmp) as where:
        if 'cnn2d' not in paths:
            paths['cnn2d'], why = cnn2d_checkpoint(where)
            if why:
                out['scaling_cnn2d_unavailable'] = why
        for name in MODELS:
            if not paths.get(name):
                out.setdefault(f'scaling_{name}_unavailable', 'no such model here')
                continue
            got = scale_model(paths[name], log=log, name=name, budget_s=8.0 if quick else 20.0)
            out.update({f'scaling_{name}_{k}': v for k, v in got.items()})
    for name in ('bundled', 'paper', 'cnn2d'):  # the node's default model first
        if out.get(f'scaling_{name}_camera_batch_gain') is not None:
            out['camera_batch_gain'] = out[f'scaling_{name}_camera_batch_gain']
            out['camera_batch_gain_model'] = name
            break
    return out


def table_rows(r):
    """Return (what, value, vs, note) rows: one per model and factor."""
    rows = []
    for m in MODELS:
        if r.get(f'scaling_{m}_unavailable'):
            rows.append((f'scaling {m}', '-', '', r[f'scaling_{m}_unavailable']))
            continue
        if r.get(f'scaling_{m}_persons2_ms') is None:
            continue
        for factor, values in FACTORS.items():
            if factor == 'cameras':
                cells = [f'{n}: {r[f"scaling_{m}_cameras{n}_batched_cpu_ms"]:.0f} / '
                         f'{r[f"scaling_{m}_cameras{n}_sequential_cpu_ms"]:.0f}' for n in values]
                note = (f'CPU ms / window batched / one at a time; camera_batch_gain '
                        f'{r[f"scaling_{m}_camera_batch_gain"]:.2f}x (windows per CPU-s)')
            else:
                cells = [f'{v}: {r[f"scaling_{m}_{factor}{v}_cpu_ms"]:.0f}' for v in values]
                note = 'CPU ms / window (wall: ' + ', '.join(
                    f'{r[f"scaling_{m}_{factor}{v}_ms"]:.0f}' for v in values) + ')'
            rows.append((f'scaling {m} {factor}', ', '.join(cells), '', note))
    return rows
