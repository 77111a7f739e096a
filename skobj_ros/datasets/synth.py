"""
Seeded synthetic 2D assembly clips shaped like IKEA ASM.

IKEA ASM cannot be downloaded in this project, so training, tests and the
live demo run on clips made here: COCO-17 skeletons of a worker (sometimes a
bystander) seen from a top, front or side camera (1920x1080) and the centers
of the seven IKEA ASM furniture-part classes as a real instance segmenter
reports them.  Pure numpy; the same seed gives the same arrays.

How a clip is made
------------------
Each label is an *object script* (what the parts do: a leg lifted from the
floor, a shelf carried and put down, a table flipped) plus a *body program*
(what the worker's hands, torso and head do).  The script runs first and
never looks at the body; the body program reads the script's object path
(hands follow a held part) and a 3D body of the subject's proportions is
solved for the hand targets (lean/squat search, two-bone arm and leg IK, head
turned to the point of attention).  The 3D points are projected by a weak
perspective camera whose azimuth and elevation depend on the view: lifting is
plain in the front and side views and foreshortened from the top, reaching
forward is foreshortened from the front.

The clip's generator is split into independent streams (scene, background,
body, keypoint noise, object noise, extras), which makes the class design
below exact rather than approximate: classes that share a script get
identical object arrays from the same generator state, classes that share a
body program and a class-blind script get identical skeleton arrays.

Classes and why neither modality suffices alone
-----------------------------------------------
``ACTIONS`` uses 15 of IKEA ASM's 33 atomic action names.

* ``SAME_MOTION_GROUPS`` -- identical skeleton distributions, only the class
  of the moved part differs: pick up leg / shelf / table top / side panel;
  lay down leg / shelf; flip table top / flip table (the legs attached to the
  top move with it or lie elsewhere).
* ``SAME_OBJECT_GROUPS`` -- identical object distributions, only the body
  differs: NA (standing by), align leg screw with table thread (small
  precise corrections), spin leg (hand-over-hand turning), tighten leg
  (fast short wrist twists, other hand on the table) all share one static
  leg at a table corner; lay down shelf / attach shelf to table share the
  shelf's path and differ after the release (hands withdraw vs. press).
* ``SAME_PART_GROUP`` -- the leg classes, whose motions all differ.

With perfect information skeleton-only can reach at most 10/15 and
objects-only at most 11/15 mean class accuracy; only both together can
separate every class.

Noise
-----
Bodies vary in size, proportions, speed and handedness (the *subject*), in
position, facing and camera.  Keypoints get pixel jitter, rare outliers,
scores spread below 1 and runs of zero-score joints (score 0 and
coordinates 0, as pose estimators report missing joints).  Objects get
center jitter, missed frames (much more often while held in the hands, with
a shifted center from the partly occluded mask), true-positive scores spread
below 1 and false positives with scores in [0.1, 0.5]: persistent phantom
detections, class confusions between similar boards and one-frame blips.
Several instances of a class are common (four legs, only one of them moved).

Per-frame object fields
-----------------------
``object_xy`` float32 ``[T, K, 2]``
    Detected instance centers in pixels (x, y), 0 for padding.
``object_score`` float32 ``[T, K]``
    Detector confidence; 0 marks padding.
``object_class`` int64 ``[T, K]``
    Index into ``layout.IKEA_OBJECT_CLASSES``; -1 marks padding.

In every frame the detections are sorted by decreasing score and padded at
the end; ``K`` is the largest number of detections in any frame of the clip.

Annotation files
----------------
``generate_dataset`` returns PYSKL's annotation layout: ``{'split': {'train':
[frame_dir, ...], 'test': [...]}, 'annotations': [clip, ...], 'classes':
ACTIONS, 'object_classes': IKEA_OBJECT_CLASSES, 'generator': {...}}``; each
clip is the clip dict of the package plus ``label``, ``frame_dir``,
``original_shape``, ``subject`` and ``view``.  Train and test subjects come
from disjoint seed streams.  The files are pickles because this project
writes them itself; unpickling runs code, so load only files from a trusted
source.
"""

import argparse
from collections import namedtuple
from pathlib import Path
import sys
import time

import numpy as np
# Re-exported: the generator writes the one annotation format.
from skobj_ros.datasets.annotations import load_annotations, save_annotations  # noqa: F401
from skobj_ros.layout import IKEA_OBJECT_CLASSES, NUM_JOINTS

VERSION = '1.0'
FPS = 25
IMG_SHAPE = (1080, 1920)
VIEWS = ('top', 'front', 'side')
MIN_SECONDS = 1.0
MAX_SECONDS = 6.0

TABLE_TOP = IKEA_OBJECT_CLASSES.index('table_top')
LEG = IKEA_OBJECT_CLASSES.index('leg')
SHELF = IKEA_OBJECT_CLASSES.index('shelf')
SIDE_PANEL = IKEA_OBJECT_CLASSES.index('side_panel')
FRONT_PANEL = IKEA_OBJECT_CLASSES.index('front_panel')
BOTTOM_PANEL = IKEA_OBJECT_CLASSES.index('bottom_panel')
REAR_PANEL = IKEA_OBJECT_CLASSES.index('rear_panel')

#: How one action is generated: its label name, the scene sampler (``_SCENES``), the object
#: script (``_SCRIPTS``), the body program (``_PROGRAMS``) and the class of the part it moves.
ActionSpec = namedtuple('ActionSpec', 'label scene script program part')

_SPECS = tuple(ActionSpec(*spec) for spec in (
    ('NA', 'corner', 'corner', 'idle', LEG),
    ('align leg screw with table thread', 'corner', 'corner', 'align', LEG),
    ('spin leg', 'corner', 'corner', 'spin', LEG),
    ('tighten leg', 'corner', 'corner', 'tighten', LEG),
    ('pick up leg', 'pick', 'pick', 'pick', LEG),
    ('pick up shelf', 'pick', 'pick', 'pick', SHELF),
    ('pick up table top', 'pick', 'pick', 'pick', TABLE_TOP),
    ('pick up side panel', 'pick', 'pick', 'pick', SIDE_PANEL),
    ('lay down leg', 'place', 'place', 'lay', LEG),
    ('lay down shelf', 'place', 'place', 'lay', SHELF),
    ('attach shelf to table', 'place', 'place', 'attach', SHELF),
    ('flip table top', 'flip_top', 'flip', 'flip', TABLE_TOP),
    ('flip table', 'flip_table', 'flip', 'flip', TABLE_TOP),
    ('push table', 'push', 'push', 'push', TABLE_TOP),
    ('rotate table', 'rotate', 'rotate', 'rotate', TABLE_TOP),
))

#: Label names, index = label.
ACTIONS = tuple(spec.label for spec in _SPECS)


def _ids(*names):
    return tuple(ACTIONS.index(n) for n in names)


#: Label groups whose skeletons are identical for the same generator state.
SAME_MOTION_GROUPS = (
    _ids('pick up leg', 'pick up shelf', 'pick up table top', 'pick up side panel'),
    _ids('lay down leg', 'lay down shelf'),
    _ids('flip table top', 'flip table'),
)
#: Label groups whose object arrays are identical for the same generator state.
SAME_OBJECT_GROUPS = (
    _ids('NA', 'align leg screw with table thread', 'spin leg', 'tighten leg'),
    _ids('lay down shelf', 'attach shelf to table'),
)
#: Labels that move the same part (a leg) with different motions.
SAME_PART_GROUP = _ids('pick up leg', 'lay down leg', 'spin leg', 'tighten leg',
                       'align leg screw with table thread')

# Table geometry (LACK-like, meters): leg centers sit LEG_INSET from the top's
# center in x and y and LEG_HALF above (upside down) or below it.
LEG_INSET = 0.23
LEG_HALF = 0.2
TOP_HALF = 0.275
FLOOR_Z = 0.03
TABLE_Z = 0.45

_STREAMS = ('scene', 'background', 'body', 'keypoint', 'object', 'extra')

# Which boards a segmenter mixes up.
_CONFUSABLE = {
    TABLE_TOP: (SHELF,), LEG: (LEG,), SHELF: (TABLE_TOP, BOTTOM_PANEL),
    SIDE_PANEL: (FRONT_PANEL, REAR_PANEL), FRONT_PANEL: (SIDE_PANEL, REAR_PANEL),
    BOTTOM_PANEL: (SHELF, REAR_PANEL), REAR_PANEL: (SIDE_PANEL, BOTTOM_PANEL),
}

# Per-joint keypoint score level and missing rate (face, shoulders, elbows,
# wrists, hips, knees, ankles), roughly as Keypoint R-CNN behaves.
_JOINT_SCORE = np.array([0.9, 0.88, 0.88, 0.8, 0.8, 0.85, 0.85, 0.75, 0.75, 0.68, 0.68,
                         0.72, 0.72, 0.62, 0.62, 0.52, 0.52])
_JOINT_MISS = np.array([0.01, 0.012, 0.012, 0.03, 0.03, 0.01, 0.01, 0.02, 0.02, 0.045,
                        0.045, 0.02, 0.02, 0.035, 0.035, 0.06, 0.06])


# ---------------------------------------------------------------------------
# small helpers

def _smoothstep(x, a, b):
    """Smoothstep from 0 at ``a`` to 1 at ``b`` (clipped outside)."""
    u = np.clip((np.asarray(x, dtype=float) - a) / max(b - a, 1e-6), 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _noise(rng, n, dims, fps, fmax, amp):
    """Smooth band-limited noise ``[n, dims]`` with RMS about ``amp``."""
    k = 4
    f = rng.uniform(0.05, fmax, size=(k, dims))
    ph = rng.uniform(0.0, 2 * np.pi, size=(k, dims))
    a = rng.uniform(0.5, 1.0, size=(k, dims))
    t = np.arange(n)[:, None, None] / fps
    s = (a * np.sin(2 * np.pi * f * t + ph)).sum(1)
    return s * (amp / np.sqrt(0.5 * (a ** 2).sum(0)))


def _rot_z(a):
    a = np.asarray(a, dtype=float)
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


def _rot_x(a):
    a = np.asarray(a, dtype=float)
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1),
                     np.stack([z, s, c], -1)], -2)


def _unit(v, fallback=(0.0, 0.0, 1.0)):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 1e-9, v / np.maximum(n, 1e-9), np.asarray(fallback, dtype=float))


def _smooth(x, k):
    """Average over a window of ``k`` (odd) along axis 0, edges padded."""
    if k <= 1 or x.shape[0] < 2:
        return x
    pad = k // 2
    xp = np.concatenate([np.repeat(x[:1], pad, 0), x, np.repeat(x[-1:], pad, 0)], 0)
    c = np.cumsum(np.concatenate([np.zeros_like(x[:1]), xp], 0), 0)
    return (c[k:] - c[:-k]) / k


def _runs(start, length):
    """Extend every True of ``start`` (time on the last axis) into a run of ``length``."""
    out = start.copy()
    for k in range(1, int(length)):
        out[..., k:] |= start[..., :-k]
    return out


def _frames(rng, lo, hi, subject, fps):
    dur = rng.uniform(lo, hi) / subject['speed']
    return int(np.clip(round(dur * fps), MIN_SECONDS * fps, MAX_SECONDS * fps))


def _tau(n):
    return np.linspace(0.0, 1.0, n)


def _label_index(label):
    if isinstance(label, str):
        return ACTIONS.index(label)
    label = int(label)
    if not 0 <= label < len(ACTIONS):
        raise ValueError(f'label must be in [0, {len(ACTIONS)}), got {label}')
    return label


# ---------------------------------------------------------------------------
# subjects and cameras

def make_subject(rng, subject_id='s0'):
    """
    Draw a subject: body size and proportions, speed, handedness and style.

    Train and test splits draw their subjects from disjoint seed streams, so
    a model is tested on bodies and movement styles it never saw.
    """
    return {
        'id': str(subject_id),
        'height': float(rng.uniform(1.55, 1.95)),
        'shoulder': float(rng.uniform(0.9, 1.12)),
        'hip': float(rng.uniform(0.9, 1.15)),
        'arm': float(rng.uniform(0.93, 1.07)),
        'speed': float(rng.uniform(0.75, 1.3)),
        'handedness': 'left' if rng.random() < 0.25 else 'right',
        'amplitude': float(rng.uniform(0.8, 1.25)),
        'sway': float(rng.uniform(0.005, 0.02)),
        'lean': float(rng.uniform(-0.05, 0.12)),
    }


def _sample_camera(rng, view, img_shape):
    h, w = img_shape
    if view == 'front':
        beta, elev = np.pi + rng.uniform(-0.6, 0.6), rng.uniform(0.1, 0.4)
    elif view == 'side':
        beta = (np.pi / 2 if rng.random() < 0.5 else -np.pi / 2) + rng.uniform(-0.45, 0.45)
        elev = rng.uniform(0.1, 0.4)
    elif view == 'top':
        beta, elev = np.pi + rng.uniform(-1.0, 1.0), rng.uniform(0.8, 1.2)
    else:
        raise ValueError(f'view must be one of {VIEWS}, got {view!r}')
    return {
        'view': view, 'beta': float(beta), 'elev': float(elev),
        'scale': float(rng.uniform(330.0, 460.0) * w / 1920.0),
        'dist': float(rng.uniform(2.5, 4.5)),
        'center': (float(rng.uniform(0.38, 0.62) * w), float(rng.uniform(0.42, 0.56) * h)),
        'ref': np.array([0.0, 0.35, 0.75]),
    }


def _project(p, cam):
    """Project local 3D points ``[..., 3]`` (meters) to pixels ``[..., 2]``."""
    q = p - cam['ref']
    cb, sb = np.cos(cam['beta']), np.sin(cam['beta'])
    x = cb * q[..., 0] - sb * q[..., 1]
    y = sb * q[..., 0] + cb * q[..., 1]
    ce, se = np.cos(cam['elev']), np.sin(cam['elev'])
    up = y * se + q[..., 2] * ce
    depth = y * ce - q[..., 2] * se
    f = cam['scale'] * cam['dist'] / np.maximum(cam['dist'] + depth, 0.5)
    return np.stack([cam['center'][0] + f * x, cam['center'][1] - f * up], -1)


# ---------------------------------------------------------------------------
# scenes: the parts present at the start of a clip, in the worker's frame
# (x right, y forward, z up, meters; the worker stands at the origin)

def _obj(cls, pos, attached=False, **extra):
    return dict(cls=int(cls), pos=np.asarray(pos, dtype=float), attached=bool(attached), **extra)


def _leg_slots(top):
    corners = np.array([[-1, -1, 0], [1, -1, 0], [-1, 1, 0], [1, 1, 0]], dtype=float)
    up = 1.0 if top['upside_down'] else -1.0
    return top['pos'] + corners * LEG_INSET @ _rot_z(top['yaw']).T + [0.0, 0.0, up * LEG_HALF]


def _pile(bg, side):
    return [-side * bg.uniform(0.45, 0.85), bg.uniform(0.1, 0.8), FLOOR_Z]


def _clutter(objects, bg, exclude):
    """Add loose parts lying around, independent of the label."""
    for c in range(len(IKEA_OBJECT_CLASSES)):
        present = bg.random() < 0.2
        pos = [bg.uniform(-1.1, 1.1), bg.uniform(0.8, 1.5), FLOOR_Z]
        if present and c not in exclude:
            objects.append(_obj(c, pos))


def _scene_corner(cls, sc, bg, subject, side):
    top_z = FLOOR_Z if sc.random() < 0.55 else sc.uniform(0.3, 0.5)
    top = _obj(TABLE_TOP, [sc.uniform(-0.15, 0.15), sc.uniform(0.5, 0.75), top_z],
               yaw=sc.uniform(-0.3, 0.3), upside_down=True)
    slots = _leg_slots(top)
    near = 1 if side > 0 else 0
    objects = [_obj(LEG, slots[near], attached=True), top]
    for k in range(4):
        u, pile = bg.random(), _pile(bg, side)
        if k == near:
            continue
        if u < 0.45:
            objects.append(_obj(LEG, slots[k], attached=True))
        elif u < 0.75:
            objects.append(_obj(LEG, pile))
    _clutter(objects, bg, (TABLE_TOP, LEG))
    return {'objects': objects, 'target': 0, 'table': 1, 'side': side}


def _scene_pick(cls, sc, bg, subject, side):
    p0 = np.array([side * sc.uniform(0.0, 0.35), sc.uniform(0.35, 0.65), sc.uniform(FLOOR_Z, 0.8)])
    objects = [_obj(cls, p0)]
    n_same = bg.integers(0, 4) if cls == LEG else bg.integers(0, 2)
    for _ in range(n_same):
        off = [bg.choice([-1, 1]) * bg.uniform(0.08, 0.3), bg.uniform(-0.1, 0.25), 0.0]
        objects.append(_obj(cls, p0 + off))
    _clutter(objects, bg, (cls,))
    return {'objects': objects, 'target': 0, 'table': None, 'side': side}


def _scene_place(cls, sc, bg, subject, side):
    carry = [sc.uniform(-0.08, 0.08), sc.uniform(0.25, 0.4),
             subject['height'] * sc.uniform(0.5, 0.6)]
    dest = np.array([side * sc.uniform(-0.1, 0.35), sc.uniform(0.4, 0.7),
                     sc.uniform(FLOOR_Z, 0.6)])
    objects = [_obj(cls, carry, held=True)]
    if bg.random() < 0.5:
        objects.append(_obj(cls, _pile(bg, side)))
    _clutter(objects, bg, (cls,))
    return {'objects': objects, 'target': 0, 'table': None, 'side': side, 'dest': dest}


def _scene_table(kind, sc, bg, subject, side):
    upright = kind in ('push', 'rotate')
    z = TABLE_Z if upright else sc.uniform(0.2, 0.45)
    top = _obj(TABLE_TOP, [sc.uniform(-0.15, 0.15), sc.uniform(0.55, 0.75), z],
               yaw=sc.uniform(-0.35, 0.35), upside_down=not upright)
    objects = [top]
    if kind == 'flip_top':
        for _ in range(bg.integers(0, 5)):
            objects.append(_obj(LEG, _pile(bg, side)))
    else:
        objects += [_obj(LEG, p, attached=True) for p in _leg_slots(top)]
    if upright and bg.random() < 0.5:
        objects.append(_obj(SHELF, top['pos'] - [0.0, 0.0, 0.3], attached=True))
    _clutter(objects, bg, (TABLE_TOP, LEG))
    return {'objects': objects, 'target': 0, 'table': 0, 'side': side}


_SCENES = {
    'corner': _scene_corner, 'pick': _scene_pick, 'place': _scene_place,
    'flip_top': lambda c, *a: _scene_table('flip_top', *a),
    'flip_table': lambda c, *a: _scene_table('flip_table', *a),
    'push': lambda c, *a: _scene_table('push', *a),
    'rotate': lambda c, *a: _scene_table('rotate', *a),
}


# ---------------------------------------------------------------------------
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
    return disp[None] * _smoothstep(tau, a, min(max(b, a + need), 1.0))[:, None]


def _script_corner(scene, sc, subject, fps):
    n = _frames(sc, 1.2, 5.8, subject, fps)
    tau = _tau(n)
    leg = scene['objects'][scene['target']]['pos']
    path = leg + _noise(sc, n, 3, fps, 1.0, 0.003)
    path[:, 2] -= sc.uniform(0.0, 0.012) * tau
    held = np.full(n, sc.random() < 0.6)
    root = _walk(tau, n, fps, _approach(leg[:2], 0.45), 0.0, 0.15)
    top = scene['objects'][scene['table']] if scene.get('table') is not None else None
    up = 1.0 if top is None or top['upside_down'] else -1.0
    center = top['pos'] if top is not None else leg - [0.0, -LEG_INSET, up * LEG_HALF]
    ctx = {'leg': path, 'thread': path - [0.0, 0.0, up * LEG_HALF * 0.8], 'table': center}
    return {'n': n, 'moved': {scene['target']: (path, held)}, 'root': root, 'ctx': ctx}


def _script_pick(scene, sc, subject, fps):
    n = _frames(sc, 1.5, 3.2, subject, fps)
    tau = _tau(n)
    p0 = scene['objects'][scene['target']]['pos']
    tr0 = sc.uniform(0.08, 0.3)
    tg = tr0 + sc.uniform(0.15, 0.28)
    tl = min(tg + sc.uniform(0.3, 0.45), 0.97)
    disp = _approach(p0[:2], 0.45)
    root = _walk(tau, n, fps, disp, tr0 - 0.1, tg)
    carry = np.array([disp[0] + sc.uniform(-0.08, 0.08), disp[1] + sc.uniform(0.25, 0.4),
                      subject['height'] * sc.uniform(0.52, 0.6)])
    s = _smoothstep(tau, tg, tl)[:, None]
    path = p0 + (carry - p0) * s + _noise(sc, n, 3, fps, 1.0, 0.006) * s
    path[:, 2] += 0.06 * np.sin(np.pi * s[:, 0])
    held = tau >= tg
    ctx = {'path': path, 'tr0': tr0, 'tg': tg, 'tl': tl}
    return {'n': n, 'moved': {scene['target']: (path, held)}, 'root': root, 'ctx': ctx}


def _script_place(scene, sc, subject, fps):
    n = _frames(sc, 1.4, 3.2, subject, fps)
    tau = _tau(n)
    p1 = scene['objects'][scene['target']]['pos']
    p2 = np.asarray(scene['dest'], dtype=float)
    ts = sc.uniform(0.05, 0.2)
    te = ts + sc.uniform(0.3, 0.42)
    trel = te + sc.uniform(0.02, 0.08)
    root = _walk(tau, n, fps, _approach(p2[:2], 0.5), 0.0, te)
    s = _smoothstep(tau, ts, te)[:, None]
    path = p1 + (p2 - p1) * s + _noise(sc, n, 3, fps, 1.0, 0.006) * (1.0 - s)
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
    n = _frames(sc, 1.6, 4.0, subject, fps)
    tau = _tau(n)
    top = scene['objects'][scene['target']]
    c0 = top['pos']
    ts = sc.uniform(0.12, 0.3)
    te = min(ts + sc.uniform(0.4, 0.55), 0.9)
    s = _smoothstep(tau, ts, te)
    trel = te
    pivot0 = c0
    if kind == 'push':
        ang, dist = sc.uniform(-0.4, 0.4), sc.uniform(0.2, 0.6)
        trans = np.array([np.sin(ang), np.cos(ang), 0.0]) * dist
        pivot = c0 + trans * s[:, None]
        rot = _rot_z(sc.uniform(-0.12, 0.12) * s)
    elif kind == 'flip':
        # Tip the top over its far edge: the near edge rises and goes over.
        lift = sc.uniform(0.05, 0.2)
        pivot0 = c0 + [0.0, 0.2, 0.0]
        theta = np.pi * s
        rise = scene.get('rise', 0.0) * s
        pivot = pivot0 + np.stack([0.0 * s, 0.0 * s, lift * np.sin(theta) + rise], -1)
        rot = _rot_x(-theta)
        trel = ts + (te - ts) * 0.62
    else:
        alpha = (1.0 if sc.random() < 0.5 else -1.0) * sc.uniform(0.5, 1.3)
        pivot = np.repeat(c0[None], n, 0)
        rot = _rot_z(alpha * s)
    moved = _rigid(scene, pivot, pivot0, rot, tau < te)
    ctx = {'pivot': pivot, 'pivot0': pivot0, 'rot': rot, 'top0': c0, 'yaw0': top['yaw'],
           'ts': ts, 'te': te, 'trel': trel, 'kind': kind}
    root = _walk(tau, n, fps, _approach((c0 - [0.0, 0.45, 0.0])[:2], 0.05), 0.0, ts)
    if kind == 'push':
        root = root + (pivot - c0)[:, :2]
    return {'n': n, 'moved': moved, 'root': root, 'ctx': ctx}


_SCRIPTS = {
    'corner': _script_corner, 'pick': _script_pick, 'place': _script_place,
    'flip': lambda *a: _script_table('flip', *a),
    'push': lambda *a: _script_table('push', *a),
    'rotate': lambda *a: _script_table('rotate', *a),
}


# ---------------------------------------------------------------------------
# body programs: hand targets, point of attention, root path and extra lean

def _dims(subject):
    """Return the body's lengths in metres (half widths of shoulders and hips, limb lengths)."""
    h = subject['height']
    return {'height': h, 'hip_z': 0.515 * h, 'torso': 0.30 * h,
            'shoulder_half': 0.118 * h * subject['shoulder'],
            'hip_half': 0.055 * h * subject['hip'], 'upper_arm': 0.186 * h * subject['arm'],
            'forearm': 0.15 * h * subject['arm'], 'thigh': 0.245 * h, 'shin': 0.246 * h}


def _dominant_hand(subject):
    """Index of the dominant hand in ``[left, right]`` and its side sign."""
    return (1, 1.0) if subject['handedness'] == 'right' else (0, -1.0)


def _root3(root, z=0.0):
    return np.concatenate([root, np.full((len(root), 1), z)], 1)


def _rest(subject, root, rng, fps):
    d = _dims(subject)
    n = len(root)
    rest = np.empty((n, 2, 3))
    rest[:, :, 0] = root[:, None, 0] + np.array([-1.0, 1.0]) * (d['shoulder_half'] + 0.04)
    rest[:, :, 1] = root[:, None, 1] + 0.06
    rest[:, :, 2] = 0.49 * d['height']
    return rest + _noise(rng, n, 6, fps, 0.4, subject['sway']).reshape(n, 2, 3)


def _pair(center, half):
    """Both hands around a part center, slightly on the worker's side of it."""
    half = np.broadcast_to(np.asarray(half, dtype=float), center.shape[:1])
    off = np.zeros((len(center), 2, 3))
    off[:, :, 0] = half[:, None] * np.array([-1.0, 1.0])
    off[:, :, 1] = -0.04
    off[:, :, 2] = 0.02
    return center[:, None, :] + off


def _lerp(a, b, g):
    g = np.asarray(g, dtype=float)
    return a + (b - a) * g.reshape(g.shape + (1,) * (np.ndim(a) - g.ndim))


def _ahead(root, subject):
    return _root3(root, 0.85 * subject['height']) + [0.0, 1.5, 0.0]


def _body_pick(out, scene, rng, subject, fps):
    c, n, root = out['ctx'], out['n'], out['root']
    tau = _tau(n)
    rest = _rest(subject, root, rng, fps)
    grip = _pair(c['path'], rng.uniform(0.09, 0.2))
    grip += _noise(rng, n, 6, fps, 1.5, 0.004).reshape(n, 2, 3)
    g = _smoothstep(tau, c['tr0'], c['tg'])
    w = _lerp(rest, grip, g)
    w[:, :, 2] += 0.07 * np.sin(np.pi * g)[:, None]
    focus = _lerp(_ahead(root, subject), c['path'], _smoothstep(tau, c['tr0'] - 0.15, c['tr0']))
    return {'w': w, 'focus': focus, 'root': root, 'lean': np.zeros(n)}


def _body_lay(out, scene, rng, subject, fps):
    c, n, root = out['ctx'], out['n'], out['root']
    tau = _tau(n)
    rest = _rest(subject, root, rng, fps)
    grip = _pair(c['path'], rng.uniform(0.09, 0.2))
    grip += _noise(rng, n, 6, fps, 1.5, 0.004).reshape(n, 2, 3)
    r = _smoothstep(tau, c['trel'], c['trel'] + rng.uniform(0.15, 0.3))
    w = _lerp(grip, rest, r)
    w[:, :, 2] += 0.05 * np.sin(np.pi * r)[:, None]
    focus = _lerp(c['path'], _ahead(root, subject),
                  _smoothstep(tau, c['trel'] + 0.1, c['trel'] + 0.35))
    return {'w': w, 'focus': focus, 'root': root, 'lean': np.zeros(n)}


def _body_attach(out, scene, rng, subject, fps):
    c, n, root = out['ctx'], out['n'], out['root']
    tau, t = _tau(n), np.arange(n) / fps
    rest = _rest(subject, root, rng, fps)
    half = rng.uniform(0.09, 0.2)
    m = _smoothstep(tau, c['trel'], c['trel'] + 0.12)
    grip = _pair(c['path'], half + rng.uniform(0.06, 0.14) * m)
    grip += _noise(rng, n, 6, fps, 1.5, 0.004).reshape(n, 2, 3)
    f = rng.uniform(1.0, 2.2) * subject['speed']
    amp = rng.uniform(0.02, 0.045) * subject['amplitude']
    ph = np.array([0.0, np.pi if rng.random() < 0.5 else 0.0])
    tap = amp * (0.5 - 0.5 * np.cos(2 * np.pi * f * t[:, None] + ph)) * m[:, None]
    grip[:, :, 1] += tap
    grip[:, :, 2] -= 0.4 * tap
    w = _lerp(rest, grip, np.minimum(1.0, _smoothstep(tau, -0.05, 0.0)))
    lean = rng.uniform(0.1, 0.25) * m
    return {'w': w, 'focus': c['path'], 'root': root, 'lean': lean}


def _body_idle(out, scene, rng, subject, fps):
    n = out['n']
    root = out['root'] + _noise(rng, n, 2, fps, 0.3, 0.02)
    d = _dims(subject)
    h, di, sgn = d['height'], *_dominant_hand(subject)
    r3 = _root3(root)
    w = _rest(subject, root, rng, fps)
    w += _noise(rng, n, 6, fps, 0.5, rng.uniform(0.02, 0.06) * subject['amplitude']).reshape(
        n, 2, 3)
    kind = rng.choice(5, p=(0.3, 0.2, 0.2, 0.15, 0.15))
    dur = n / fps
    a = rng.uniform(0.0, 0.5) * dur
    b = a + rng.uniform(0.25, 0.5) * dur
    t = np.arange(n) / fps
    env = _smoothstep(t, a, a + 0.5) * (1.0 - _smoothstep(t, b, b + 0.5))
    if kind == 1:  # hand to the face
        w[:, di] = _lerp(w[:, di], r3 + [sgn * 0.03, 0.35, 0.84 * h], env)
    elif kind == 2:  # hands on the hips
        hips = r3[:, None] + np.array([[-(d['hip_half'] + 0.07), -0.02, 0.53 * h],
                                       [d['hip_half'] + 0.07, -0.02, 0.53 * h]])
        w = _lerp(w, hips, np.full(n, 0.9))
    elif kind == 3:  # arms crossed
        cross = r3[:, None] + np.array([[0.12, 0.2, 0.68 * h], [-0.12, 0.2, 0.68 * h]])
        w = _lerp(w, cross, np.full(n, 0.9))
    elif kind == 4:  # pointing at something
        w[:, di] = _lerp(w[:, di], r3 + [sgn * 0.25, 0.55, 0.85 * h], env)
    focus = _ahead(root, subject) + _noise(rng, n, 3, fps, 0.3, 0.5)
    leg = out.get('ctx', {}).get('leg')
    if leg is not None:
        look = rng.uniform(0.0, 0.7)
        focus = _lerp(focus, leg, look * _smoothstep(t, a, a + 0.5))
    return {'w': w, 'focus': focus, 'root': root, 'lean': np.full(n, rng.uniform(-0.05, 0.1))}


def _toward_worker(p, root):
    v = root[:, :2] - p[:, :2]
    return np.arctan2(v[:, 1], v[:, 0])


def _start_on(n, fps, rng, scene):
    """
    Blend weight for programs that begin with the hands (nearly) on the part.

    In a stream the previous action already brought the hands there.
    """
    arrive = rng.uniform(0.0, 0.5)
    if scene is not None and scene.get('stream'):
        return np.ones(n)
    return _smoothstep(np.arange(n) / fps, -0.15, arrive)


def _body_align(out, scene, rng, subject, fps):
    c, n, root = out['ctx'], out['n'], out['root']
    t = np.arange(n) / fps
    di, sgn = _dominant_hand(subject)
    amp = subject['amplitude']
    rest = _rest(subject, root, rng, fps)
    tgt = np.empty((n, 2, 3))
    tgt[:, di] = c['leg'] + [sgn * 0.02, -0.05, 0.08]
    tgt[:, 1 - di] = c['thread'] + [-sgn * 0.02, -0.06, 0.04]
    tgt += _noise(rng, n, 6, fps, 1.5, rng.uniform(0.006, 0.015) * amp).reshape(n, 2, 3)
    f = rng.uniform(0.4, 0.9) * subject['speed']
    tilt = rng.uniform(0.01, 0.02) * amp * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    tgt[:, di, 0] += tilt
    tgt[:, 1 - di, 0] -= 0.3 * tilt
    w = _lerp(rest, tgt, _start_on(n, fps, rng, scene))
    lean = np.full(n, rng.uniform(0.15, 0.3))
    return {'w': w, 'focus': c['thread'], 'root': root, 'lean': lean}


def _body_spin(out, scene, rng, subject, fps):
    c, n, root = out['ctx'], out['n'], out['root']
    t = np.arange(n) / fps
    di, sgn = _dominant_hand(subject)
    leg = c['leg']
    rest = _rest(subject, root, rng, fps)
    r = rng.uniform(0.06, 0.09)
    f = rng.uniform(0.7, 1.2) * subject['speed']
    turn = rng.uniform(1.4, 2.1) * subject['amplitude']
    frac = (f * t[:, None] + rng.uniform(0.0, 1.0) + np.array([0.0, 0.5])) % 1.0
    stroke = np.where(frac < 0.6, frac / 0.6, (1.0 - frac) / 0.4)
    base = _toward_worker(leg, root)[:, None] + np.array([-0.5, 0.5])
    theta = base + sgn * turn * (stroke - 0.5)
    radial = r + 0.03 * np.where(frac >= 0.6, np.sin(np.pi * (frac - 0.6) / 0.4), 0.0)
    z = np.where(np.arange(2) == di, 0.05, -0.05)
    tgt = leg[:, None] + np.stack([radial * np.cos(theta), radial * np.sin(theta),
                                   np.broadcast_to(z, theta.shape)], -1)
    w = _lerp(rest, tgt, _start_on(n, fps, rng, scene))
    return {'w': w, 'focus': leg, 'root': root, 'lean': np.full(n, rng.uniform(0.05, 0.2))}


def _body_tighten(out, scene, rng, subject, fps):
    c, n, root = out['ctx'], out['n'], out['root']
    t = np.arange(n) / fps
    di, sgn = _dominant_hand(subject)
    leg = c['leg']
    rest = _rest(subject, root, rng, fps)
    amp = rng.uniform(0.35, 0.7) * subject['amplitude']
    f = rng.uniform(1.8, 2.8) * subject['speed']
    fb = rng.uniform(0.25, 0.5)
    env = 0.5 + 0.5 * np.tanh(3.0 * np.sin(2 * np.pi * fb * t + rng.uniform(0, 2 * np.pi)))
    theta = _toward_worker(leg, root) + sgn * 0.3 + amp * np.sin(2 * np.pi * f * t) * env
    tgt = np.empty((n, 2, 3))
    tgt[:, di] = leg + np.stack([0.05 * np.cos(theta), 0.05 * np.sin(theta),
                                 0.1 + 0.01 * np.sin(4 * np.pi * f * t) * env], -1)
    edge = np.asarray(c['table'], dtype=float) + [-sgn * 0.15, -0.25, 0.03]
    tgt[:, 1 - di] = edge + _noise(rng, n, 3, fps, 0.8, 0.005)
    w = _lerp(rest, tgt, _start_on(n, fps, rng, scene))
    return {'w': w, 'focus': leg, 'root': root, 'lean': np.full(n, rng.uniform(0.05, 0.2))}


def _body_table(out, scene, rng, subject, fps):
    c, n = out['ctx'], out['n']
    tau = _tau(n)
    half = rng.uniform(0.16, 0.24)
    local = np.array([[-half, -TOP_HALF + 0.02, 0.02], [half, -TOP_HALF + 0.02, 0.02]])
    g0 = c['top0'] + local @ _rot_z(c['yaw0']).T
    grips = c['pivot'][:, None] + np.einsum('tij,kj->tki', c['rot'], g0 - c['pivot0'])
    grips += _noise(rng, n, 6, fps, 1.0, 0.004).reshape(n, 2, 3)
    a = _smoothstep(tau, c['ts'] - rng.uniform(0.1, 0.2), c['ts'])
    rel = _smoothstep(tau, c['trel'], c['trel'] + rng.uniform(0.12, 0.25))
    m = a * (1.0 - rel)
    root = out['root']
    if c['kind'] == 'rotate':
        shift = grips.mean(1)[:, :2] - grips.mean(1)[:1, :2]
        root = root + 0.4 * shift * m[:, None]
    rest = _rest(subject, root, rng, fps)
    w = _lerp(rest, grips, m)
    lean = rng.uniform(0.1, 0.3) * m if c['kind'] == 'push' else 0.05 * m
    focus = c['pivot'] + np.einsum('tij,j->ti', c['rot'], c['top0'] - c['pivot0'])
    return {'w': w, 'focus': focus, 'root': root, 'lean': lean}


_PROGRAMS = {
    'idle': _body_idle, 'align': _body_align, 'spin': _body_spin, 'tighten': _body_tighten,
    'pick': _body_pick, 'lay': _body_lay, 'attach': _body_attach, 'flip': _body_table,
    'push': _body_table, 'rotate': _body_table,
}


# ---------------------------------------------------------------------------
# the 3D body

_PHI = np.linspace(0.0, 1.35, 16)
_SQUAT = np.linspace(0.0, 0.45, 7)


def _two_bone(a, target, l1, l2, pole, straight=0.999):
    """
    Place the middle joint of a two-bone chain; the end is clamped to reach.

    ``straight`` caps the extension: a fully straight chain makes the middle
    joint jump sideways at the slightest change of distance.
    """
    v = target - a
    d = np.linalg.norm(v, axis=-1, keepdims=True)
    u = v / np.maximum(d, 1e-6)
    d = np.clip(d, abs(l1 - l2) + 1e-3, straight * (l1 + l2))
    along = (l1 ** 2 - l2 ** 2 + d ** 2) / (2 * d)
    perp = np.sqrt(np.maximum(l1 ** 2 - along ** 2, 0.0))
    p = pole - (pole * u).sum(-1, keepdims=True) * u
    p = _unit(p, (0.0, 0.0, -1.0))
    return a + u * along + p * perp, a + u * d


def _pose(subject, root, w, focus, lean, fps=FPS):
    """Solve COCO-17 3D joints ``[T, 17, 3]`` that put the wrists on ``w``."""
    d = _dims(subject)
    h, n = d['height'], len(root)
    reach = 0.96 * (d['upper_arm'] + d['forearm'])
    hands = w.mean(1)
    yaw = np.arctan2(hands[:, 0] - root[:, 0], np.maximum(hands[:, 1] - root[:, 1], 0.05))
    yaw = _smooth(np.clip(0.6 * yaw, -0.6, 0.6), 5)
    fwd = np.stack([np.sin(yaw), np.cos(yaw)], -1)
    lat = np.stack([np.cos(yaw), -np.sin(yaw)], -1)
    # search lean (phi) and squat per frame for the most comfortable reach
    phi, sq = _PHI[:, None, None], _SQUAT[None, :, None] * h
    pel_xy = root - 0.35 * sq[..., None] * fwd
    neck_xy = pel_xy + d['torso'] * np.sin(phi)[..., None] * fwd
    neck_z = d['hip_z'] - sq + d['torso'] * np.cos(phi)
    side = np.array([-1.0, 1.0])[:, None]
    sh_xy = neck_xy[..., None, :] + d['shoulder_half'] * side * lat[:, None, :]
    dx = w[..., :2] - sh_xy
    dz = w[..., 2] - neck_z[..., None]
    excess = np.maximum(np.sqrt((dx ** 2).sum(-1) + dz ** 2) - reach, 0.0).sum(-1)
    cost = 8.0 * excess + 0.03 * phi + 0.4 * np.maximum(phi - 0.6, 0.0) ** 2 + 0.12 * sq / h
    best = cost.reshape(-1, n).argmin(0)
    phi_t = _smooth(_PHI[best // len(_SQUAT)], 7)
    sq_t = _smooth(_SQUAT[best % len(_SQUAT)] * h, 7)
    phi_t = np.clip(phi_t + lean + subject['lean'], -0.1, 1.45)
    # torso
    pelvis = np.concatenate([root - 0.35 * sq_t[:, None] * fwd, (d['hip_z'] - sq_t)[:, None]], 1)
    up_t = np.concatenate([np.sin(phi_t)[:, None] * fwd, np.cos(phi_t)[:, None]], 1)
    lat3 = np.concatenate([lat, np.zeros((n, 1))], 1)
    fwd3 = np.concatenate([fwd, np.zeros((n, 1))], 1)
    neck = pelvis + d['torso'] * up_t
    j = np.zeros((n, NUM_JOINTS, 3))
    j[:, 5], j[:, 6] = neck - d['shoulder_half'] * lat3, neck + d['shoulder_half'] * lat3
    hip_lat = np.stack([np.cos(0.4 * yaw), -np.sin(0.4 * yaw), np.zeros(n)], -1)
    j[:, 11], j[:, 12] = pelvis - d['hip_half'] * hip_lat, pelvis + d['hip_half'] * hip_lat
    # feet with a simple gait while the root moves
    step = np.linalg.norm(np.diff(root, axis=0, prepend=root[:1]), axis=1)
    phase = np.cumsum(step) / 0.35 * np.pi
    moving = _smooth(np.minimum(step * fps, 1.0), 5)
    for k, (s, hp) in enumerate(((-1.0, 11), (1.0, 12))):
        ph = phase + k * np.pi
        ankle = np.concatenate([root, np.full((n, 1), 0.04 * h)], 1)
        ankle = ankle + s * (d['hip_half'] + 0.03) * np.array([1.0, 0.0, 0.0])
        ankle[:, :2] += (0.12 * np.cos(ph) * moving)[:, None] * fwd
        ankle[:, 2] += 0.06 * np.maximum(np.sin(ph), 0.0) * moving
        pole = fwd3 + [0.0, 0.0, 0.1]
        knee, ankle = _two_bone(j[:, hp], ankle, d['thigh'], d['shin'], pole, 0.97)
        j[:, 13 + k], j[:, 15 + k] = knee, ankle
    # arms
    for k, s in enumerate((-1.0, 1.0)):
        # elbows hang out and back; the higher the hand, the more they drop
        u_z = _unit(w[:, k] - j[:, 5 + k])[:, 2:]
        pole = s * lat3 - 0.8 * fwd3 - [0.0, 0.0, 1.2] * np.clip(u_z + 0.5, 0.0, 1.0)
        elbow, wrist = _two_bone(j[:, 5 + k], w[:, k], d['upper_arm'], d['forearm'], pole)
        j[:, 7 + k], j[:, 9 + k] = elbow, wrist
    # head turned toward the point of attention
    head = neck + 0.07 * h * _unit(up_t + [0.0, 0.0, 0.6])
    torso_fwd = np.concatenate([np.cos(phi_t)[:, None] * fwd, -np.sin(phi_t)[:, None]], 1)
    fh = _unit(0.5 * torso_fwd + _unit(focus - head))
    lh = _unit(np.stack([fh[:, 1], -fh[:, 0], np.zeros(n)], -1), (1.0, 0.0, 0.0))
    uh = np.cross(lh, fh)
    j[:, 0] = head + 0.06 * h * fh
    for k, s in enumerate((-1.0, 1.0)):
        j[:, 1 + k] = head + 0.05 * h * fh + 0.02 * h * uh + s * 0.018 * h * lh
        j[:, 3 + k] = head + s * 0.045 * h * lh + 0.01 * h * uh
    return j


# ---------------------------------------------------------------------------
# detector noise

def _keypoint_noise(kp, rng, img_shape):
    """Turn clean projected joints ``[M, T, V, 2]`` into pose-estimator output."""
    m, n, v, _ = kp.shape
    h, w = img_shape
    span = np.maximum(kp[..., 1].max(axis=(1, 2)) - kp[..., 1].min(axis=(1, 2)), 50.0)
    sigma = (span * rng.uniform(0.003, 0.008, size=m))[:, None, None, None]
    xy = kp + rng.normal(size=kp.shape) * sigma
    outlier = rng.random((m, n, v)) < 0.004
    xy += outlier[..., None] * rng.normal(size=kp.shape) * 8.0 * sigma
    score = (_JOINT_SCORE + rng.uniform(-0.12, 0.05, size=(m, 1, 1))
             + rng.normal(0.0, 0.08, size=(m, n, v)))
    score = np.clip(score, 0.05, 0.99)
    run = int(rng.integers(1, 5))
    rate = _JOINT_MISS * rng.uniform(0.5, 1.5, size=(m, 1, 1))
    start = rng.random((m, v, n)) < rate.transpose(0, 2, 1) / run
    miss = _runs(start, run).transpose(0, 2, 1)
    miss |= (rng.random((m, n)) < 0.01)[..., None]
    inside = (xy[..., 0] >= 0) & (xy[..., 0] < w) & (xy[..., 1] >= 0) & (xy[..., 1] < h)
    score = np.where(inside, score, 0.3 * score)
    xy = np.clip(xy, 0.0, [w - 1.0, h - 1.0])
    score[miss] = 0.0
    xy[miss] = 0.0
    return xy.astype(np.float32), score.astype(np.float32)


def _detect(xy, cls, held, rng, img_shape, fps):
    """
    Turn clean part centers ``[N, T, 2]`` into instance-segmenter output.

    Returns the padded ``[T, K]`` arrays and, per slot, whether it is a false
    positive and which instance it shows (-1 for none).
    """
    n_inst, n = xy.shape[0], xy.shape[1]
    h, w = img_shape
    cls = np.asarray(cls, dtype=np.int64)
    inside = (xy[..., 0] >= 0) & (xy[..., 0] < w) & (xy[..., 1] >= 0) & (xy[..., 1] < h)
    # true positives: missed often while held, centers shifted by the occluding hand
    p_static, p_held = rng.uniform(0.02, 0.08), rng.uniform(0.25, 0.55)
    run_h = int(rng.integers(3, 9))
    miss_s = _runs(rng.random((n_inst, n)) < p_static / 2, 2)
    miss_h = _runs(rng.random((n_inst, n)) < p_held / run_h, run_h)
    det = inside & ~np.where(held, miss_h, miss_s)
    sigma = rng.uniform(1.5, 5.0) * np.where(held, 3.0, 1.0)[..., None]
    shift = _noise(rng, n, 2 * n_inst, fps, 0.5, 12.0).reshape(n, n_inst, 2).transpose(1, 0, 2)
    txy = xy + rng.normal(size=xy.shape) * sigma + shift * held[..., None]
    ts = 1.0 - rng.beta(1.3, 9.0, size=(n_inst, 1)) + rng.normal(0.0, 0.03, size=(n_inst, n))
    ts = np.where(held, ts * rng.uniform(0.45, 0.9, size=(n_inst, n)), ts)
    ts = np.clip(ts, 0.12, 0.995)
    # class confusions: a second, weak mask of a similar board on the same part
    confused = rng.random(n_inst) < 0.12
    alt = np.array([rng.choice(_CONFUSABLE[c]) for c in cls], dtype=np.int64)
    rate = rng.uniform(0.2, 0.6, (n_inst, 1))
    c_on = det & confused[:, None] & (rng.random((n_inst, n)) < rate)
    cxy = txy + rng.normal(size=xy.shape) * 6.0
    cs = rng.uniform(0.1, 0.5, size=(n_inst, n))
    # persistent phantoms and one-frame blips
    k = int(rng.poisson(1.2))
    s_xy = np.stack([rng.uniform(0, w, k), rng.uniform(0.3 * h, h, k)], -1)[:, None]
    s_xy = s_xy + rng.normal(size=(k, n, 2)) * 4.0
    s_cls = rng.integers(0, len(IKEA_OBJECT_CLASSES), k)
    s_on = rng.random((k, n)) < rng.uniform(0.05, 0.5, (k, 1))
    s_s = rng.uniform(0.1, 0.5, (k, n))
    b_xy = np.stack([rng.uniform(0, w, (3, n)), rng.uniform(0, h, (3, n))], -1)
    b_cls = rng.integers(0, len(IKEA_OBJECT_CLASSES), 3)
    b_on = rng.random((3, n)) < 0.05
    b_s = rng.uniform(0.1, 0.5, (3, n))
    all_xy = np.concatenate([txy, cxy, s_xy, b_xy], 0)
    all_s = np.concatenate([ts, cs, s_s, b_s], 0)
    on = np.concatenate([det, c_on, s_on, b_on], 0)
    all_c = np.concatenate([cls, alt, s_cls, b_cls])
    fp = np.concatenate([np.zeros(n_inst, bool), np.ones(n_inst + k + 3, bool)])
    inst = np.concatenate([np.arange(n_inst), np.arange(n_inst), np.full(k + 3, -1)])
    # per frame: sort by score, pad
    order = np.argsort(np.where(on, -all_s, np.inf), axis=0, kind='stable')
    kmax = int(on.sum(0).max()) if on.size else 0
    order = order[:kmax].T  # [T, K]
    on_k = np.take_along_axis(on.T, order, 1)
    out_xy = np.clip(all_xy.transpose(1, 0, 2)[np.arange(n)[:, None], order], 0.0,
                     [w - 1.0, h - 1.0])
    out_s = np.take_along_axis(all_s.T, order, 1)
    out_c = all_c[order]
    return {
        'object_xy': np.where(on_k[..., None], out_xy, 0.0).astype(np.float32),
        'object_score': np.where(on_k, out_s, 0.0).astype(np.float32),
        'object_class': np.where(on_k, out_c, -1).astype(np.int64),
        'is_fp': on_k & fp[order],
        'instance': np.where(on_k, inst[order], -1),
    }


# ---------------------------------------------------------------------------
# clips

def _streams(rng):
    seeds = rng.integers(0, 2 ** 63 - 1, size=len(_STREAMS))
    return {k: np.random.default_rng(int(s)) for k, s in zip(_STREAMS, seeds)}


def _bystander(rng, n, fps, side):
    sub = make_subject(rng, 'bystander')
    body = _body_idle({'n': n, 'root': np.zeros((n, 2)), 'ctx': {}}, None, rng, sub, fps)
    j = _pose(sub, body['root'], body['w'], body['focus'], body['lean'], fps)
    off = np.array([-side * rng.uniform(1.2, 2.2), rng.uniform(0.6, 2.0), 0.0])
    return j @ _rot_z(rng.uniform(-np.pi, np.pi)).T + off


def _tracks(objects, moved, n):
    tracks = np.repeat(np.array([o['pos'] for o in objects]).reshape(-1, 1, 3), n, 1)
    held = np.zeros((len(objects), n), bool)
    for i, (path, hd) in moved.items():
        tracks[i], held[i] = path, hd
    return tracks, held


def _render(persons, tracks, classes, held, cam, st, img_shape, fps):
    clean = _project(np.stack(persons), cam)
    kp, ks = _keypoint_noise(clean, st['keypoint'], img_shape)
    det = _detect(_project(tracks, cam), classes, held, st['object'], img_shape, fps)
    clip = {
        'keypoint': kp, 'keypoint_score': ks,
        'object_xy': det['object_xy'], 'object_score': det['object_score'],
        'object_class': det['object_class'],
        'img_shape': (int(img_shape[0]), int(img_shape[1])),
        'total_frames': int(tracks.shape[1] if tracks.size else clean.shape[1]),
    }
    return clip, clean, det


def generate_clip(label, rng, subject=None, view=None, fps=FPS, img_shape=IMG_SHAPE,
                  bystander_prob=0.07, truth=False):
    """
    Generate one trimmed clip of ``label`` (index or name) as a clip dict.

    ``rng`` is a ``numpy.random.Generator``; ``subject`` comes from
    ``make_subject`` and ``view`` is one of ``VIEWS`` (both drawn from
    ``rng`` when None).  With ``truth`` the dict also holds ``'truth'``: the
    3D joints, clean keypoints, part tracks and, per detection slot, whether
    it is a false positive -- for tests and plots, not for training.
    """
    label = _label_index(label)
    if subject is None:
        subject = make_subject(rng, 'random')
    if view is None:
        view = VIEWS[int(rng.integers(len(VIEWS)))]
    st = _streams(rng)
    _, scene_kind, script, program, cls = _SPECS[label]
    sc = st['scene']
    cam = _sample_camera(sc, view, img_shape)
    sgn = _dominant_hand(subject)[1]
    side = sgn if sc.random() < 0.75 else -sgn
    scene = _SCENES[scene_kind](cls, sc, st['background'], subject, side)
    out = _SCRIPTS[script](scene, sc, subject, fps)
    body = _PROGRAMS[program](out, scene, st['body'], subject, fps)
    persons = [_pose(subject, body['root'], body['w'], body['focus'], body['lean'], fps)]
    if st['extra'].random() < bystander_prob:
        persons.append(_bystander(st['extra'], out['n'], fps, side))
    tracks, held = _tracks(scene['objects'], out['moved'], out['n'])
    classes = [o['cls'] for o in scene['objects']]
    clip, clean, det = _render(persons, tracks, classes, held, cam, st, img_shape, fps)
    clip['label'] = label
    if truth:
        clip['truth'] = {
            'joints3d': np.stack(persons), 'keypoint': clean.astype(np.float32),
            'object_track': _project(tracks, cam).astype(np.float32), 'object_track3d': tracks,
            'object_track_class': np.asarray(classes, dtype=np.int64), 'held': held,
            'moved': scene['target'], 'is_fp': det['is_fp'], 'instance': det['instance'],
            'camera': cam, 'subject': subject, 'view': view,
        }
    return clip


# ---------------------------------------------------------------------------
# data sets

def generate_dataset(n_train, n_test, seed=0, n_subjects=(10, 5), fps=FPS, img_shape=IMG_SHAPE,
                     bystander_prob=0.07, labels=None):
    """
    Generate a PYSKL-style annotation dict with subject-disjoint splits.

    Labels are balanced (cycled, then shuffled); subjects are drawn per
    split from independent seed streams, and every clip has its own seed,
    so a clip does not change when other clips are added.
    """
    labels = (tuple(range(len(ACTIONS))) if labels is None
              else tuple(_label_index(x) for x in labels))
    annotations, split, subjects_out = [], {}, {}
    splits = (('train', n_train, n_subjects[0]), ('test', n_test, n_subjects[1]))
    for si, (name, count, n_sub) in enumerate(splits):
        sub_seq, clip_seq = np.random.SeedSequence([int(seed), si]).spawn(2)
        srng = np.random.default_rng(sub_seq)
        subjects = [make_subject(srng, f'{name}{k:02d}') for k in range(max(n_sub, 1))]
        crng = np.random.default_rng(clip_seq)
        lab = np.resize(np.array(labels), count)
        crng.shuffle(lab)
        who = np.resize(np.arange(len(subjects)), count)
        crng.shuffle(who)
        views = crng.integers(0, len(VIEWS), count)
        seeds = clip_seq.spawn(count)
        split[name] = []
        for i in range(count):
            sub = subjects[who[i]]
            clip = generate_clip(int(lab[i]), np.random.default_rng(seeds[i]), sub,
                                 VIEWS[views[i]], fps, img_shape, bystander_prob)
            clip['frame_dir'] = f'synth_{name}_{i:05d}'
            clip['original_shape'] = clip['img_shape']
            clip['subject'] = sub['id']
            clip['view'] = VIEWS[views[i]]
            annotations.append(clip)
            split[name].append(clip['frame_dir'])
        subjects_out[name] = subjects
    return {
        'split': split,
        'annotations': annotations,
        'classes': ACTIONS,
        'object_classes': IKEA_OBJECT_CLASSES,
        'generator': {
            'name': 'skobj_ros.synth', 'version': VERSION, 'seed': int(seed),
            'parameters': {
                'n_train': int(n_train), 'n_test': int(n_test),
                'n_subjects': tuple(int(x) for x in n_subjects), 'fps': fps,
                'img_shape': tuple(img_shape), 'bystander_prob': bystander_prob,
                'labels': labels, 'views': VIEWS,
            },
            'subjects': subjects_out,
        },
    }


# ---------------------------------------------------------------------------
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
    top = _obj(TABLE_TOP, [rng.uniform(-0.1, 0.1), rng.uniform(0.6, 0.75), FLOOR_Z],
               yaw=rng.uniform(-0.2, 0.2), upside_down=False)
    world = [top]
    side = _dominant_hand(subject)[1]
    for k in range(4):
        world.append(_obj(LEG, [-side * (0.55 + 0.09 * k), rng.uniform(0.3, 0.45), FLOOR_Z]))
    world.append(_obj(SHELF, [side * rng.uniform(0.6, 0.8), rng.uniform(0.5, 0.8), FLOOR_Z]))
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
        world.append(_obj(cls, np.asarray(pos) + origin))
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
            slots = _leg_slots(objs[table])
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
                    img_shape=IMG_SHAPE, blend_s=0.5, truth=False):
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
    """
    rng = np.random.default_rng(seed)
    if subject is None:
        subject = make_subject(rng, 'stream')
    if view is None:
        view = VIEWS[int(rng.integers(len(VIEWS)))]
    if labels is None:
        labels = _assembly_program(rng, n_segments)
    labels = [_label_index(x) for x in labels]
    if not labels:
        raise ValueError('a stream needs at least one segment')
    cam = _sample_camera(rng, view, img_shape)
    world = _initial_world(rng, subject)
    origin = np.zeros(3)
    held_idx, last = None, None
    joints, tracks, helds, frame_labels, segments = [], [], [], [], []
    start = 0
    for lab in labels:
        spec = _SPECS[lab]
        st = _streams(rng)
        sgn = _dominant_hand(subject)[1]
        side = sgn if st['scene'].random() < 0.75 else -sgn
        scene = _scene_from_world(world, spec, origin, st['scene'], subject, side, held_idx)
        scene['stream'] = True
        if spec.script == 'flip' and any(o['attached'] for o in scene['objects']):
            # a table with legs lands on its legs (or its top): keep it above the floor
            top = scene['objects'][scene['target']]
            scene['rise'] = (TABLE_Z if top['upside_down'] else FLOOR_Z) - top['pos'][2]
        out = _SCRIPTS[spec.script](scene, st['scene'], subject, fps)
        if spec.program == 'idle':
            out['moved'] = {}  # standing by leaves every part exactly where it is
        body = _PROGRAMS[spec.program](out, scene, st['body'], subject, fps)
        n = out['n']
        j = _pose(subject, body['root'], body['w'], body['focus'], body['lean'], fps) + origin
        nb = max(1, min(int(round(blend_s * fps)), n))
        fade = (1.0 - _smoothstep(np.arange(nb) / nb, 0.0, 1.0))[:, None]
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
    st = _streams(rng)
    persons = [np.concatenate(joints, 0)]
    classes = [o['cls'] for o in world]
    clip, clean, det = _render(persons, full, classes, held, cam, st, img_shape, fps)
    if truth:
        clip['truth'] = {
            'joints3d': np.stack(persons), 'keypoint': clean.astype(np.float32),
            'object_track': _project(full, cam).astype(np.float32), 'object_track3d': full,
            'object_track_class': np.asarray(classes, dtype=np.int64), 'held': held,
            'is_fp': det['is_fp'], 'instance': det['instance'], 'camera': cam,
            'subject': subject,
        }
    clip.update(stamp=np.arange(start) / float(fps), label=np.concatenate(frame_labels),
                segments=segments, classes=ACTIONS, fps=fps, view=view, subject=subject['id'])
    return clip


# ---------------------------------------------------------------------------
# command line

def summarize(data):
    """Return a text table of clip counts per class and split."""
    by_dir = {a['frame_dir']: a['label'] for a in data['annotations']}
    classes = data['classes']
    counts = {name: np.bincount([by_dir[f] for f in dirs], minlength=len(classes))
              for name, dirs in data['split'].items()}
    width = max(len(c) for c in classes)
    names = list(counts)
    lines = [f'{"class":{width}s} ' + ' '.join(f'{n:>6s}' for n in names)]
    for k, c in enumerate(classes):
        lines.append(f'{c:{width}s} ' + ' '.join(f'{counts[n][k]:6d}' for n in names))
    lines.append(f'{"total":{width}s} ' + ' '.join(f'{counts[n].sum():6d}' for n in names))
    return '\n'.join(lines)


def main(argv=None):
    """Generate an annotation file: ``python -m skobj_ros synth --out data/synth.pkl``."""
    parser = argparse.ArgumentParser(
        prog='skobj_ros synth',
        description='Generate synthetic IKEA-ASM-like 2D assembly clips (skeletons + '
                    'object centers) as a PYSKL annotation pickle.')
    parser.add_argument('--out', default='data/synth.pkl', help='output pickle path')
    parser.add_argument('--train', type=int, default=1400, help='number of training clips')
    parser.add_argument('--test', type=int, default=600, help='number of test clips')
    parser.add_argument('--seed', type=int, default=0, help='master seed')
    parser.add_argument('--train-subjects', type=int, default=10,
                        help='distinct subjects in the training split')
    parser.add_argument('--test-subjects', type=int, default=5,
                        help='distinct subjects in the test split (disjoint from train)')
    parser.add_argument('--fps', type=int, default=FPS, help='frame rate')
    parser.add_argument('--bystander-prob', type=float, default=0.07,
                        help='probability of a second person in a clip')
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    data = generate_dataset(args.train, args.test, seed=args.seed,
                            n_subjects=(args.train_subjects, args.test_subjects),
                            fps=args.fps, bystander_prob=args.bystander_prob)
    elapsed = time.perf_counter() - t0
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_annotations(out, data)
    print(summarize(data))
    print(f'wrote {out}: {len(data["annotations"])} clips in {elapsed:.1f} s (seed {args.seed})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
