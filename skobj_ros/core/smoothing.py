"""
Smoothed labels: what a cobot acts on should not flicker from one window to the next.

As in MMAction2's webcam demo, the decision is the mean of the class
probabilities of the last ``k`` windows, optionally thresholded: when the
smoothed top-1 probability is below ``min_score`` the decision is
``unknown_label``. The history restarts whenever the windows stop being one
stream -- the sliding window was reset (stamps went back, or an input gap
longer than the window emptied it: the owner calls :meth:`LabelSmoother.reset`),
or a window ends at or before the previous one -- so a label never carries
over a gap or a bag loop. Ticks skipped while the node was busy are no gap
in the input and do not restart it; ``max_gap_sec`` (off by default) would
also restart it when two windows end further apart than that.

No ROS here: the recognizer core owns one :class:`LabelSmoother`, so the
node and ``infer-bag`` apply it identically (online and offline agree).
"""

from collections import deque
from dataclasses import dataclass
import threading

import numpy as np


@dataclass(frozen=True)
class SmoothedDecision:
    """The smoothed decision for one window."""

    label: str            # class name, or the unknown label below ``min_score``
    label_index: int      # argmax of the mean probabilities (also when ``label`` is unknown)
    score: float          # the mean probability of that class
    windows: int          # windows averaged (fewer than k right after a reset)


def check_settings(windows, min_score, unknown_label):
    """Return None if the settings are usable, else a one-line reason naming the field."""
    if isinstance(windows, bool) or not isinstance(windows, (int, np.integer)) or windows < 1:
        return f'smoothing_windows={windows!r}: must be an integer >= 1 (1 = no smoothing)'
    if not 0.0 <= float(min_score) <= 1.0:
        return f'min_score={min_score!r}: must be in [0, 1] (0 = no threshold)'
    if not isinstance(unknown_label, str) or not unknown_label.strip():
        return f'unknown_label={unknown_label!r}: must be a non-empty string'
    return None


class LabelSmoother:
    """
    Running mean of the last ``windows`` probability vectors of one stream.

    ``update`` and ``reset`` may be called from different threads (the node
    resets from its message callbacks while its inference thread updates);
    each holds the lock for a few microseconds.
    """

    def __init__(self, class_names, windows=1, min_score=0.0, unknown_label='unknown',
                 max_gap_sec=None):
        self.class_names = tuple(class_names)
        self._lock = threading.Lock()
        self._history = deque()
        self._last_stamp = None
        self.max_gap_sec = None
        self.configure(windows=windows, min_score=min_score, unknown_label=unknown_label,
                       max_gap_sec=max_gap_sec)

    def configure(self, windows=None, min_score=None, unknown_label=None, max_gap_sec=None):
        """
        Change settings (None = keep); raise ValueError and keep the old ones if bad.

        ``max_gap_sec`` 0 turns the gap check off.
        """
        new = (self.windows if windows is None else windows,
               self.min_score if min_score is None else min_score,
               self.unknown_label if unknown_label is None else unknown_label)
        why = check_settings(*new)
        gap = self.max_gap_sec if max_gap_sec is None else (float(max_gap_sec) or None)
        if why is None and gap is not None and not gap > 0:
            why = f'max_gap_sec={max_gap_sec!r}: must be > 0 (or 0 = off)'
        if why:
            raise ValueError(why)
        with self._lock:
            self.windows, self.min_score, self.unknown_label = int(new[0]), float(new[1]), new[2]
            self.max_gap_sec = gap
            while len(self._history) > self.windows:  # a smaller k applies at once
                self._history.popleft()

    def reset(self):
        """Forget the history: the next window starts a new stream."""
        with self._lock:
            self._history.clear()
            self._last_stamp = None

    def update(self, probs, stamp):
        """
        Add one window's probabilities (ending at ``stamp``, s); return its SmoothedDecision.

        A window that does not follow the previous one (stamp not later, or
        later by more than ``max_gap_sec`` when set) restarts the history first.
        """
        probs = np.asarray(probs, np.float64).ravel()
        if probs.size != len(self.class_names):
            raise ValueError(f'probabilities have {probs.size} entries, the model '
                             f'{len(self.class_names)} classes')
        stamp = float(stamp)
        with self._lock:
            last = self._last_stamp
            if last is not None and (stamp <= last or (
                    self.max_gap_sec is not None and stamp > last + self.max_gap_sec + 1e-9)):
                self._history.clear()
            self._history.append(probs)
            while len(self._history) > self.windows:
                self._history.popleft()
            self._last_stamp = stamp
            mean = np.mean(self._history, axis=0)
            count = len(self._history)
            threshold = self.min_score
            unknown = self.unknown_label
        best = int(np.argmax(mean))
        score = float(mean[best])
        label = self.class_names[best] if score >= threshold else unknown
        return SmoothedDecision(label=label, label_index=best, score=score, windows=count)
