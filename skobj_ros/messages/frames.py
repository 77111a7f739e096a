"""
Plain containers for one camera frame of skeletons and objects.

They are what the message conversion produces and what synchronization,
the sliding window and the encoder consume, so none of those needs to know
about ROS messages.
"""

from dataclasses import dataclass, field
from typing import Any

import numpy as np


def _empty(shape: Any, dtype: Any = np.float32) -> Any:
    return np.zeros(shape, dtype=dtype)


@dataclass
class Skeletons:
    """
    All persons of one frame.

    ``keypoints`` is ``[M, V, 2]`` pixels, ``scores`` ``[M, V]``; a joint a
    person's message did not contain has score 0 and coordinates 0.
    ``persons`` holds the ``person`` field value of each row (track ids).
    """

    stamp: float
    keypoints: np.ndarray = field(default_factory=lambda: _empty((0, 17, 2)))
    scores: np.ndarray = field(default_factory=lambda: _empty((0, 17)))
    persons: np.ndarray = field(default_factory=lambda: _empty((0,), np.int64))
    received: float = 0.0  # wall time (time.monotonic()) the message arrived

    @property
    def num_persons(self) -> int:
        """Return the number of person rows."""
        return int(self.keypoints.shape[0])


@dataclass
class Objects:
    """All object instances of one frame: centers ``[N, 2]``, scores, class ids."""

    stamp: float
    xy: np.ndarray = field(default_factory=lambda: _empty((0, 2)))
    scores: np.ndarray = field(default_factory=lambda: _empty((0,)))
    class_ids: np.ndarray = field(default_factory=lambda: _empty((0,), np.int64))
    received: float = 0.0

    @property
    def num_objects(self) -> int:
        """Return the number of instances."""
        return int(self.xy.shape[0])


@dataclass
class Frame:
    """
    A skeleton frame paired with the objects synchronization gave it.

    ``objects`` is None when no object message was within reach: the frame
    then contributes skeleton channels only.
    """

    skeletons: Skeletons
    objects: 'Objects | None' = None

    @property
    def stamp(self) -> Any:
        """Return the capture time of the skeleton frame, seconds."""
        return self.skeletons.stamp
