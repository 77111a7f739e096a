"""The worker: proportions, body programs (hand targets, attention, path) and the 3D pose."""

import numpy as np
from skobj_ros.datasets.synth.common import (FPS, phase_ramp, randomization, rot_z, smooth,
                                             smooth_noise, smoothstep, TOP_HALF, unit)
from skobj_ros.layout import NUM_JOINTS


# subjects

def make_subject(rng, subject_id='s0', randomize=None):
    """
    Draw a subject: body size and proportions, speed, handedness and style.

    Train and test splits draw their subjects from disjoint seed streams, so
    a model is tested on bodies and movement styles it never saw.
    ``randomize`` (a :class:`~skobj_ros.datasets.synth.common.Randomization`
    or its name) sets the ranges of height and speed.
    """
    r = randomization(randomize)
    return {
        'id': str(subject_id),
        'height': float(rng.uniform(*r.height)),
        'shoulder': float(rng.uniform(0.9, 1.12)),
        'hip': float(rng.uniform(0.9, 1.15)),
        'arm': float(rng.uniform(0.93, 1.07)),
        'speed': float(rng.uniform(*r.speed)),
        'handedness': 'left' if rng.random() < 0.25 else 'right',
        'amplitude': float(rng.uniform(0.8, 1.25)),
        'sway': float(rng.uniform(0.005, 0.02)),
        'lean': float(rng.uniform(-0.05, 0.12)),
    }


# body programs: hand targets, point of attention, root path and extra lean

def _dims(subject):
    """Return the body's lengths in metres (half widths of shoulders and hips, limb lengths)."""
    h = subject['height']
    return {'height': h, 'hip_z': 0.515 * h, 'torso': 0.30 * h,
            'shoulder_half': 0.118 * h * subject['shoulder'],
            'hip_half': 0.055 * h * subject['hip'], 'upper_arm': 0.186 * h * subject['arm'],
            'forearm': 0.15 * h * subject['arm'], 'thigh': 0.245 * h, 'shin': 0.246 * h}


def dominant_hand(subject):
    """Index of the dominant hand in ``[left, right]`` and its side sign."""
    return (1, 1.0) if subject['handedness'] == 'right' else (0, -1.0)


def _root3(root, z=0.0):
    return np.concatenate([root, np.full((len(root), 1), z)], 1)


def rest_hands(subject, root, rng, fps):
    d = _dims(subject)
    n = len(root)
    rest = np.empty((n, 2, 3))
    rest[:, :, 0] = root[:, None, 0] + np.array([-1.0, 1.0]) * (d['shoulder_half'] + 0.04)
    rest[:, :, 1] = root[:, None, 1] + 0.06
    rest[:, :, 2] = 0.49 * d['height']
    return rest + smooth_noise(rng, n, 6, fps, 0.4, subject['sway']).reshape(n, 2, 3)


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
    tau = phase_ramp(n)
    rest = rest_hands(subject, root, rng, fps)
    grip = _pair(c['path'], rng.uniform(0.09, 0.2))
    grip += smooth_noise(rng, n, 6, fps, 1.5, 0.004).reshape(n, 2, 3)
    g = smoothstep(tau, c['tr0'], c['tg'])
    w = _lerp(rest, grip, g)
    w[:, :, 2] += 0.07 * np.sin(np.pi * g)[:, None]
    focus = _lerp(_ahead(root, subject), c['path'], smoothstep(tau, c['tr0'] - 0.15, c['tr0']))
    return {'w': w, 'focus': focus, 'root': root, 'lean': np.zeros(n)}


def _body_lay(out, scene, rng, subject, fps):
    c, n, root = out['ctx'], out['n'], out['root']
    tau = phase_ramp(n)
    rest = rest_hands(subject, root, rng, fps)
    grip = _pair(c['path'], rng.uniform(0.09, 0.2))
    grip += smooth_noise(rng, n, 6, fps, 1.5, 0.004).reshape(n, 2, 3)
    r = smoothstep(tau, c['trel'], c['trel'] + rng.uniform(0.15, 0.3))
    w = _lerp(grip, rest, r)
    w[:, :, 2] += 0.05 * np.sin(np.pi * r)[:, None]
    focus = _lerp(c['path'], _ahead(root, subject),
                  smoothstep(tau, c['trel'] + 0.1, c['trel'] + 0.35))
    return {'w': w, 'focus': focus, 'root': root, 'lean': np.zeros(n)}


def _body_attach(out, scene, rng, subject, fps):
    c, n, root = out['ctx'], out['n'], out['root']
    tau, t = phase_ramp(n), np.arange(n) / fps
    rest = rest_hands(subject, root, rng, fps)
    half = rng.uniform(0.09, 0.2)
    m = smoothstep(tau, c['trel'], c['trel'] + 0.12)
    grip = _pair(c['path'], half + rng.uniform(0.06, 0.14) * m)
    grip += smooth_noise(rng, n, 6, fps, 1.5, 0.004).reshape(n, 2, 3)
    f = rng.uniform(1.0, 2.2) * subject['speed']
    amp = rng.uniform(0.02, 0.045) * subject['amplitude']
    ph = np.array([0.0, np.pi if rng.random() < 0.5 else 0.0])
    tap = amp * (0.5 - 0.5 * np.cos(2 * np.pi * f * t[:, None] + ph)) * m[:, None]
    grip[:, :, 1] += tap
    grip[:, :, 2] -= 0.4 * tap
    w = _lerp(rest, grip, np.minimum(1.0, smoothstep(tau, -0.05, 0.0)))
    lean = rng.uniform(0.1, 0.25) * m
    return {'w': w, 'focus': c['path'], 'root': root, 'lean': lean}


def body_idle(out, scene, rng, subject, fps):
    n = out['n']
    root = out['root'] + smooth_noise(rng, n, 2, fps, 0.3, 0.02)
    d = _dims(subject)
    h, di, sgn = d['height'], *dominant_hand(subject)
    r3 = _root3(root)
    w = rest_hands(subject, root, rng, fps)
    w += smooth_noise(rng, n, 6, fps, 0.5, rng.uniform(0.02, 0.06) * subject['amplitude']).reshape(
        n, 2, 3)
    kind = rng.choice(5, p=(0.3, 0.2, 0.2, 0.15, 0.15))
    dur = n / fps
    a = rng.uniform(0.0, 0.5) * dur
    b = a + rng.uniform(0.25, 0.5) * dur
    t = np.arange(n) / fps
    env = smoothstep(t, a, a + 0.5) * (1.0 - smoothstep(t, b, b + 0.5))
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
    focus = _ahead(root, subject) + smooth_noise(rng, n, 3, fps, 0.3, 0.5)
    leg = out.get('ctx', {}).get('leg')
    if leg is not None:
        look = rng.uniform(0.0, 0.7)
        focus = _lerp(focus, leg, look * smoothstep(t, a, a + 0.5))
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
    return smoothstep(np.arange(n) / fps, -0.15, arrive)


def _body_align(out, scene, rng, subject, fps):
    c, n, root = out['ctx'], out['n'], out['root']
    t = np.arange(n) / fps
    di, sgn = dominant_hand(subject)
    amp = subject['amplitude']
    rest = rest_hands(subject, root, rng, fps)
    tgt = np.empty((n, 2, 3))
    tgt[:, di] = c['leg'] + [sgn * 0.02, -0.05, 0.08]
    tgt[:, 1 - di] = c['thread'] + [-sgn * 0.02, -0.06, 0.04]
    tgt += smooth_noise(rng, n, 6, fps, 1.5, rng.uniform(0.006, 0.015) * amp).reshape(n, 2, 3)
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
    di, sgn = dominant_hand(subject)
    leg = c['leg']
    rest = rest_hands(subject, root, rng, fps)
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
    di, sgn = dominant_hand(subject)
    leg = c['leg']
    rest = rest_hands(subject, root, rng, fps)
    amp = rng.uniform(0.35, 0.7) * subject['amplitude']
    f = rng.uniform(1.8, 2.8) * subject['speed']
    fb = rng.uniform(0.25, 0.5)
    env = 0.5 + 0.5 * np.tanh(3.0 * np.sin(2 * np.pi * fb * t + rng.uniform(0, 2 * np.pi)))
    theta = _toward_worker(leg, root) + sgn * 0.3 + amp * np.sin(2 * np.pi * f * t) * env
    tgt = np.empty((n, 2, 3))
    tgt[:, di] = leg + np.stack([0.05 * np.cos(theta), 0.05 * np.sin(theta),
                                 0.1 + 0.01 * np.sin(4 * np.pi * f * t) * env], -1)
    edge = np.asarray(c['table'], dtype=float) + [-sgn * 0.15, -0.25, 0.03]
    tgt[:, 1 - di] = edge + smooth_noise(rng, n, 3, fps, 0.8, 0.005)
    w = _lerp(rest, tgt, _start_on(n, fps, rng, scene))
    return {'w': w, 'focus': leg, 'root': root, 'lean': np.full(n, rng.uniform(0.05, 0.2))}


def _body_table(out, scene, rng, subject, fps):
    c, n = out['ctx'], out['n']
    tau = phase_ramp(n)
    half = rng.uniform(0.16, 0.24)
    local = np.array([[-half, -TOP_HALF + 0.02, 0.02], [half, -TOP_HALF + 0.02, 0.02]])
    g0 = c['top0'] + local @ rot_z(c['yaw0']).T
    grips = c['pivot'][:, None] + np.einsum('tij,kj->tki', c['rot'], g0 - c['pivot0'])
    grips += smooth_noise(rng, n, 6, fps, 1.0, 0.004).reshape(n, 2, 3)
    a = smoothstep(tau, c['ts'] - rng.uniform(0.1, 0.2), c['ts'])
    rel = smoothstep(tau, c['trel'], c['trel'] + rng.uniform(0.12, 0.25))
    m = a * (1.0 - rel)
    root = out['root']
    if c['kind'] == 'rotate':
        shift = grips.mean(1)[:, :2] - grips.mean(1)[:1, :2]
        root = root + 0.4 * shift * m[:, None]
    rest = rest_hands(subject, root, rng, fps)
    w = _lerp(rest, grips, m)
    lean = rng.uniform(0.1, 0.3) * m if c['kind'] == 'push' else 0.05 * m
    focus = c['pivot'] + np.einsum('tij,j->ti', c['rot'], c['top0'] - c['pivot0'])
    return {'w': w, 'focus': focus, 'root': root, 'lean': lean}


PROGRAMS = {
    'idle': body_idle, 'align': _body_align, 'spin': _body_spin, 'tighten': _body_tighten,
    'pick': _body_pick, 'lay': _body_lay, 'attach': _body_attach, 'flip': _body_table,
    'push': _body_table, 'rotate': _body_table,
}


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
    p = unit(p, (0.0, 0.0, -1.0))
    return a + u * along + p * perp, a + u * d


def solve_pose(subject, root, w, focus, lean, fps=FPS):
    """Solve COCO-17 3D joints ``[T, 17, 3]`` that put the wrists on ``w``."""
    d = _dims(subject)
    h, n = d['height'], len(root)
    reach = 0.96 * (d['upper_arm'] + d['forearm'])
    hands = w.mean(1)
    yaw = np.arctan2(hands[:, 0] - root[:, 0], np.maximum(hands[:, 1] - root[:, 1], 0.05))
    yaw = smooth(np.clip(0.6 * yaw, -0.6, 0.6), 5)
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
    phi_t = smooth(_PHI[best // len(_SQUAT)], 7)
    sq_t = smooth(_SQUAT[best % len(_SQUAT)] * h, 7)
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
    moving = smooth(np.minimum(step * fps, 1.0), 5)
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
        u_z = unit(w[:, k] - j[:, 5 + k])[:, 2:]
        pole = s * lat3 - 0.8 * fwd3 - [0.0, 0.0, 1.2] * np.clip(u_z + 0.5, 0.0, 1.0)
        elbow, wrist = _two_bone(j[:, 5 + k], w[:, k], d['upper_arm'], d['forearm'], pole)
        j[:, 7 + k], j[:, 9 + k] = elbow, wrist
    # head turned toward the point of attention
    head = neck + 0.07 * h * unit(up_t + [0.0, 0.0, 0.6])
    torso_fwd = np.concatenate([np.cos(phi_t)[:, None] * fwd, -np.sin(phi_t)[:, None]], 1)
    fh = unit(0.5 * torso_fwd + unit(focus - head))
    lh = unit(np.stack([fh[:, 1], -fh[:, 0], np.zeros(n)], -1), (1.0, 0.0, 0.0))
    uh = np.cross(lh, fh)
    j[:, 0] = head + 0.06 * h * fh
    for k, s in enumerate((-1.0, 1.0)):
        j[:, 1 + k] = head + 0.05 * h * fh + 0.02 * h * uh + s * 0.018 * h * lh
        j[:, 3 + k] = head + s * 0.045 * h * lh + 0.01 * h * uh
    return j
