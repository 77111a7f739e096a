"""
Smoothed labels: what a cobot acts on should not flicker from one window to the next.

Three rules (``smoothing_mode``), the first two over the last ``k`` windows:

* ``mean``: as in MMAction2's webcam demo, the decision is the argmax of the
  mean of their class probabilities -- every change waits for the new class
  to outweigh the old one in the mean (about k/2 windows);
* ``agree``: change-aware -- the decision holds while the windows do not
  agree on a new class, and switches as soon as the newest ``k`` windows'
  own labels all name the same new class (k = 1 is the raw label).  A one-window
  flicker never goes out, a real change costs k - 1 strides.  With
  ``switch_score`` below 1 it also switches at once when the newest window
  alone names a new class with at least that probability: a confident
  window is believed without waiting, an unsure one needs the others to agree
  (the measured best of both: ``docs/streaming.md``);
* ``task``: a causal forward filter through the station's task model
  (:mod:`skobj_ros.core.task_model`: which action follows which, how long
  each lasts). Each window's probabilities, raised to ``evidence_weight``
  (overlapping windows are not independent observations), update a belief
  over the classes that the model's transitions carry from one window to
  the next; the decision is the belief's argmax, kept until another class's
  belief is ``switch_ratio`` times the decided one's (a belief that wavers
  between two classes at a boundary does not flicker) and ``switch_margin``
  times every other class's (while the belief is split between two new
  candidates -- after "tighten leg": "pick up leg" or the pause before it --
  the decision waits for one of them instead of naming the wrong one and
  switching again a window later). An action the script
  expects next is believed on little evidence, one it does not needs more,
  and the belief never has to wait for k windows. ``smoothing_windows`` is
  not used.

The published score is the decision's mean probability over those windows
(``task``: its belief); when it is below ``min_score`` the decision is
``unknown_label``.

``action_started`` (:attr:`SmoothedDecision.started`) estimates when the
current decision's action began, from the window history: the end stamp of
the earliest window of the unbroken run of windows whose own label is the
new decision, counted back from the window where the decision changed (the
first window of the stream when it never changed).

The history restarts whenever the windows stop being one stream -- the
sliding window was reset (stamps went back, or an input gap longer than the
window emptied it: the owner calls :meth:`LabelSmoother.reset`),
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
from typing import Any, Deque, Dict, Optional, Sequence, Tuple

import numpy as np
from skobj_ros.core.task_model import uniform


@dataclass(frozen=True)
class SmoothedDecision:
    """The smoothed decision for one window."""

    label: str            # class name, or the unknown label below ``min_score``
    label_index: int      # argmax of the mean probabilities (also when ``label`` is unknown)
    score: float          # the mean probability of that class
    windows: int          # windows used: the last k (fewer after a reset); task: since the reset
    started: Optional[float] = None  # estimated stamp at which the decided action began
    # the distribution decided on: task: the belief, else the mean
    belief: Optional[np.ndarray] = None
    stream: int = 0  # how many times the history restarted before this window (a new stream)


#: Decision rules over the last k windows (see the module docstring).
MODES = ('mean', 'agree', 'task')
#: Floor on a window's probabilities in ``task`` mode: no class is ever ruled out.
_TASK_FLOOR = 1e-4
#: Windows of label history kept to date an action's start (older runs are cut there).
_RUN_HISTORY = 256


#: The smoother's settings under their parameter names (RecognizerConfig, the node's table):
#: parameter name -> LabelSmoother / check_settings keyword. A new setting is added here once.
SETTING_NAMES = {'smoothing_windows': 'windows', 'min_score': 'min_score',
                 'unknown_label': 'unknown_label', 'smoothing_mode': 'mode',
                 'switch_score': 'switch_score', 'evidence_weight': 'evidence_weight',
                 'switch_ratio': 'switch_ratio', 'switch_margin': 'switch_margin'}


def keywords(values: Any) -> Dict[str, Any]:
    """Return LabelSmoother / check_settings keywords for parameter-named ``values``."""
    return {SETTING_NAMES[name]: value for name, value in values.items()}


def settings_of(config: Any) -> Any:
    """Return the smoother keywords of a config object (RecognizerConfig)."""
    return keywords({name: getattr(config, name) for name in SETTING_NAMES})


def check_settings(windows: Any, min_score: float, unknown_label: str, mode: str = 'mean',
                   switch_score: float = 1.0, evidence_weight: float = 1.0,
                   switch_ratio: float = 1.0, switch_margin: float = 1.0) -> Optional[str]:
    """Return None if the settings are usable, else a one-line reason naming the field."""
    if isinstance(windows, bool) or not isinstance(windows, (int, np.integer)) or windows < 1:
        return f'smoothing_windows={windows!r}: must be an integer >= 1 (1 = no smoothing)'
    if mode not in MODES:
        return f'smoothing_mode={mode!r}: must be one of {", ".join(MODES)}'
    if not 0.0 <= float(switch_score) <= 1.0:
        return f'switch_score={switch_score!r}: must be in [0, 1] (1 = off)'
    if not 0.0 < float(evidence_weight) <= 100.0:
        return f'evidence_weight={evidence_weight!r}: must be in (0, 100]'
    if not 1.0 <= float(switch_ratio) <= 100.0:
        return f"switch_ratio={switch_ratio!r}: must be in [1, 100] (1 = the belief's argmax)"
    if not 1.0 <= float(switch_margin) <= 100.0:
        return f'switch_margin={switch_margin!r}: must be in [1, 100] (1 = off)'
    if not 0.0 <= float(min_score) <= 1.0:
        return f'min_score={min_score!r}: must be in [0, 1] (0 = no threshold)'
    if not isinstance(unknown_label, str) or not unknown_label.strip():
        return f'unknown_label={unknown_label!r}: must be a non-empty string'
    return None


class LabelSmoother:
    """
    The decision over one stream's window probabilities, by ``mode`` (module docstring).

    ``update`` and ``reset`` may be called from different threads (the node
    resets from its message callbacks while its inference thread updates);
    each holds the lock for a few microseconds.
    """

    def __init__(self, class_names: Sequence[str], windows: int = 1, min_score: float = 0.0,
                 unknown_label: str = 'unknown', max_gap_sec: Optional[float] = None,
                 mode: str = 'mean', switch_score: float = 1.0, evidence_weight: float = 1.0,
                 task: Any = None, switch_ratio: float = 1.0, switch_margin: float = 1.0) -> None:
        self.class_names = tuple(class_names)
        if task is not None:
            task.check_classes(self.class_names)
        self.task = task or uniform(self.class_names)  # the task mode's TaskModel
        self._lock = threading.Lock()
        self._history: Deque[Any] = deque()
        # (stamp, own argmax) of recent windows
        self._raw: Deque[Tuple[float, int]] = deque(maxlen=_RUN_HISTORY)
        self._held: Optional[int] = None  # the decided class index
        self._label: Optional[str] = None  # the decided label (a class name or the unknown label)
        self._started: Optional[float] = None
        self._last_stamp: Optional[float] = None
        self._belief: Optional[np.ndarray] = None  # task mode: the filtered class probabilities
        self._count = 0  # windows since the last restart
        self._streams = 0  # restarts so far (what follows the decisions learns of one here)
        self.windows = 1
        self.min_score = 0.0
        self.unknown_label = 'unknown'
        self.max_gap_sec: Optional[float] = None
        self.mode = 'mean'
        self.switch_score = 1.0
        self.evidence_weight = 1.0
        self.switch_ratio = self.switch_margin = 1.0
        self.configure(windows=windows, min_score=min_score, unknown_label=unknown_label,
                       max_gap_sec=max_gap_sec, mode=mode, switch_score=switch_score,
                       evidence_weight=evidence_weight, switch_ratio=switch_ratio,
                       switch_margin=switch_margin)

    def configure(self, windows: Any = None, min_score: Optional[float] = None,
                  unknown_label: Optional[str] = None, max_gap_sec: Optional[float] = None,
                  mode: Optional[str] = None, switch_score: Optional[float] = None,
                  evidence_weight: Optional[float] = None, switch_ratio: Optional[float] = None,
                  switch_margin: Optional[float] = None) -> None:
        """
        Change settings (None = keep); raise ValueError and keep the old ones if bad.

        ``max_gap_sec`` 0 turns the gap check off.
        """
        new = (self.windows if windows is None else windows,
               self.min_score if min_score is None else min_score,
               self.unknown_label if unknown_label is None else unknown_label,
               self.mode if mode is None else mode,
               self.switch_score if switch_score is None else switch_score,
               self.evidence_weight if evidence_weight is None else evidence_weight,
               self.switch_ratio if switch_ratio is None else switch_ratio,
               self.switch_margin if switch_margin is None else switch_margin)
        why = check_settings(*new)
        gap = self.max_gap_sec if max_gap_sec is None else (float(max_gap_sec) or None)
        if why is None and gap is not None and not gap > 0:
            why = f'max_gap_sec={max_gap_sec!r}: must be > 0 (or 0 = off)'
        if why:
            raise ValueError(why)
        with self._lock:
            self.windows, self.min_score, self.unknown_label = int(new[0]), float(new[1]), new[2]
            if new[3] != self.mode:
                self._belief = self._held = None  # a mode change starts the rule afresh
            self.mode, self.switch_score = new[3], float(new[4])
            self.evidence_weight, self.switch_ratio = float(new[5]), float(new[6])
            self.switch_margin = float(new[7])
            self.max_gap_sec = gap
            while len(self._history) > self.windows:  # a smaller k applies at once
                self._history.popleft()

    def reset(self) -> None:
        """Forget the history: the next window starts a new stream."""
        with self._lock:
            self._forget()

    def _forget(self) -> None:
        self._history.clear()
        self._raw.clear()
        self._held = self._label = self._started = None
        self._last_stamp = self._belief = None
        self._count = 0
        self._streams += 1

    def update(self, probs: np.ndarray, stamp: float) -> Any:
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
                self._forget()
            self._history.append(probs)
            while len(self._history) > self.windows:
                self._history.popleft()
            self._raw.append((stamp, int(np.argmax(probs))))
            dt = None if last is None or self._belief is None else stamp - last
            self._last_stamp = stamp
            self._count += 1
            mean = np.mean(self._history, axis=0)
            count = len(self._history)
            if self.mode == 'task':
                belief = np.maximum(probs, _TASK_FLOOR) ** self.evidence_weight
                if dt is not None:
                    belief *= self._belief @ self.task.step(dt)
                self._belief = belief / belief.sum()
                self._held = self._task_decision(self._belief)
                best, count = self._held, self._count
                mean = self._belief
            elif self.mode == 'agree':
                own = {c for _, c in list(self._raw)[-count:]}
                newest = int(np.argmax(probs))
                if self._held is None or (len(own) == 1 and self._held not in own):
                    self._held = own.pop() if len(own) == 1 else int(np.argmax(mean))
                elif (newest != self._held and self.switch_score < 1.0
                      and probs[newest] >= self.switch_score):
                    self._held = newest  # a confident window is believed at once
                best = self._held
            elif self.mode == 'mean':
                best = int(np.argmax(mean))
            score = float(mean[best])
            label = self.class_names[best] if score >= self.min_score else self.unknown_label
            if label != self._label:
                self._label, self._started = label, self._run_start(best, stamp)
            started, stream = self._started, self._streams
        return SmoothedDecision(label=label, label_index=best, score=score, windows=count,
                                started=started, belief=np.array(mean), stream=stream)

    def _task_decision(self, belief: np.ndarray) -> Any:
        """Return the class the task decision holds: the argmax once it clears both ratios."""
        top, held = int(np.argmax(belief)), self._held
        if held is None:
            return top
        if top == held or belief[top] < self.switch_ratio * belief[held]:
            return held
        others = np.delete(belief, [top, held])
        clear = others.size == 0 or belief[top] >= self.switch_margin * others.max()
        return top if clear else held

    def _run_start(self, index: int, stamp: float) -> Any:
        """Return the end stamp of the earliest window of the run naming ``index`` up to now."""
        start = stamp
        for s, c in reversed(self._raw):
            if c != index:
                break
            start = s
        return start
