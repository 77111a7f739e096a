"""Constants, the action table and small numeric helpers shared by the synthetic generator."""

from collections import namedtuple
from dataclasses import dataclass

import numpy as np
from skobj_ros.layout import IKEA_OBJECT_CLASSES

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

SPECS = tuple(ActionSpec(*spec) for spec in (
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
ACTIONS = tuple(spec.label for spec in SPECS)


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

STREAMS = ('scene', 'background', 'body', 'keypoint', 'object', 'extra')

# Which boards a segmenter mixes up.
CONFUSABLE = {
    TABLE_TOP: (SHELF,), LEG: (LEG,), SHELF: (TABLE_TOP, BOTTOM_PANEL),
    SIDE_PANEL: (FRONT_PANEL, REAR_PANEL), FRONT_PANEL: (SIDE_PANEL, REAR_PANEL),
    BOTTOM_PANEL: (SHELF, REAR_PANEL), REAR_PANEL: (SIDE_PANEL, BOTTOM_PANEL),
}

# Per-joint keypoint score level and missing rate (face, shoulders, elbows,
# wrists, hips, knees, ankles), roughly as Keypoint R-CNN behaves.
JOINT_SCORE = np.array([0.9, 0.88, 0.88, 0.8, 0.8, 0.85, 0.85, 0.75, 0.75, 0.68, 0.68,
                        0.72, 0.72, 0.62, 0.62, 0.52, 0.52])
JOINT_MISS = np.array([0.01, 0.012, 0.012, 0.03, 0.03, 0.01, 0.01, 0.02, 0.02, 0.045,
                       0.045, 0.02, 0.02, 0.035, 0.035, 0.06, 0.06])


@dataclass(frozen=True)
class Randomization:
    """
    How widely the generator varies what it draws; the defaults are the demo's (``demo``).

    Ranges are ``(low, high)`` of uniform draws. ``around`` is the share of
    clips and streams without a given view filmed from any azimuth around the
    bench (view name ``around``) instead of the top / front / side cameras;
    ``always17`` the share of persons whose estimator publishes every joint
    (the missed ones at arbitrary places with a low score, ``perturb``'s
    ``low-joints``); ``walker`` and ``coworker`` the share of clips with a
    person walking through and with a second worker doing another action
    beside, each with its own parts. ``demo`` draws exactly what the
    generator drew before the others existed (the same seed, the same clip).
    """

    name: str = 'demo'
    height: tuple = (1.55, 1.95)
    speed: tuple = (0.75, 1.3)
    camera_scale: tuple = (330.0, 460.0)
    camera_dist: tuple = (2.5, 4.5)
    around: float = 0.0
    pose_noise: tuple = (0.003, 0.008)
    joint_miss: tuple = (0.5, 1.5)
    always17: float = 0.0
    bystander: float = 0.07
    walker: float = 0.0
    coworker: float = 0.0


#: ``demo``: the generator as the demo, the tests and the scene sets use it; ``wide``: every
#: range widened for training models that must hold on scenes and pipelines they never saw.
RANDOMIZATIONS = {
    'demo': Randomization(),
    'wide': Randomization(name='wide', height=(1.45, 2.02), speed=(0.55, 1.6),
                          camera_scale=(230.0, 560.0), camera_dist=(2.0, 6.0), around=0.35,
                          pose_noise=(0.002, 0.02), joint_miss=(0.3, 4.0), always17=0.25,
                          bystander=0.2, walker=0.1, coworker=0.12),
}


def randomization(value=None):
    """Return the :class:`Randomization` of a name, itself, or the demo's for None."""
    if value is None:
        return RANDOMIZATIONS['demo']
    if isinstance(value, Randomization):
        return value
    if value not in RANDOMIZATIONS:
        raise ValueError(f'randomization {value!r}: must be one of {", ".join(RANDOMIZATIONS)}')
    return RANDOMIZATIONS[value]


# small helpers

def smoothstep(x, a, b):
    """Smoothstep from 0 at ``a`` to 1 at ``b`` (clipped outside)."""
    u = np.clip((np.asarray(x, dtype=float) - a) / max(b - a, 1e-6), 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def smooth_noise(rng, n, dims, fps, fmax, amp):
    """Smooth band-limited noise ``[n, dims]`` with RMS about ``amp``."""
    k = 4
    f = rng.uniform(0.05, fmax, size=(k, dims))
    ph = rng.uniform(0.0, 2 * np.pi, size=(k, dims))
    a = rng.uniform(0.5, 1.0, size=(k, dims))
    t = np.arange(n)[:, None, None] / fps
    s = (a * np.sin(2 * np.pi * f * t + ph)).sum(1)
    return s * (amp / np.sqrt(0.5 * (a ** 2).sum(0)))


def rot_z(a):
    a = np.asarray(a, dtype=float)
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


def rot_x(a):
    a = np.asarray(a, dtype=float)
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1),
                     np.stack([z, s, c], -1)], -2)


def unit(v, fallback=(0.0, 0.0, 1.0)):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 1e-9, v / np.maximum(n, 1e-9), np.asarray(fallback, dtype=float))


def smooth(x, k):
    """Average over a window of ``k`` (odd) along axis 0, edges padded."""
    if k <= 1 or x.shape[0] < 2:
        return x
    pad = k // 2
    xp = np.concatenate([np.repeat(x[:1], pad, 0), x, np.repeat(x[-1:], pad, 0)], 0)
    c = np.cumsum(np.concatenate([np.zeros_like(x[:1]), xp], 0), 0)
    return (c[k:] - c[:-k]) / k


def runs(start, length):
    """Extend every True of ``start`` (time on the last axis) into a run of ``length``."""
    out = start.copy()
    for k in range(1, int(length)):
        out[..., k:] |= start[..., :-k]
    return out


def frames(rng, lo, hi, subject, fps):
    dur = rng.uniform(lo, hi) / subject['speed']
    return int(np.clip(round(dur * fps), MIN_SECONDS * fps, MAX_SECONDS * fps))


def phase_ramp(n):
    return np.linspace(0.0, 1.0, n)


def label_index(label):
    if isinstance(label, str):
        return ACTIONS.index(label)
    label = int(label)
    if not 0 <= label < len(ACTIONS):
        raise ValueError(f'label must be in [0, {len(ACTIONS)}), got {label}')
    return label
