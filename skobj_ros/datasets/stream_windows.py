"""
Training clips cut from continuous streams: the windows the online node actually sees.

The isolated clips of :func:`skobj_ros.datasets.synth.generate_dataset` each
hold one action from its start to its end, in a fresh scene. Online, the
recognizer classifies ``window_sec`` slices of one continuous recording
(:func:`~skobj_ros.datasets.synth.generate_stream`: one subject and camera,
parts that stay where they were put, actions blending into each other), and
most 2 s windows straddle an action change. This module cuts such windows
from seeded streams, in the same annotation layout, and appends them to a
data set's training split. The generator itself is unchanged.

Each window is labelled one of two ways (``label``): ``majority``, the
label of most of its frames (how the live demo scores a window), or
``end``, the action in force at its last frame -- what the node is scored
against on the stream, and what it must say to report a new action early.
Window ends fall uniformly over the stream, so ``end`` windows hold every
phase of an action (its first 0.25 s as often as the stream has them).

``python -m skobj_ros stream-windows --data IN.pkl --out OUT.pkl
--windows 360 --seed 1000 [--label end]`` (stream seeds ``[seed, i]``; keep them apart
from the demo's streams: seed 7 live, 0 for the demo bag).
"""


import numpy as np

from skobj_ros.datasets.synth import generate_stream


#: How a window is labelled: most of its frames, or the action at its last frame.
LABELS = ('majority', 'end')


def cut_windows(stream, count, window_frames, rng, name, label='majority'):
    """Return ``count`` random ``window_frames``-frame windows of ``stream`` as clip dicts."""
    if label not in LABELS:
        raise ValueError(f'label={label!r}: must be one of {", ".join(LABELS)}')
    total = len(stream['label'])
    if total < window_frames:
        return []
    starts = np.sort(rng.integers(0, total - window_frames + 1, count))
    out = []
    for k, a in enumerate(starts.tolist()):
        b = a + window_frames
        ks = stream['keypoint_score'][:, a:b]
        seen = ks.max(axis=(1, 2)) > 0  # the node only encodes persons it saw in the window
        if not seen.any():
            continue
        if label == 'end':
            value = int(stream['label'][b - 1])
        else:  # majority label: ties go to the lower class index
            value = int(np.argmax(np.bincount(stream['label'][a:b])))
        out.append({
            'frame_dir': f'{name}_{k:03d}_{a:05d}',
            'label': value,
            'img_shape': tuple(stream['img_shape']),
            'original_shape': tuple(stream['img_shape']),
            'total_frames': window_frames,
            'keypoint': np.ascontiguousarray(stream['keypoint'][seen, a:b]),
            'keypoint_score': np.ascontiguousarray(ks[seen]),
            'object_xy': np.ascontiguousarray(stream['object_xy'][a:b]),
            'object_score': np.ascontiguousarray(stream['object_score'][a:b]),
            'object_class': np.ascontiguousarray(stream['object_class'][a:b]),
            'subject': stream['subject'],
            'view': stream['view'],
        })
    return out


def stream_windows(count, seed, window_sec=2.0, segments=None, per_stream=16, label='majority',
                   randomize=None):
    """
    Return ``count`` windows cut from streams seeded ``[seed, 0]``, ``[seed, 1]``, ...

    ``segments`` None plays the whole LACK-style program once per stream, so the
    windows have the class mix of the demo stream (leg handling dominates).
    ``randomize`` (``demo`` or ``wide``) is the streams' randomization
    (:func:`~skobj_ros.datasets.synth.generate_stream`).
    """
    windows, index = [], 0
    while len(windows) < count:
        ss = np.random.SeedSequence([int(seed), index])
        stream_seed, cut_seed = ss.spawn(2)
        stream = generate_stream(n_segments=segments,
                                 seed=np.random.default_rng(stream_seed), randomize=randomize)
        frames = int(round(window_sec * float(stream['fps'])))
        take = min(per_stream, count - len(windows))
        windows += cut_windows(stream, take, frames, np.random.default_rng(cut_seed),
                               f'stream{int(seed)}_{index:04d}', label=label)
        index += 1
    return windows[:count]


def add_stream_windows(data, count, seed, window_sec=2.0, split='train', label='majority',
                       randomize=None, per_stream=16):
    """Append ``count`` stream windows to ``data``'s ``split`` (in place); return ``data``."""
    windows = stream_windows(count, seed, window_sec, label=label, randomize=randomize,
                             per_stream=per_stream)
    data['annotations'] = list(data['annotations']) + windows
    data['split'] = dict(data['split'])
    names = [w['frame_dir'] for w in windows]
    data['split'][split] = list(data['split'].get(split, [])) + names
    data.setdefault('generator', {})['stream_windows'] = {
        'count': int(count), 'seed': int(seed), 'window_sec': float(window_sec),
        'split': split, 'label': label, 'randomization': randomize or 'demo',
        'per_stream': int(per_stream)}
    return data
