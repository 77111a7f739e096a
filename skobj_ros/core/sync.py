"""
Pairing of skeleton frames with the object message nearest in time.

Skeletons and objects come from different detectors at different rates and
latencies, so exact-stamp matching would pair almost nothing.  Object
messages are kept in a short stamp-sorted buffer and each skeleton frame of a
window takes the nearest one within ``slop``; a frame with none in reach gets
``objects=None`` and contributes skeleton channels only.  Pairing runs once
per inference over the whole window, vectorized, rather than per message.
"""

import bisect
from typing import Any, List, Optional

import numpy as np

from skobj_ros.messages.frames import Frame

#: Float stamps carry rounding from sec + nanosec * 1e-9 (about 0.2 us at
#: epoch-scale stamps); this much is forgiven at the slop boundary so that a
#: distance of exactly ``slop`` in nanoseconds still counts as inside.
_SLOP_TOLERANCE = 1e-6


class Synchronizer:
    """
    Bounded, stamp-sorted buffer of object messages with nearest-stamp lookup.

    Ties (a skeleton frame exactly halfway between two object messages) go to
    the earlier stamp: it is the one that was already available when the
    frame was captured.  An object message with exactly the stamp of a
    buffered one replaces it (a re-publication carries the newer data).
    """

    def __init__(self, slop: float = 0.05, buffer_sec: float = 10.0, max_messages: int = 2048,
                 reset_backwards_sec: float = 1.0) -> None:
        if slop < 0 or buffer_sec <= 0 or max_messages < 1 or reset_backwards_sec < 0:
            raise ValueError('need slop >= 0, buffer_sec > 0, max_messages >= 1, '
                             'reset_backwards_sec >= 0')
        self.slop = float(slop)
        self.buffer_sec = float(buffer_sec)
        self.max_messages = int(max_messages)
        self.reset_backwards_sec = float(reset_backwards_sec)
        self.clear()

    def clear(self) -> None:
        """Forget every buffered message and the arrival bookkeeping."""
        self._stamps: List[float] = []
        self._objects: List[Any] = []
        self._array: Optional[np.ndarray] = None
        #: Stamp and arrival time of the most recently added message (None before any).
        self.last_stamp: Optional[float] = None
        self.last_received = None

    def __len__(self) -> Any:
        return len(self._stamps)

    @property
    def newest_stamp(self) -> Any:
        """Largest buffered stamp, or None when the buffer is empty."""
        return self._stamps[-1] if self._stamps else None

    def add_objects(self, objects: Any) -> Any:
        """
        Buffer one object message; return True when it reset the buffer.

        A stamp more than ``reset_backwards_sec`` older than the newest means
        the source restarted (bag loop, clock reset): the old messages belong
        to another timeline, so they are dropped.  Smaller reorderings are
        inserted in stamp order.
        """
        stamp = float(objects.stamp)
        reset = bool(self._stamps) and stamp < self._stamps[-1] - self.reset_backwards_sec
        if reset:
            self._stamps.clear()
            self._objects.clear()
        self.last_stamp = stamp
        self.last_received = objects.received
        i = bisect.bisect_left(self._stamps, stamp)
        if i < len(self._stamps) and self._stamps[i] == stamp:
            self._objects[i] = objects
        else:
            self._stamps.insert(i, stamp)
            self._objects.insert(i, objects)
        cut = bisect.bisect_left(self._stamps, self._stamps[-1] - self.buffer_sec)
        cut = max(cut, len(self._stamps) - self.max_messages)
        if cut > 0:
            del self._stamps[:cut]
            del self._objects[:cut]
        self._array = None
        return reset

    def pair(self, skeletons_list: Any, until: Optional[float] = None) -> List[Any]:
        """
        Return one Frame per skeleton frame, with the nearest objects within slop or None.

        With ``until`` only object messages stamped at or before it are
        candidates, so a window cut at a clock tick pairs the same way however
        far delivery ran ahead of the clock (online replay = offline).
        """
        if not skeletons_list:
            return []
        if self._array is None:
            self._array = np.asarray(self._stamps, dtype=np.float64)
        stamps = self._array
        if until is not None:
            stamps = stamps[:np.searchsorted(stamps, until + 1e-9, side='right')]
        if not stamps.size:
            return [Frame(s, None) for s in skeletons_list]
        t = np.fromiter((s.stamp for s in skeletons_list), dtype=np.float64,
                        count=len(skeletons_list))
        right = np.searchsorted(stamps, t, side='left')
        left = np.maximum(right - 1, 0)
        right = np.minimum(right, stamps.size - 1)
        d_left = np.abs(t - stamps[left])
        d_right = np.abs(stamps[right] - t)
        pick = np.where(d_right < d_left, right, left)
        ok = np.minimum(d_left, d_right) <= self.slop + _SLOP_TOLERANCE
        objects = self._objects
        return [Frame(s, objects[i] if good else None)
                for s, i, good in zip(skeletons_list, pick.tolist(), ok.tolist())]
