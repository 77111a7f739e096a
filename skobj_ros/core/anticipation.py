"""
What comes next: the action after the current one, and in how many seconds the current one ends.

A cobot that hands over parts must know the next step early enough to fetch
its part. The recognizer already knows the station's script (the task
model: :mod:`skobj_ros.core.task_model`), its belief over the action going
on (the task filter: :mod:`skobj_ros.core.smoothing`) and when the published
action began (``action_started``); this module turns them into
``action_result``'s ``next_actions``, ``next_in_s`` and ``next_source``:

* ``next_actions``: the filter's belief over the current action carried
  one step along the script (``belief @ next_action``): while the belief is
  sure of the published action, its scripted successors; where part of it
  already sits on an action the label has not switched to yet (the first
  half second of a new action), that action's successors weigh in. The
  published action itself is left out and the rest renormalized; only
  actions the script names as successors (a share of at least
  :data:`MIN_SCRIPTED` of the belief's scripted next step) are listed, at
  most :data:`TOP` of them, best first -- so a pause (``NA``) is offered only
  where the recordings had one. Where the script names fewer, the list goes
  on with the action after next (where the published label is late, that
  one is next), ranked by the script's second step.
* ``next_in_s``: how long the published action still lasts after the time
  since ``action_started``: the median of the rest of a segment of that
  class which has lasted that long (:meth:`TaskModel.remaining_s`), >= 0 and
  falling as the action goes on, on the worker's clock: the script's
  lengths stretched by ``pace``;
* ``pace``: how long this worker's actions take against the script's
  (:class:`Pace`: 1 = as the recordings the task model was fit on, 1.2 =
  20 % slower), measured on the actions this stream has finished;
* ``next_source``: ``task_model``; ``none`` with the script-free model
  (no task model file: any action may follow any), which gives no guess
  (``next_actions`` empty, ``next_in_s`` and ``pace`` None) rather than an
  even one.

The choices between the variants were measured on the validation scenes
(docs/anticipation.md). No ROS, no torch: the recognizer core calls
:func:`anticipate` once per window, so the node and ``infer-bag`` agree.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Any, Deque, Optional, Tuple

import numpy as np
from skobj_ros.core.task_model import TaskModel

#: How many next actions ``action_result`` lists.
TOP = 3
#: An action is listed as next only with at least this share of the scripted next step.
MIN_SCRIPTED = 0.01
#: ``next_source`` values: from the station's task model, or none (a script-free model).
SOURCES = ('task_model', 'none')
#: The pace counts in full after about this many finished actions (fewer: shrunk toward 1).
PACE_PRIOR_ACTIONS = 5
#: A published action shorter than this (s) is a flicker, not a measure of the worker's pace.
PACE_MIN_ACTION_S = 0.5
#: The pace is measured on the last this many finished actions (a worker's pace drifts).
PACE_HISTORY = 20
#: The pace stays within these factors of the script's.
PACE_BOUNDS = (0.5, 2.0)


@dataclass(frozen=True)
class Anticipation:
    """What comes after the current action, and when."""

    next_actions: tuple  # ((label, probability), ...) best first, never the current action
    next_in_s: Optional[float] = None  # seconds until the current action ends (None: no script)
    source: str = 'none'
    pace: Optional[float] = None  # the worker's pace the countdown ran on (None: no script)

    def as_result(self) -> dict:
        """Return the ``action_result`` keys: ``next_*`` and ``pace``."""
        return {'next_actions': [{'label': label, 'probability': p}
                                 for label, p in self.next_actions],
                'next_in_s': None if self.next_in_s is None else round(self.next_in_s, 3),
                'next_source': self.source,
                'pace': None if self.pace is None else round(self.pace, 3)}


#: What a window says without a script.
NONE = Anticipation(next_actions=(), next_in_s=None, source='none')


def _share(dist: Any, current: Any) -> Any:
    """Return ``dist`` with ``current`` set to 0, renormalized (all zeros stay zeros)."""
    dist = np.array(dist, np.float64)
    dist[current] = 0.0
    total = dist.sum()
    return dist / total if total > 0 else dist


def next_probabilities(task: TaskModel, belief: np.ndarray, current: int) -> tuple:
    """
    Return ``(p, scripted, after)`` over the classes, each 0 at ``current`` and summing to 1.

    ``p``: the probability that each class is the next action (the belief
    carried one step along ``task.next_action()``); ``scripted``: the part of
    that step the script itself names (``transitions``, without the
    deviation's even share); ``after``: the script's step after that one
    (the action after next).
    """
    belief = np.asarray(belief, np.float64)
    rows = np.asarray(task.transitions, np.float64)
    scripted = _share(belief @ rows, current)
    return (_share(belief @ task.next_action(), current), scripted,
            _share(scripted @ rows, current))


def anticipate(task: TaskModel, belief: np.ndarray, current: int, elapsed_s: float,
               top: int = TOP, pace: float = 1.0) -> Anticipation:
    """
    Return the :class:`Anticipation` of one window.

    ``belief`` is the decision's distribution over the classes (the task
    filter's belief; the mean probabilities in the other smoothing modes),
    ``current`` the published action's class index, ``elapsed_s`` the
    seconds since ``action_started`` and ``pace`` the worker's
    (:class:`Pace`): the script's lengths are stretched by it.
    """
    if not task.scripted:
        return NONE
    p, scripted, after = next_probabilities(task, belief, current)
    listed = [j for j in np.argsort(-p, kind='stable') if scripted[j] >= MIN_SCRIPTED][:top]
    listed += [j for j in np.argsort(-after, kind='stable')
               if after[j] >= MIN_SCRIPTED and j not in listed][:top - len(listed)]
    return Anticipation(
        next_actions=tuple((task.class_names[j], float(p[j])) for j in listed),
        next_in_s=pace * task.remaining_s(current, elapsed_s / pace), source='task_model',
        pace=pace)


class Pace:
    """
    The worker's pace on one stream: how long their actions take against the script's.

    A worker slower than the recordings the task model was fit on is slower
    at every step, so each action the stream finishes says something about
    the next: its length (from its ``action_started`` to the next published
    action's) over the script's median length of that class is one measure.
    The pace is the geometric mean of the last :data:`PACE_HISTORY` of them,
    shrunk toward 1 while few are in (the mean log times ``n / (n +``
    :data:`PACE_PRIOR_ACTIONS` ``)``) and kept within :data:`PACE_BOUNDS`.
    Flickers (published for less than :data:`PACE_MIN_ACTION_S`) and the
    unknown label measure nothing. It restarts with the smoother's history
    (:attr:`SmoothedDecision.stream <skobj_ros.core.smoothing.SmoothedDecision>`):
    a reset, a gap, a bag loop. Chosen on the validation scenes
    (docs/anticipation.md). One per recognizer; not thread-safe (the
    recognizer calls it from its inference thread only).
    """

    def __init__(self) -> None:
        self._logs: Deque[float] = deque(maxlen=PACE_HISTORY)
        self._stream: Optional[int] = None
        # the published action going on: (label, class index, action_started)
        self._current: Optional[Tuple[str, int, Optional[float]]] = None

    @property
    def factor(self) -> float:
        """Return the pace: 1 = the script's, 1.2 = 20 % slower."""
        n = len(self._logs)
        if not n:
            return 1.0
        shrunk = math.exp(n / (n + PACE_PRIOR_ACTIONS) * (sum(self._logs) / n))
        return min(max(shrunk, PACE_BOUNDS[0]), PACE_BOUNDS[1])

    def update(self, task: TaskModel, decision: Any) -> float:
        """Take one window's smoothed decision; return the pace for its countdown."""
        if decision.stream != self._stream:
            self._stream, self._current = decision.stream, None
            self._logs.clear()
        current = self._current
        if current is not None and decision.label == current[0]:
            return self.factor
        if current is not None and task.scripted:
            label, index, started = current
            length = None if started is None or decision.started is None else (
                decision.started - started)
            typical = task.remaining_s(index, 0.0)  # the median length of the class
            if (label == task.class_names[index] and length is not None
                    and length >= PACE_MIN_ACTION_S and typical > 0):
                self._logs.append(math.log(length / typical))
        self._current = (decision.label, decision.label_index, decision.started)
        return self.factor


def baselines(task: TaskModel) -> dict:
    """
    Return the anticipation scores' baselines of ``task`` (keywords of the metrics' counts).

    ``successors``: per class, its scripted next actions, best first (the
    task model's guess from a perfect recognizer of the current action);
    ``frequent``: the classes by how often they come next over the whole
    script; ``durations``: the mean duration per class (the duration prior).
    All None for a script-free model, which has no baseline to offer.
    """
    if not task.scripted:
        return {'successors': None, 'frequent': None, 'durations': None}
    names = task.class_names
    return {'successors': {names[i]: [names[j] for j, _ in task.successors(i)][:TOP]
                           for i in range(len(names))},
            'frequent': [names[j] for j in np.argsort(-task.successor_frequency(),
                                                      kind='stable')],
            'durations': dict(zip(names, map(float, task.mean_duration_s)))}
