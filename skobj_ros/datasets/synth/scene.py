"""Scenes (the parts present at the start of a clip) and object scripts (what the parts do)."""

import numpy as np
from skobj_ros.datasets.synth.common import (FLOOR_Z, frames, LEG, LEG_HALF, LEG_INSET, phase_ramp,
                                             rot_x, rot_z, SHELF, smooth_noise, smoothstep,
                                             TABLE_TOP, TABLE_Z)
from skobj_ros.layout import IKEA_OBJECT_CLASSES


# scenes: the parts present at the start of a clip, in the worker's frame

# (x right, y forward, z up, meters; the worker stands at the origin)

def obj(cls, pos, attached=False, **extra):
    return dict(cls=int(cls), pos=np.asarray(pos, dtype=float), attached=bool(attached), **extra)


def leg_slots(top):
    corners = np.array([[-1, -1, 0], [1, -1, 0], [-1, 1, 0], [1, 1, 0]], dtype=float)
    up = 1.0 if top['upside_down'] else -1.0
    return top['pos'] + corners * LEG_INSET @ rot_z(top['yaw']).T + [0.0, 0.0, up * LEG_HALF]


def _pile(bg, side):
    return [-side * bg.uniform(0.45, 0.85), bg.uniform(0.1, 0.8), FLOOR_Z]


def _clutter(objects, bg, exclude):
    """Add loose parts lying around, independent of the label."""
    for c in range(len(IKEA_OBJECT_CLASSES)):
        present = bg.random() < 0.2
        pos = [bg.uniform(-1.1, 1.1), bg.uniform(0.8, 1.5), FLOOR_Z]
        if present and c not in exclude:
            objects.append(obj(c, pos))


def _scene_corner(cls, sc, bg, subject, side):
    top_z = FLOOR_Z if sc.random() < 0.55 else sc.uniform(0.3, 0.5)
    top = obj(TABLE_TOP, [sc.uniform(-0.15, 0.15), sc.uniform(0.5, 0.75), top_z],
              yaw=sc.uniform(-0.3, 0.3), upside_down=True)
    slots = leg_slots(top)
    near = 1 if side > 0 else 0
    objects = [obj(LEG, slots[near], attached=True), top]
    for k in range(4):
        u, pile = bg.random(), _pile(bg, side)
        if k == near:
            continue
        if u < 0.45:
            objects.append(obj(LEG, slots[k], attached=True))
        elif u < 0.75:
            objects.append(obj(LEG, pile))
    _clutter(objects, bg, (TABLE_TOP, LEG))
    return {'objects': objects, 'target': 0, 'table': 1, 'side': side}


def _scene_pick(cls, sc, bg, subject, side):
    p0 = np.array([side * sc.uniform(0.0, 0.35), sc.uniform(0.35, 0.65), sc.uniform(FLOOR_Z, 0.8)])
    objects = [obj(cls, p0)]
    n_same = bg.integers(0, 4) if cls == LEG else bg.integers(0, 2)
    for _ in range(n_same):
        off = [bg.choice([-1, 1]) * bg.uniform(0.08, 0.3), bg.uniform(-0.1, 0.25), 0.0]
        objects.append(obj(cls, p0 + off))
    _clutter(objects, bg, (cls,))
    return {'objects': objects, 'target': 0, 'table': None, 'side': side}


def _scene_place(cls, sc, bg, subject, side):
    carry = [sc.uniform(-0.08, 0.08), sc.uniform(0.25, 0.4),
             subject['height'] * sc.uniform(0.5, 0.6)]
    dest = np.array([side * sc.uniform(-0.1, 0.35), sc.uniform(0.4, 0.7),
                     sc.uniform(FLOOR_Z, 0.6)])
    objects = [obj(cls, carry, held=True)]
    if bg.random() < 0.5:
        objects.append(obj(cls, _pile(bg, side)))
    _clutter(objects, bg, (cls,))
    return {'objects': objects, 'target': 0, 'table': None, 'side': side, 'dest': dest}


def _scene_table(kind, sc, bg, subject, side):
    upright = kind in ('push', 'rotate')
    z = TABLE_Z if upright else sc.uniform(0.2, 0.45)
    top = obj(TABLE_TOP, [sc.uniform(-0.15, 0.15), sc.uniform(0.55, 0.75), z],
              yaw=sc.uniform(-0.35, 0.35), upside_down=not upright)
    objects = [top]
    if kind == 'flip_top':
        for _ in range(bg.integers(0, 5)):
            objects.append(obj(LEG, _pile(bg, side)))
    else:
        objects += [obj(LEG, p, attached=True) for p in leg_slots(top)]
    if upright and bg.random() < 0.5:
        objects.append(obj(SHELF, top['pos'] - [0.0, 0.0, 0.3], attached=True))
    _clutter(objects, bg, (TABLE_TOP, LEG))
    return {'objects': objects, 'target': 0, 'table': 0, 'side': side}


SCENES = {
    'corner': _scene_corner, 'pick': _scene_pick, 'place': _scene_place,
    'flip_top': lambda c, *a: _scene_table('flip_top', *a),
    'flip_table': lambda c, *a: _scene_table('flip_table', *a),
    'push': lambda c, *a: _scene_table('push', *a),
    'rotate': lambda c, *a: _scene_table('rotate', *a),
}


# object scripts: what the parts do; they never look at the body

def _approach(target_xy, reach):
    """Root displacement that brings a target within horizontal reach."""
    d = float(np.hypot(*target_xy))
    if d <= reach:
        return np.zeros(2)
    return np.asarray(target_xy) / d * min(d - reach, 0.8)


def _walk(tau, n, fps, disp, a, b, speed=1.0):
    """Root path that covers ``disp`` by ``tau == b``, starting early enough to walk it."""
    need = float(np.hypot(*disp)) * fps / (speed * n)
    a = max(min(a, b - need), 0.0)
    return disp[None] * smoothstep(tau, a, min(max(b, a + need), 1.0))[:, None]


def _script_corner(scene, sc, subject, fps):
    n = frames(sc, 1.2, 5.8, subject, fps)
    tau = phase_ramp(n)
    leg = scene['objects'][scene['target']]['pos']
    path = leg + smooth_noise(sc, n, 3, fps, 1.0, 0.003)
    path[:, 2] -= sc.uniform(0.0, 0.012) * tau
    held = np.full(n, sc.random() < 0.6)
    root = _walk(tau, n, fps, _approach(leg[:2], 0.45), 0.0, 0.15)
    top = scene['objects'][scene['table']] if scene.get('table') is not None else None
    up = 1.0 if top is None or top['upside_down'] else -1.0
    center = top['pos'] if top is not None else leg - [0.0, -LEG_INSET, up * LEG_HALF]
    ctx = {'leg': path, 'thread': path - [0.0, 0.0, up * LEG_HALF * 0.8], 'table': center}
    return {'n': n, 'moved': {scene['target']: (path, held)}, 'root': root, 'ctx': ctx}


def _script_pick(scene, sc, subject, fps):
    n = frames(sc, 1.5, 3.2, subject, fps)
    tau = phase_ramp(n)
    p0 = scene['objects'][scene['target']]['pos']
    tr0 = sc.uniform(0.08, 0.3)
    tg = tr0 + sc.uniform(0.15, 0.28)
    tl = min(tg + sc.uniform(0.3, 0.45), 0.97)
    disp = _approach(p0[:2], 0.45)
    root = _walk(tau, n, fps, disp, tr0 - 0.1, tg)
    carry = np.array([disp[0] + sc.uniform(-0.08, 0.08), disp[1] + sc.uniform(0.25, 0.4),
                      subject['height'] * sc.uniform(0.52, 0.6)])
    s = smoothstep(tau, tg, tl)[:, None]
    path = p0 + (carry - p0) * s + smooth_noise(sc, n, 3, fps, 1.0, 0.006) * s
    path[:, 2] += 0.06 * np.sin(np.pi * s[:, 0])
    held = tau >= tg
    ctx = {'path': path, 'tr0': tr0, 'tg': tg, 'tl': tl}
    return {'n': n, 'moved': {scene['target']: (path, held)}, 'root': root, 'ctx': ctx}


def _script_place(scene, sc, subject, fps):
    n = frames(sc, 1.4, 3.2, subject, fps)
    tau = phase_ramp(n)
    p1 = scene['objects'][scene['target']]['pos']
    p2 = np.asarray(scene['dest'], dtype=float)
    ts = sc.uniform(0.05, 0.2)
    te = ts + sc.uniform(0.3, 0.42)
    trel = te + sc.uniform(0.02, 0.08)
    root = _walk(tau, n, fps, _approach(p2[:2], 0.5), 0.0, te)
    s = smoothstep(tau, ts, te)[:, None]
    path = p1 + (p2 - p1) * s + smooth_noise(sc, n, 3, fps, 1.0, 0.006) * (1.0 - s)
    path[:, 2] += 0.04 * np.sin(np.pi * s[:, 0])
    held = tau < trel
    ctx = {'path': path, 'ts': ts, 'te': te, 'trel': trel, 'dest': p2}
    return {'n': n, 'moved': {scene['target']: (path, held)}, 'root': root, 'ctx': ctx}


def _rigid(scene, pivot, pivot0, rot, held):
    """Move the table top and everything attached to it rigidly."""
    objs = scene['objects']
    top = scene['target']
    movers = [top] + [i for i, o in enumerate(objs) if o['attached'] and i != top]
    return {i: (pivot + np.einsum('tij,j->ti', rot, objs[i]['pos'] - pivot0), held)
            for i in movers}


def _script_table(kind, scene, sc, subject, fps):
    n = frames(sc, 1.6, 4.0, subject, fps)
    tau = phase_ramp(n)
    top = scene['objects'][scene['target']]
    c0 = top['pos']
    ts = sc.uniform(0.12, 0.3)
    te = min(ts + sc.uniform(0.4, 0.55), 0.9)
    s = smoothstep(tau, ts, te)
    trel = te
    pivot0 = c0
    if kind == 'push':
        ang, dist = sc.uniform(-0.4, 0.4), sc.uniform(0.2, 0.6)
        trans = np.array([np.sin(ang), np.cos(ang), 0.0]) * dist
        pivot = c0 + trans * s[:, None]
        rot = rot_z(sc.uniform(-0.12, 0.12) * s)
    elif kind == 'flip':
        # Tip the top over its far edge: the near edge rises and goes over.
        lift = sc.uniform(0.05, 0.2)
        pivot0 = c0 + [0.0, 0.2, 0.0]
        theta = np.pi * s
        rise = scene.get('rise', 0.0) * s
        pivot = pivot0 + np.stack([0.0 * s, 0.0 * s, lift * np.sin(theta) + rise], -1)
        rot = rot_x(-theta)
        trel = ts + (te - ts) * 0.62
    else:
        alpha = (1.0 if sc.random() < 0.5 else -1.0) * sc.uniform(0.5, 1.3)
        pivot = np.repeat(c0[None], n, 0)
        rot = rot_z(alpha * s)
    moved = _rigid(scene, pivot, pivot0, rot, tau < te)
    ctx = {'pivot': pivot, 'pivot0': pivot0, 'rot': rot, 'top0': c0, 'yaw0': top['yaw'],
           'ts': ts, 'te': te, 'trel': trel, 'kind': kind}
    root = _walk(tau, n, fps, _approach((c0 - [0.0, 0.45, 0.0])[:2], 0.05), 0.0, ts)
    if kind == 'push':
        root = root + (pivot - c0)[:, :2]
    return {'n': n, 'moved': moved, 'root': root, 'ctx': ctx}


SCRIPTS = {
    'corner': _script_corner, 'pick': _script_pick, 'place': _script_place,
    'flip': lambda *a: _script_table('flip', *a),
    'push': lambda *a: _script_table('push', *a),
    'rotate': lambda *a: _script_table('rotate', *a),
}
