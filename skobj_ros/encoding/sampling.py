"""
Which frames of a clip a window holds: PYSKL's UniformSampleFrames, end-weighted.

Test mode is PYSKL's seeded uniform sampling (the node's and
evaluation's, reproducible); train mode draws from an ``rng``.
``end_density`` above 1 moves the frames toward the window's end, the
action an online recognizer must name.
"""

from typing import Any, Dict

import numpy as np
from skobj_ros.encoding.clips import as_rng, clip_frames, OBJECT_KEYS, PERSON_KEYS


#: The range of ``end_density`` (1 = PYSKL's uniform sampling), checked wherever it is set.
END_DENSITY_RANGE = (1.0, 8.0)


class UniformSampleFrames:
    """
    Pick ``clip_len`` frames spread evenly over the clip, PYSKL's way.

    The clip is cut into ``clip_len`` equal segments and one frame is taken
    from each (``n >= 2 * clip_len``); with ``clip_len <= n < 2 * clip_len``
    ``n - clip_len`` random steps of two frames are spread over an otherwise
    consecutive run; a clip shorter than ``clip_len`` is looped from a start
    frame.  Test mode draws from a fresh ``np.random.RandomState(seed)`` on
    every call, in the order PYSKL's test sampler does (with
    ``p_interval=1``), so the same clip length always gives the same indices
    and they are PYSKL's own (the tests pin indices produced by PYSKL's code).
    Train mode draws from ``rng`` (a ``np.random.Generator``; None seeds a
    fresh one).  ``end_density`` above 1 (not PYSKL's) moves those frames
    toward the clip's end, a frame at fraction ``u`` of it to
    ``1 - (1 - u) ** end_density`` (clips of ``clip_len`` frames or more;
    below ``2 * clip_len`` the newest frames are then taken twice): on a
    stream the window's newest part, the action to name, gets more of the
    ``clip_len`` frames and its oldest part fewer, whatever the camera's
    frame rate (a 1.5 s window at 15 fps has 22 frames).  The
    per-frame arrays (``keypoint`` and ``keypoint_score`` on axis 1,
    ``object_*`` on axis 0) are gathered; ``frame_inds`` keeps the
    chosen source indices and ``total_frames`` becomes ``num_clips *
    clip_len``, the new length of those arrays.
    """

    def __init__(self, clip_len: int, num_clips: int = 1, test_mode: bool = True, seed: int = 255,
                 rng: Any = None, end_density: float = 1.0) -> None:
        if int(clip_len) < 1 or int(num_clips) < 1:
            raise ValueError('clip_len and num_clips must be positive')
        low, high = END_DENSITY_RANGE
        if not low <= float(end_density) <= high:
            raise ValueError(f'end_density must be in [{low:g}, {high:g}], got {end_density!r}')
        self.end_density = float(end_density)
        self.clip_len = int(clip_len)
        self.num_clips = int(num_clips)
        self.test_mode = bool(test_mode)
        self.seed = seed
        self.rng: Any = None if self.test_mode else as_rng(rng)

    def _one_clip(self, num_frames: int, index: int, state: Any) -> Any:
        clip_len = self.clip_len
        if self.test_mode:
            rand_int = state.randint
        else:
            def rand_int(high: Any) -> Any:
                return state.integers(0, high)
        if num_frames < clip_len:
            if self.test_mode:
                start = index if num_frames < self.num_clips else \
                    index * num_frames // self.num_clips
            else:
                start = int(rand_int(num_frames))
            return np.arange(start, start + clip_len)
        if num_frames < 2 * clip_len:
            steps = np.zeros(clip_len + 1, np.int64)
            steps[state.choice(clip_len + 1, num_frames - clip_len, replace=False)] = 1
            return np.arange(clip_len) + np.cumsum(steps)[:-1]
        bounds = np.arange(clip_len + 1) * num_frames // clip_len
        return bounds[:-1] + rand_int(np.diff(bounds))

    def frame_indices(self, num_frames: int) -> Any:
        """Return the sampled source frame indices for a clip of ``num_frames``."""
        num_frames = int(num_frames)
        if num_frames < 1:
            raise ValueError('cannot sample frames from an empty clip')
        state = np.random.RandomState(self.seed) if self.test_mode else self.rng
        parts = []
        for index in range(self.num_clips):
            if self.test_mode:
                # PYSKL draws the p_interval ratio and offset first; keep the stream aligned.
                state.rand()
                state.randint(1)
            parts.append(self._one_clip(num_frames, index, state))
        inds = np.mod(np.concatenate(parts), num_frames).astype(np.int64)
        if self.end_density != 1.0 and num_frames >= self.clip_len:
            u = (inds + 0.5) / num_frames
            inds = np.floor((1.0 - (1.0 - u) ** self.end_density) * num_frames)
            inds = np.clip(inds, 0, num_frames - 1).astype(np.int64)
        return inds

    def __call__(self, clip: Dict[str, Any]) -> Any:
        inds = self.frame_indices(clip_frames(clip))
        out = dict(clip)
        for key in PERSON_KEYS:
            if key in out:
                out[key] = np.take(np.asarray(out[key]), inds, axis=1)
        for key in OBJECT_KEYS:
            if key in out:
                out[key] = np.take(np.asarray(out[key]), inds, axis=0)
        out['frame_inds'] = inds
        out['total_frames'] = int(inds.size)
        out['clip_len'] = self.clip_len
        out['num_clips'] = self.num_clips
        return out
