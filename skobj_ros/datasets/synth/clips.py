"""Trimmed clips and the train / test data set, in the annotation layout PYSKL reads."""

import numpy as np
from skobj_ros.datasets.synth.body import (body_idle, dominant_hand, make_subject, PROGRAMS,
                                           solve_pose)
from skobj_ros.datasets.synth.common import (ACTIONS, FPS, IMG_SHAPE, label_index, randomization,
                                             rot_z, SPECS, STREAMS, VERSION, VIEWS)
from skobj_ros.datasets.synth.detector import detect, keypoint_noise, project, sample_camera
from skobj_ros.datasets.synth.scene import SCENES, SCRIPTS
from skobj_ros.layout import IKEA_OBJECT_CLASSES


# clips

def stream_rngs(rng):
    seeds = rng.integers(0, 2 ** 63 - 1, size=len(STREAMS))
    return {k: np.random.default_rng(int(s)) for k, s in zip(STREAMS, seeds)}


def _bystander(rng, n, fps, side):
    sub = make_subject(rng, 'bystander')
    body = body_idle({'n': n, 'root': np.zeros((n, 2)), 'ctx': {}}, None, rng, sub, fps)
    j = solve_pose(sub, body['root'], body['w'], body['focus'], body['lean'], fps)
    off = np.array([-side * rng.uniform(1.2, 2.2), rng.uniform(0.6, 2.0), 0.0])
    return j @ rot_z(rng.uniform(-np.pi, np.pi)).T + off


def _walker(rng, n, fps, randomize):
    """Return the joints of a person walking through the scene at 1.1-1.6 m/s, passing mid-clip."""
    from skobj_ros.datasets.synth.body import rest_hands
    sub = make_subject(rng, 'walker', randomize)
    t = (np.arange(n) - n / 2) / fps
    speed = rng.uniform(1.1, 1.6) * (1.0 if rng.random() < 0.5 else -1.0)
    depth = rng.uniform(0.9, 2.2)
    root = np.stack([speed * t + rng.uniform(-0.5, 0.5), np.full(n, depth)], -1)
    w = rest_hands(sub, root, rng, fps)
    focus = np.concatenate([root + [np.sign(speed) * 2.0, 0.0],
                            np.full((n, 1), 0.85 * sub['height'])], 1)
    return solve_pose(sub, root, w, focus, np.zeros(n), fps)


def _coworker(rng, n, fps, img_shape, randomize, label):
    """
    Return a second worker doing another action at a bench of his own beside, with his parts.

    Returns ``(joints [n, 17, 3], tracks [N, n, 3], held [N, n], classes)``;
    his program is cut or held at its last frame to ``n`` frames.
    """
    other = int(rng.integers(len(ACTIONS) - 1))
    other += other >= label
    _, scene_kind, script, program, cls = SPECS[other]
    sub = make_subject(rng, 'coworker', randomize)
    st = stream_rngs(rng)
    side = 1.0 if rng.random() < 0.5 else -1.0
    scene = SCENES[scene_kind](cls, st['scene'], st['background'], sub, side)
    out = SCRIPTS[script](scene, st['scene'], sub, fps)
    body = PROGRAMS[program](out, scene, st['body'], sub, fps)
    j = solve_pose(sub, body['root'], body['w'], body['focus'], body['lean'], fps)
    tracks, held = _tracks(scene['objects'], out['moved'], out['n'])
    keep = np.minimum(np.arange(n), out['n'] - 1)
    turn = rot_z(rng.uniform(-0.6, 0.6))
    offset = np.array([side * rng.uniform(1.5, 2.4), rng.uniform(-0.3, 0.6), 0.0])
    j = j[keep] @ turn.T + offset
    tracks = tracks[:, keep] @ turn.T + offset
    return j, tracks, held[:, keep], [o['cls'] for o in scene['objects']]


def _tracks(objects, moved, n):
    tracks = np.repeat(np.array([o['pos'] for o in objects]).reshape(-1, 1, 3), n, 1)
    held = np.zeros((len(objects), n), bool)
    for i, (path, hd) in moved.items():
        tracks[i], held[i] = path, hd
    return tracks, held


def render(persons, tracks, classes, held, cam, st, img_shape, fps, randomize=None):
    clean = project(np.stack(persons), cam)
    kp, ks = keypoint_noise(clean, st['keypoint'], img_shape, randomize)
    det = detect(project(tracks, cam), classes, held, st['object'], img_shape, fps)
    clip = {
        'keypoint': kp, 'keypoint_score': ks,
        'object_xy': det['object_xy'], 'object_score': det['object_score'],
        'object_class': det['object_class'],
        'img_shape': (int(img_shape[0]), int(img_shape[1])),
        'total_frames': int(tracks.shape[1] if tracks.size else clean.shape[1]),
    }
    return clip, clean, det


def generate_clip(label, rng, subject=None, view=None, fps=FPS, img_shape=IMG_SHAPE,
                  bystander_prob=None, truth=False, randomize=None):
    """
    Generate one trimmed clip of ``label`` (index or name) as a clip dict.

    ``rng`` is a ``numpy.random.Generator``; ``subject`` comes from
    ``make_subject`` and ``view`` is one of ``VIEWS`` or ``around`` (both
    drawn from ``rng`` when None).  ``randomize`` (a
    :class:`~skobj_ros.datasets.synth.common.Randomization` or its name,
    default ``demo``) sets how widely the rest is drawn; ``bystander_prob``
    overrides its bystander share.  With ``truth`` the dict also holds
    ``'truth'``: the 3D joints, clean keypoints, part tracks and, per
    detection slot, whether it is a false positive -- for tests and plots,
    not for training.
    """
    r = randomization(randomize)
    label = label_index(label)
    if bystander_prob is None:
        bystander_prob = r.bystander
    if subject is None:
        subject = make_subject(rng, 'random', r)
    if view is None:
        view = VIEWS[int(rng.integers(len(VIEWS)))]
        if r.around and rng.random() < r.around:
            view = 'around'
    st = stream_rngs(rng)
    _, scene_kind, script, program, cls = SPECS[label]
    sc = st['scene']
    cam = sample_camera(sc, view, img_shape, r)
    sgn = dominant_hand(subject)[1]
    side = sgn if sc.random() < 0.75 else -sgn
    scene = SCENES[scene_kind](cls, sc, st['background'], subject, side)
    out = SCRIPTS[script](scene, sc, subject, fps)
    body = PROGRAMS[program](out, scene, st['body'], subject, fps)
    persons = [solve_pose(subject, body['root'], body['w'], body['focus'], body['lean'], fps)]
    if st['extra'].random() < bystander_prob:
        persons.append(_bystander(st['extra'], out['n'], fps, side))
    tracks, held = _tracks(scene['objects'], out['moved'], out['n'])
    classes = [o['cls'] for o in scene['objects']]
    if r.walker and st['extra'].random() < r.walker:
        persons.append(_walker(st['extra'], out['n'], fps, r))
    if r.coworker and st['extra'].random() < r.coworker:
        j, more, more_held, more_cls = _coworker(st['extra'], out['n'], fps, img_shape, r, label)
        persons.append(j)
        tracks = np.concatenate([tracks, more])
        held = np.concatenate([held, more_held])
        classes = classes + more_cls
    clip, clean, det = render(persons, tracks, classes, held, cam, st, img_shape, fps, r)
    clip['label'] = label
    if truth:
        clip['truth'] = {
            'joints3d': np.stack(persons), 'keypoint': clean.astype(np.float32),
            'object_track': project(tracks, cam).astype(np.float32), 'object_track3d': tracks,
            'object_track_class': np.asarray(classes, dtype=np.int64), 'held': held,
            'moved': scene['target'], 'is_fp': det['is_fp'], 'instance': det['instance'],
            'camera': cam, 'subject': subject, 'view': view,
        }
    return clip


# data sets

def generate_dataset(n_train, n_test, seed=0, n_subjects=(10, 5), fps=FPS, img_shape=IMG_SHAPE,
                     bystander_prob=None, labels=None, on_clip=None, randomize=None):
    """
    Generate a PYSKL-style annotation dict with subject-disjoint splits.

    Labels are balanced (cycled, then shuffled); subjects are drawn per
    split from independent seed streams, and every clip has its own seed,
    so a clip does not change when other clips are added. ``on_clip()``
    (optional) is called after each clip (a progress bar); it draws nothing.
    ``randomize`` (``demo`` or ``wide``): see :func:`generate_clip`; with
    ``wide`` a share of the clips is filmed from ``around`` the bench.
    """
    r = randomization(randomize)
    if bystander_prob is None:
        bystander_prob = r.bystander
    labels = (tuple(range(len(ACTIONS))) if labels is None
              else tuple(label_index(x) for x in labels))
    annotations, split, subjects_out = [], {}, {}
    splits = (('train', n_train, n_subjects[0]), ('test', n_test, n_subjects[1]))
    for si, (name, count, n_sub) in enumerate(splits):
        sub_seq, clip_seq = np.random.SeedSequence([int(seed), si]).spawn(2)
        srng = np.random.default_rng(sub_seq)
        subjects = [make_subject(srng, f'{name}{k:02d}', r) for k in range(max(n_sub, 1))]
        crng = np.random.default_rng(clip_seq)
        lab = np.resize(np.array(labels), count)
        crng.shuffle(lab)
        who = np.resize(np.arange(len(subjects)), count)
        crng.shuffle(who)
        views = [VIEWS[v] for v in crng.integers(0, len(VIEWS), count)]
        if r.around:
            views = ['around' if u < r.around else v for v, u in zip(views, crng.random(count))]
        seeds = clip_seq.spawn(count)
        split[name] = []
        for i in range(count):
            sub = subjects[who[i]]
            clip = generate_clip(int(lab[i]), np.random.default_rng(seeds[i]), sub,
                                 views[i], fps, img_shape, bystander_prob, randomize=r)
            clip['frame_dir'] = f'synth_{name}_{i:05d}'
            clip['original_shape'] = clip['img_shape']
            clip['subject'] = sub['id']
            clip['view'] = views[i]
            annotations.append(clip)
            split[name].append(clip['frame_dir'])
            if on_clip is not None:
                on_clip()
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
                'labels': labels, 'views': VIEWS, 'randomization': r.name,
            },
            'subjects': subjects_out,
        },
    }
