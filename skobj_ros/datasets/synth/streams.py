"""Continuous streams of back-to-back actions (the demo source, the demo bag)."""

import numpy as np
from skobj_ros.datasets.synth.body import dominant_hand, make_subject, PROGRAMS, solve_pose
from skobj_ros.datasets.synth.clips import render, stream_rngs
from skobj_ros.datasets.synth.common import (ACTIONS, FLOOR_Z, FPS, IMG_SHAPE, label_index, LEG,
                                             randomization, SHELF, smoothstep, SPECS, TABLE_TOP,
                                             TABLE_Z, VIEWS)
from skobj_ros.datasets.synth.detector import project, sample_camera
from skobj_ros.datasets.synth.scene import leg_slots, obj, SCRIPTS


# continuous streams of back-to-back actions

_TABLE_KINDS = ('flip_top', 'flip_table', 'push', 'rotate')


def _assembly_program(rng, n_segments=None):
    """Return a plausible LACK-style label sequence, cycled to ``n_segments``."""
    seq = ['flip table top']
    for _ in range(4):
        seq.append('pick up leg')
        if rng.random() < 0.15:
            seq += ['lay down leg', 'pick up leg']
        seq += ['align leg screw with table thread', 'spin leg']
        if rng.random() < 0.4:
            seq.append('spin leg')
        seq.append('tighten leg')
        if rng.random() < 0.3:
            seq.append('NA')
    seq += ['flip table', 'pick up shelf', 'attach shelf to table', 'push table',
            'rotate table', 'NA']
    if n_segments is None:
        return seq
    return [seq[i % len(seq)] for i in range(int(n_segments))]


def _initial_world(rng, subject):
    top = obj(TABLE_TOP, [rng.uniform(-0.1, 0.1), rng.uniform(0.6, 0.75), FLOOR_Z],
              yaw=rng.uniform(-0.2, 0.2), upside_down=False)
    world = [top]
    side = dominant_hand(subject)[1]
    for k in range(4):
        world.append(obj(LEG, [-side * (0.55 + 0.09 * k), rng.uniform(0.3, 0.45), FLOOR_Z]))
    world.append(obj(SHELF, [side * rng.uniform(0.6, 0.8), rng.uniform(0.5, 0.8), FLOOR_Z]))
    return world


def _nearest(objs, idx):
    if not idx:
        return None
    d = [np.hypot(*objs[i]['pos'][:2]) for i in idx]
    return idx[int(np.argmin(d))]


def _scene_from_world(world, spec, origin, sc, subject, side, held_idx):
    """Express the world in the worker's frame and pick the part this action moves."""
    _, kind, _, program, cls = spec
    objs = [dict(o, pos=o['pos'] - origin) for o in world]
    tops = [i for i, o in enumerate(objs) if o['cls'] == TABLE_TOP]
    table = tops[0] if tops else None
    of_cls = [i for i, o in enumerate(objs) if o['cls'] == cls]

    def new(pos):
        world.append(obj(cls, np.asarray(pos) + origin))
        objs.append(dict(world[-1], pos=np.asarray(pos, dtype=float)))
        return len(objs) - 1

    scene = {'objects': objs, 'table': table, 'side': side}
    if kind == 'pick':
        free = [i for i in of_cls if not objs[i]['attached'] and i != held_idx]
        if not free:
            free = [i for i in of_cls if i != held_idx]
        target = _nearest(objs, free)
        if target is None:
            target = new([side * 0.3, 0.5, FLOOR_Z])
    elif kind == 'place':
        target = held_idx if held_idx is not None and objs[held_idx]['cls'] == cls else None
        if target is None:
            target = _nearest(objs, of_cls)
        if target is None:
            target = new([0.0, 0.35, 0.55 * subject['height']])
        if program == 'attach' and table is not None:
            p = objs[table]['pos']
            scene['dest'] = np.array([p[0], p[1], max(p[2] - 0.35, FLOOR_Z + 0.05)])
        else:
            scene['dest'] = np.array([side * sc.uniform(-0.1, 0.35), sc.uniform(0.4, 0.7),
                                      FLOOR_Z])
    elif kind == 'corner':
        target = held_idx if held_idx in of_cls else None
        if target is None:
            att = [i for i in of_cls if objs[i]['attached']]
            target = att[-1] if att else _nearest(objs, of_cls)
        if target is None:
            target = new([side * 0.3, 0.5, FLOOR_Z])
        if table is not None and not objs[target]['attached'] and program != 'idle':
            slots = leg_slots(objs[table])
            taken = [np.linalg.norm(slots - objs[i]['pos'], axis=1) < 0.05
                     for i in of_cls if objs[i]['attached']]
            free = ~np.any(taken, 0) if taken else np.ones(4, bool)
            dist = np.where(free | ~free.any(), np.hypot(slots[:, 0], slots[:, 1]), np.inf)
            objs[target]['pos'] = slots[int(np.argmin(dist))]
            objs[target]['attached'] = world[target]['attached'] = True
    else:
        target = table
        if target is None:
            cls = TABLE_TOP
            target = new([0.0, 0.65, TABLE_Z])
            world[target].update(yaw=0.0, upside_down=False)
            objs[target].update(yaw=0.0, upside_down=False)
            scene['table'] = target
    scene['target'] = target
    return scene


def _update_table(world, target, ctx):
    """Carry the table top's orientation through a rigid table action."""
    top = world[target]
    x = ctx['rot'][-1] @ np.array([np.cos(top['yaw']), np.sin(top['yaw']), 0.0])
    top['yaw'] = float(np.arctan2(x[1], x[0]))
    if ctx['kind'] == 'flip':
        top['upside_down'] = not top['upside_down']


def generate_stream(labels=None, n_segments=None, seed=0, fps=FPS, subject=None, view=None,
                    img_shape=IMG_SHAPE, blend_s=0.5, truth=False, views=None, randomize=None):
    """
    Generate a continuous recording of back-to-back actions with per-frame labels.

    ``labels`` (names or indices) defaults to a LACK-style assembly sequence
    cut or cycled to ``n_segments``.  One subject, one camera and one set of
    parts persist across segments: parts stay where an action left them, a
    held part rides with the hands, and each segment's first ``blend_s``
    seconds blend the body (and any part the script places) out of the
    previous segment's last frame, so nothing teleports.

    Returns a dict with the clip arrays over the whole stream plus ``stamp``
    (float64 seconds), ``label`` (int64 per frame), ``segments`` (list of
    ``(start, stop, label)``), ``classes`` and ``fps``.

    ``views`` (e.g. ``VIEWS``) films the same scene, frame for frame, through
    one more camera per view as well: ``out['views'][view]`` holds that
    camera's clip arrays (its own camera pose, keypoint noise and detector
    errors; the same body, parts and labels). The main stream is unchanged
    by it (the extra cameras draw from their own random streams).

    ``randomize`` (``demo``, the default, or ``wide``; see
    :class:`~skobj_ros.datasets.synth.common.Randomization`) sets the ranges
    of the worker, the camera (``wide``: a share filmed from ``around`` the
    bench) and the pose estimator's noise and style.
    """
    r = randomization(randomize)
    rng = np.random.default_rng(seed)
    if subject is None:
        subject = make_subject(rng, 'stream', r)
    if view is None:
        view = VIEWS[int(rng.integers(len(VIEWS)))]
        if r.around and rng.random() < r.around:
            view = 'around'
    if labels is None:
        labels = _assembly_program(rng, n_segments)
    labels = [label_index(x) for x in labels]
    if not labels:
        raise ValueError('a stream needs at least one segment')
    cam = sample_camera(rng, view, img_shape, r)
    world = _initial_world(rng, subject)
    origin = np.zeros(3)
    held_idx, last = None, None
    joints, tracks, helds, frame_labels, segments = [], [], [], [], []
    start = 0
    for lab in labels:
        spec = SPECS[lab]
        st = stream_rngs(rng)
        sgn = dominant_hand(subject)[1]
        side = sgn if st['scene'].random() < 0.75 else -sgn
        scene = _scene_from_world(world, spec, origin, st['scene'], subject, side, held_idx)
        scene['stream'] = True
        if spec.script == 'flip' and any(o['attached'] for o in scene['objects']):
            # a table with legs lands on its legs (or its top): keep it above the floor
            top = scene['objects'][scene['target']]
            scene['rise'] = (TABLE_Z if top['upside_down'] else FLOOR_Z) - top['pos'][2]
        out = SCRIPTS[spec.script](scene, st['scene'], subject, fps)
        if spec.program == 'idle':
            out['moved'] = {}  # standing by leaves every part exactly where it is
        body = PROGRAMS[spec.program](out, scene, st['body'], subject, fps)
        n = out['n']
        j = solve_pose(subject, body['root'], body['w'], body['focus'], body['lean'], fps) + origin
        nb = max(1, min(int(round(blend_s * fps)), n))
        fade = (1.0 - smoothstep(np.arange(nb) / nb, 0.0, 1.0))[:, None]
        if last is not None:
            j[:nb] += (last - j[0]) * fade[..., None]
        tr = np.repeat(np.array([o['pos'] for o in world])[:, None], n, 1)
        hd = np.zeros((len(world), n), bool)
        for i, (path, held) in out['moved'].items():
            p = path + origin
            p[:nb] += (world[i]['pos'] - p[0]) * fade
            tr[i], hd[i] = p, held
        if held_idx is not None and held_idx not in out['moved']:
            mid = j[:, 9:11].mean(1)
            tr[held_idx] = mid + (world[held_idx]['pos'] - mid[0])
            hd[held_idx] = True
        # the new state
        for i in range(len(world)):
            world[i]['pos'] = tr[i, -1].copy()
        if spec.script == 'pick':
            held_idx = scene['target']
        elif spec.script in ('place', 'corner'):
            if held_idx == scene['target']:
                held_idx = None
            if spec.program == 'attach':
                world[scene['target']]['attached'] = True
        else:
            _update_table(world, scene['target'], out['ctx'])
        origin = origin + np.append(body['root'][-1], 0.0)
        last = j[-1]
        joints.append(j)
        tracks.append(tr)
        helds.append(hd)
        frame_labels.append(np.full(n, lab, np.int64))
        segments.append((start, start + n, lab))
        start += n
    # parts created mid-stream exist (still) from the start
    n_obj = len(world)
    full = np.zeros((n_obj, start, 3))
    held = np.zeros((n_obj, start), bool)
    for (a, b, _), tr, hd in zip(segments, tracks, helds):
        full[:len(tr), a:b], held[:len(hd), a:b] = tr, hd
        for i in range(len(tr), n_obj):
            full[i, a:b] = next(t[i, 0] for t in tracks if len(t) > i)
    st = stream_rngs(rng)
    persons = [np.concatenate(joints, 0)]
    classes = [o['cls'] for o in world]
    clip, clean, det = render(persons, full, classes, held, cam, st, img_shape, fps, r)
    if views is not None:
        clip['views'] = {}
        for i, name in enumerate(views):
            vrng = np.random.default_rng([int(seed), 1 + i])
            vcam = sample_camera(vrng, name, img_shape, r)
            clip['views'][name] = render(persons, full, classes, held, vcam, stream_rngs(vrng),
                                         img_shape, fps, r)[0]
    if truth:
        clip['truth'] = {
            'joints3d': np.stack(persons), 'keypoint': clean.astype(np.float32),
            'object_track': project(full, cam).astype(np.float32), 'object_track3d': full,
            'object_track_class': np.asarray(classes, dtype=np.int64), 'held': held,
            'is_fp': det['is_fp'], 'instance': det['instance'], 'camera': cam,
            'subject': subject,
        }
    clip.update(stamp=np.arange(start) / float(fps), label=np.concatenate(frame_labels),
                segments=segments, classes=ACTIONS, fps=fps, view=view, subject=subject['id'])
    return clip
