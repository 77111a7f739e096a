"""
The task model: which action follows which at this station, and how long each lasts.

A station's assembly has a script (IKEA ASM's LACK table: flip the top,
then per leg pick up, align, spin, tighten...). The ``task`` smoothing mode
(:mod:`skobj_ros.core.smoothing`) filters the windows' probabilities
through it -- a causal hidden-Markov forward filter, as online action
detection does with a grammar -- so a new action that the script expects
next is believed on less evidence than one it does not, and a one-window
flicker to an unlikely class is discounted.

The model is fit from labelled recordings (``fit-task-model``: bags with a
label topic or a segments CSV, or the synthetic program) and stored as a
small JSON file beside the checkpoint (``NAME.task.json``), so it belongs to
the station, not to the network: the same classifier at another station
gets another file. Its fields:

* ``class_names``: the model's classes, in order (checked against the checkpoint);
* ``mean_duration_s``: per class, the mean length of its segments (each
  action leaves with a constant hazard, so the stay probability over ``dt``
  seconds is ``exp(-dt / mean_duration)``);
* ``transitions``: row i = the probabilities of the next action after class i
  (zero diagonal), counted from consecutive segments;
* ``deviation``: the share of every row spread evenly over all other
  classes, so an action the script does not expect next can still be
  recognized (0 = the script is law, 1 = any action may follow any);
* ``duration_quantiles_s`` (optional; ``fit`` writes it): per class, the
  0, 5, ..., 100 % quantiles of its segments' lengths, from which
  :meth:`TaskModel.remaining_s` tells how long an action that has gone on for
  some seconds still lasts (:mod:`skobj_ros.core.anticipation`). A file
  without it (written before it existed) reads as before and estimates the
  rest from the mean duration alone.

Without a file the filter uses :func:`uniform` (any order, 3 s per action),
which is :attr:`~TaskModel.scripted` False: it says nothing about what comes
next. No ROS, no torch.
"""

from dataclasses import dataclass
import json
from pathlib import Path
from typing import Any, ClassVar, Dict, List, Optional, Sequence, Tuple

import numpy as np
from skobj_ros.networks.checkfile import beside  # stdlib only: no torch

SCHEMA = 'skobj_ros/task_model/1'
SUFFIX = '.task.json'
#: Mean action length assumed by the uniform model and for classes a fit never saw, s.
DEFAULT_DURATION_S = 3.0
#: deviation written by ``fit-task-model`` unless told (measured: docs/streaming.md).
DEFAULT_DEVIATION = 0.1
#: Quantile levels of ``duration_quantiles_s``: 0, 5, ..., 100 %.
QUANTILE_LEVELS = tuple(np.linspace(0.0, 1.0, 21).round(4))
#: Step of the grid on which :meth:`TaskModel.remaining_s` is tabulated, s.
_REMAINING_STEP_S = 0.02


class TaskModelError(ValueError):
    """A task model that cannot be used; ``str(e)`` is one line naming the file and field."""


@dataclass(frozen=True)
class TaskModel:
    """Next-action probabilities and mean durations of one station's actions."""

    class_names: tuple
    mean_duration_s: tuple
    transitions: tuple  # rows of next-action probabilities, zero diagonal, each summing to 1
    deviation: float = DEFAULT_DEVIATION
    source: str = ''
    duration_quantiles_s: Optional[tuple] = None  # per class, the lengths at QUANTILE_LEVELS
    # Caches __post_init__ sets (not fields: no part of equality, repr or the file).
    _cache: ClassVar[Dict[Any, Any]]
    _remaining: ClassVar[Dict[int, Any]]

    def __post_init__(self) -> None:
        n = len(self.class_names)
        if n < 2:
            raise TaskModelError(f'class_names: a task model needs at least 2 classes, got {n}')
        durations = np.asarray(self.mean_duration_s, np.float64)
        if durations.shape != (n,) or not np.all(np.isfinite(durations)) or np.any(
                durations <= 0):
            raise TaskModelError(f'mean_duration_s={list(self.mean_duration_s)!r}: must be {n} '
                                 'positive seconds, one per class')
        rows = np.asarray(self.transitions, np.float64)
        if rows.shape != (n, n) or not np.all(np.isfinite(rows)) or np.any(rows < 0):
            raise TaskModelError(f'transitions: must be {n} rows of {n} non-negative numbers')
        if np.any(np.diag(rows) > 1e-9) or not np.allclose(rows.sum(1), 1.0, atol=1e-4):
            raise TaskModelError('transitions: each row must sum to 1 with a zero diagonal '
                                 '(the next action is another one)')
        # a file holds rounded numbers: the rows the filter uses sum to 1 exactly
        rows = rows / rows.sum(1, keepdims=True)
        object.__setattr__(self, 'transitions', tuple(map(tuple, rows)))
        if not 0.0 <= float(self.deviation) <= 1.0:
            raise TaskModelError(f'deviation={self.deviation!r}: must be in [0, 1]')
        if self.duration_quantiles_s is not None:
            q = np.asarray(self.duration_quantiles_s, np.float64)
            if (q.shape != (n, len(QUANTILE_LEVELS)) or not np.all(np.isfinite(q))
                    or np.any(q <= 0) or np.any(np.diff(q, axis=1) < 0)):
                raise TaskModelError(
                    f'duration_quantiles_s: must be {n} rows of {len(QUANTILE_LEVELS)} '
                    'non-decreasing positive seconds (the 0, 5, ..., 100 % quantiles)')
            object.__setattr__(self, 'duration_quantiles_s', tuple(map(tuple, q)))
        object.__setattr__(self, '_cache', {})
        object.__setattr__(self, '_remaining', {})

    @property
    def scripted(self) -> bool:
        """Return whether the model knows a script (False: any action may follow any evenly)."""
        return float(self.deviation) < 1.0

    def successors(self, index: int) -> list:
        """
        Return the scripted next actions of class ``index``: ``[(class, probability)]``, best 1st.

        Probabilities are :meth:`next_action`'s (the deviation included); a class
        that follows only by the deviation's even share is not listed, so an
        action the script never saw next (a pause where none was recorded) is
        never offered as what comes next. Ties keep the class order.
        """
        row = self.next_action()[index]
        scripted = np.asarray(self.transitions[index]) > 0
        order = np.argsort(-row, kind='stable')
        return [(int(j), float(row[j])) for j in order if scripted[j] and j != index]

    def successor_frequency(self) -> np.ndarray:
        """
        Return how often each class comes next over a long run of the script (sums to 1).

        The long-run share of each class among the segments of a chain that
        follows ``transitions`` from every start alike (the mean over the
        first 256 steps, which also settles for a cyclic script).
        """
        rows = np.asarray(self.transitions, np.float64)
        share = np.full(len(self.class_names), 1.0 / len(self.class_names))
        total = np.zeros_like(share)
        for _ in range(256):
            share = share @ rows
            total += share
        return total / total.sum()

    def remaining_s(self, index: int, elapsed_s: float) -> float:
        """
        Return how many seconds class ``index``'s action still lasts after ``elapsed_s``.

        The median of what is left of a segment of that class which has
        already lasted ``elapsed_s`` (the median minimizes the absolute error),
        from ``duration_quantiles_s``; made non-increasing in ``elapsed_s``
        (a countdown never goes up) and 0 once the longest recorded segment
        is passed. Without quantiles: the mean duration less ``elapsed_s``,
        floored at 0.
        """
        elapsed = max(0.0, float(elapsed_s))
        if self.duration_quantiles_s is None:
            return max(0.0, float(self.mean_duration_s[index]) - elapsed)
        grid, left = self._remaining.get(index) or self._remaining_table(index)
        return float(np.interp(elapsed, grid, left, right=0.0))

    def _remaining_table(self, index: int) -> Tuple[Any, Any]:
        assert self.duration_quantiles_s is not None  # the caller checked
        q = np.asarray(self.duration_quantiles_s[index], np.float64)
        levels = np.asarray(QUANTILE_LEVELS, np.float64)
        grid = np.arange(0.0, q[-1] + _REMAINING_STEP_S, _REMAINING_STEP_S)
        # survival beyond t, then the length reached at half of what survives
        done = np.interp(grid, q, levels, left=0.0, right=1.0)
        if q[0] == q[-1]:
            done = (grid >= q[-1]).astype(np.float64)
        median = np.interp(done + 0.5 * (1.0 - done), levels, q)
        left = np.maximum(np.minimum.accumulate(median - grid), 0.0)
        left[-1] = 0.0
        self._remaining[index] = (grid, left)
        return grid, left

    def next_action(self) -> Any:
        """Return the next-action matrix with ``deviation`` spread over the other classes."""
        n = len(self.class_names)
        even = (1.0 - np.eye(n)) / (n - 1)
        d = float(self.deviation)
        return (1.0 - d) * np.asarray(self.transitions, np.float64) + d * even

    def step(self, dt: float) -> Any:
        """
        Return the class-to-class transition matrix over ``dt`` seconds (rows sum to 1).

        Row i: stay with ``exp(-dt / mean_duration_i)``, else move on by
        :meth:`next_action`. Cached per millisecond of ``dt`` (a stream's
        strides repeat).
        """
        key = max(1, int(round(float(dt) * 1000.0)))
        matrix = self._cache.get(key)
        if matrix is None:
            stay = np.exp(-key / 1000.0 / np.asarray(self.mean_duration_s, np.float64))
            matrix = (1.0 - stay)[:, None] * self.next_action()
            matrix[np.diag_indices_from(matrix)] += stay
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = matrix
        return matrix

    def check_classes(self, class_names: Sequence[str], where: str = 'task model') -> None:
        """Raise TaskModelError unless this model is for exactly ``class_names``, in order."""
        ours, theirs = tuple(self.class_names), tuple(class_names)
        if ours == theirs:
            return
        diff = next((i for i, (a, b) in enumerate(zip(ours, theirs)) if a != b),
                    min(len(ours), len(theirs)))
        mine = ours[diff] if diff < len(ours) else None
        other = theirs[diff] if diff < len(theirs) else None
        raise TaskModelError(f"{where}: its classes are not the checkpoint's ({len(ours)} vs "
                             f'{len(theirs)}; class {diff} is {mine!r}, the checkpoint has '
                             f'{other!r}); fit one for this model with fit-task-model')

    def to_json(self) -> Any:
        """Return the file's dict (see the module docstring)."""
        out = {'schema': SCHEMA, 'class_names': list(self.class_names),
               'mean_duration_s': [round(float(d), 4) for d in self.mean_duration_s],
               'transitions': [[round(float(p), 6) for p in row] for row in self.transitions],
               'deviation': float(self.deviation), 'source': self.source}
        if self.duration_quantiles_s is not None:
            out['duration_quantiles_s'] = [[round(float(d), 4) for d in row]
                                           for row in self.duration_quantiles_s]
        return out


def uniform(class_names: Sequence[str], duration_s: Any = DEFAULT_DURATION_S) -> Any:
    """Return the script-free model: any action may follow any, each ``duration_s`` long."""
    n = len(class_names)
    rows = (1.0 - np.eye(n)) / max(n - 1, 1)
    return TaskModel(tuple(class_names), (float(duration_s),) * n, tuple(map(tuple, rows)),
                     deviation=1.0, source='uniform (no task model file)')


def fit(recordings: Any, class_names: Sequence[str], deviation: Any = DEFAULT_DEVIATION,
        source: str = '') -> Any:
    """
    Return the TaskModel of labelled recordings.

    ``recordings``: one list per recording of ``(start_s, end_s, label)``
    segments (touching segments of one label are one action). A transition is
    counted between consecutive segments of a recording; a duration from
    every segment that is not cut by the recording's start or end (the first
    and the last of each), unless a class has no other; the same lengths give
    ``duration_quantiles_s``. Classes never seen leave evenly and last as long
    as the mean seen action (their quantiles: those of every seen action). A
    label that is not one of ``class_names`` raises TaskModelError naming it.
    """
    names = tuple(class_names)
    index = {name: i for i, name in enumerate(names)}
    n = len(names)
    counts = np.zeros((n, n))
    inner: List[List[Any]] = [[] for _ in names]
    edge: List[List[Any]] = [[] for _ in names]
    for segments in recordings:
        merged: List[Any] = []
        for start, end, label in sorted(segments, key=lambda s: s[0]):
            if label not in index:
                raise TaskModelError(f'label {label!r} at {start:.2f}-{end:.2f} s is not a class '
                                     f'of the model ({", ".join(names)})')
            if merged and merged[-1][2] == label and abs(merged[-1][1] - start) < 1e-6:
                merged[-1] = (merged[-1][0], end, label)
            else:
                merged.append((start, end, label))
        for k, (start, end, label) in enumerate(merged):
            cut = k == 0 or k == len(merged) - 1
            (edge if cut else inner)[index[label]].append(end - start)
            if k + 1 < len(merged):
                counts[index[label], index[merged[k + 1][2]]] += 1
    if not any(inner) and not any(edge):
        raise TaskModelError('no labelled segments to fit a task model from')
    seen = [d for ds in inner for d in ds] or [d for ds in edge for d in ds]
    overall = float(np.mean(seen))
    durations = tuple(float(np.mean(inner[i] or edge[i])) if (inner[i] or edge[i]) else overall
                      for i in range(n))
    levels = np.asarray(QUANTILE_LEVELS)
    quantiles = tuple(tuple(np.quantile(inner[i] or edge[i] or seen, levels).tolist())
                      for i in range(n))
    np.fill_diagonal(counts, 0.0)
    totals = counts.sum(1, keepdims=True)
    even = (1.0 - np.eye(n)) / (n - 1)
    rows = np.where(totals > 0, counts / np.maximum(totals, 1e-12), even)
    return TaskModel(names, durations, tuple(map(tuple, rows)), deviation=float(deviation),
                     source=source, duration_quantiles_s=quantiles)


def sidecar_path(checkpoint_path: Any) -> Any:
    """Return where a checkpoint's task model lives: ``<stem>.task.json`` beside it."""
    return beside(checkpoint_path, SUFFIX)


def load(path: Any) -> Any:
    """Return the TaskModel in a JSON file; TaskModelError naming the file and field."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding='utf-8'))
    except FileNotFoundError:
        raise TaskModelError(f'{path}: no such task model file') from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise TaskModelError(f'{path}: not a task model JSON file ({exc})') from None
    if not isinstance(data, dict) or data.get('schema') != SCHEMA:
        got = data.get('schema') if isinstance(data, dict) else type(data).__name__
        raise TaskModelError(f'{path}: schema {got!r}, expected {SCHEMA!r}')
    try:
        quantiles = data.get('duration_quantiles_s')
        return TaskModel(tuple(data['class_names']), tuple(data['mean_duration_s']),
                         tuple(map(tuple, data['transitions'])),
                         deviation=float(data.get('deviation', DEFAULT_DEVIATION)),
                         source=str(data.get('source', '')),
                         duration_quantiles_s=None if quantiles is None else tuple(
                             map(tuple, quantiles)))
    except KeyError as exc:
        raise TaskModelError(f'{path}: no {exc.args[0]!r} field') from None
    except (TypeError, ValueError) as exc:
        raise TaskModelError(f'{path}: {exc}') from None


def save(path: Any, model: Any) -> None:
    """Write ``model`` as JSON to ``path``."""
    Path(path).write_text(json.dumps(model.to_json(), indent=1) + '\n', encoding='utf-8')


def for_checkpoint(setting: Any, checkpoint_path: Any,
                   class_names: Sequence[str]) -> Tuple[Any, Any]:
    """
    Return ``(TaskModel, where)`` for the ``task_model_path`` parameter's value.

    ``setting`` empty: the checkpoint's ``NAME.task.json`` if there is one,
    else :func:`uniform`. A named file must exist and match the classes.
    """
    if setting:
        model, where = load(setting), str(setting)
    else:
        path = sidecar_path(checkpoint_path) if checkpoint_path else None
        if path is None or not path.is_file():
            return uniform(class_names), 'uniform'
        model, where = load(path), str(path)
    model.check_classes(class_names, where)
    return model, where
