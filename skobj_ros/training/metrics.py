"""
The paper's scores: confusion matrix, per-class accuracy, mAcc and top-1, in numpy.

The paper reports two numbers: top-1, where every clip (or window) counts
the same, and mAcc, the mean over action classes of each class's accuracy,
which keeps a rare class from vanishing behind frequent ones.  A class with
no sample has no accuracy; it is left out of the mean (and listed as
absent) rather than counted as 0 or 1.  Evaluation of trimmed clips
(:mod:`skobj_ros.training.evaluate`) and of windows on a bag
(:mod:`skobj_ros.bags.infer`) both score here.
"""

import math

import numpy as np


def confusion_matrix(labels, preds, num_classes):
    """
    Count clips per (true class, predicted class), ``int64 [C, C]``.

    Rows are the true class, so row sums are the clips per class; a label or
    prediction outside ``[0, num_classes)`` is a caller bug and raises.
    """
    labels = np.asarray(labels, np.int64).ravel()
    preds = np.asarray(preds, np.int64).ravel()
    if labels.shape != preds.shape:
        raise ValueError(f'{labels.size} labels but {preds.size} predictions')
    for name, values in (('label', labels), ('prediction', preds)):
        if values.size and (values.min() < 0 or values.max() >= num_classes):
            raise ValueError(f'{name} outside [0, {num_classes})')
    cm = np.zeros((num_classes, num_classes), np.int64)
    np.add.at(cm, (labels, preds), 1)
    return cm


def per_class_accuracy(cm):
    """Return each class's accuracy from a confusion matrix; NaN for classes without clips."""
    cm = np.asarray(cm)
    support = cm.sum(axis=1)
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.where(support > 0, np.diag(cm) / np.maximum(support, 1), np.nan)


def mean_class_accuracy(labels, preds, num_classes):
    """
    Return mAcc: the mean of per-class accuracies over the classes present in ``labels``.

    Absent classes are excluded (not counted as 0); NaN when there are no clips.
    """
    acc = per_class_accuracy(confusion_matrix(labels, preds, num_classes))
    present = ~np.isnan(acc)
    return float(acc[present].mean()) if present.any() else float('nan')


def top1_accuracy(labels, preds):
    """Return the fraction of clips whose top prediction is right (every clip weighs the same)."""
    labels = np.asarray(labels).ravel()
    preds = np.asarray(preds).ravel()
    if labels.shape != preds.shape:
        raise ValueError(f'{labels.size} labels but {preds.size} predictions')
    return float((labels == preds).mean()) if labels.size else float('nan')


def _finite_or_none(value):
    return None if value is None or not math.isfinite(value) else float(value)


def summarize(labels, preds, class_names):
    """
    Return the JSON-ready evaluation summary of one split.

    Keys: ``mAcc``, ``top1`` (fractions in [0, 1], None without clips),
    ``num_clips``, ``num_classes``, ``classes_present``, ``absent_classes``
    (names excluded from mAcc), ``per_class`` (``name``, ``clips``,
    ``correct``, ``accuracy`` -- None when absent) and ``confusion`` (rows =
    true class).
    """
    class_names = list(class_names)
    cm = confusion_matrix(labels, preds, len(class_names))
    acc = per_class_accuracy(cm)
    present = ~np.isnan(acc)
    return {
        'mAcc': _finite_or_none(mean_class_accuracy(labels, preds, len(class_names))),
        'top1': _finite_or_none(top1_accuracy(labels, preds)),
        'num_clips': int(cm.sum()),
        'num_classes': len(class_names),
        'classes_present': int(present.sum()),
        'absent_classes': [n for n, p in zip(class_names, present) if not p],
        'per_class': [{'name': n, 'clips': int(cm[i].sum()), 'correct': int(cm[i, i]),
                       'accuracy': _finite_or_none(acc[i])}
                      for i, n in enumerate(class_names)],
        'confusion': cm.tolist(),
    }


def format_summary(summary, title=''):
    """Return the human-readable per-class table and the two headline figures."""
    width = max([len(c['name']) for c in summary['per_class']] + [5])
    lines = [title] if title else []
    lines.append(f'{"class":<{width}}  clips  correct  accuracy')
    for c in summary['per_class']:
        acc = '  absent' if c['accuracy'] is None else f'{100 * c["accuracy"]:7.1f}%'
        lines.append(f'{c["name"]:<{width}}  {c["clips"]:5d}  {c["correct"]:7d}  {acc}')

    def pct(v):
        return 'n/a' if v is None else f'{100 * v:.1f}%'
    lines.append(f'mAcc {pct(summary["mAcc"])} (mean over the {summary["classes_present"]} '
                 f'classes present)  top1 {pct(summary["top1"])} over '
                 f'{summary["num_clips"]} clips')
    if summary['absent_classes']:
        lines.append(f'absent from this split, excluded from mAcc: '
                     f'{", ".join(summary["absent_classes"])}')
    return '\n'.join(lines)


# -- the stream: segments, as action-segmentation work scores them ------------------------------
#
# A stream is scored on its time axis.  The truth is a list of segments ``(start_s, end_s,
# label)`` (end exclusive; adjacent segments of one label are one action, as frame-wise labels
# make them).  The decisions are ``(stamp_s, label)``: each one is what the user sees from its
# stamp until the next decision (the last one holds for one median step).  Both are clipped to
# the span where both exist, then:
#
# * ``window_top1``: the fraction of decisions (``scored_windows`` of them) equal to the truth
#   at their stamp; ``frame_accuracy``: the fraction of the span's time where the decision in
#   force is right.
# * ``f1_10/25/50`` (MS-TCN, ASFormer): each predicted segment (a run of one decision label)
#   is a true positive when its IoU with the best-overlapping truth segment of the same label
#   reaches the threshold and that truth segment is not matched yet, else a false positive;
#   unmatched truth segments are false negatives.  ``edit``: 1 - the Levenshtein distance
#   between the predicted and the true segment label sequences / the longer one's length.
#   All in [0, 1].  Pooled over streams, F1 sums the counts (as MS-TCN's eval does) and edit is
#   the mean over streams.
# * ``delay_median_s`` / ``delay_p90_s``: for every truth segment that starts inside the span,
#   the time from its start to the first decision inside it that names it; a segment that no
#   decision names before it ends is one of the ``missed_segments`` (of ``segments``).
# * ``switches_per_min``: decision label changes per minute of span; ``truth_switches_per_min``:
#   the truth's boundaries per minute of the same span.

#: Segment IoU thresholds of F1@k (k in %), as MS-TCN reports them.
F1_OVERLAPS = (10, 25, 50)
#: Keys of :func:`segment_metrics` (each with a ``smoothed_`` twin in :func:`stream_metrics`).
SEGMENT_KEYS = ('scored_windows', 'window_top1', 'frame_accuracy',
                *(f'f1_{k}' for k in F1_OVERLAPS), 'edit', 'delay_median_s', 'delay_p90_s',
                'segments', 'missed_segments',
                'switches_per_min', 'truth_switches_per_min', 'span_s')
_EPS = 1e-9


def merge_segments(segments):
    """
    Return ``segments`` sorted, with touching same-label pieces joined: ``[(start, end, label)]``.

    Raises ValueError naming the segment when its end is not after its start
    or when it overlaps the one before.
    """
    out = []
    for start, end, label in sorted((float(a), float(b), lab) for a, b, lab in segments):
        if not end > start:
            raise ValueError(f'segment ({start}, {end}, {label!r}): end must be after start')
        if out and start < out[-1][1] - _EPS:
            raise ValueError(f'segment ({start}, {end}, {label!r}) overlaps '
                             f'({out[-1][0]}, {out[-1][1]}, {out[-1][2]!r})')
        if out and out[-1][2] == label and start <= out[-1][1] + _EPS:
            out[-1] = (out[-1][0], end, label)
        else:
            out.append((start, end, label))
    return out


def segments_from_timeline(timeline, end=None):
    """
    Return truth segments from ``[(stamp_s, label)]`` points, each in force until the next.

    The last point holds until ``end`` (default: one median step after it),
    so per-frame labels (the demo bag's ``ground_truth`` topic) become segments.
    """
    points = sorted((float(t), lab) for t, lab in timeline)
    if not points:
        return []
    stamps = np.array([t for t, _ in points])
    step = float(np.median(np.diff(stamps))) if len(stamps) > 1 else 0.0
    last = stamps[-1] + step if end is None else float(end)
    bounds = stamps[1:].tolist() + [last]
    return merge_segments((t, b, lab) for (t, lab), b in zip(points, bounds) if b > t)


def segments_timeline(segments):
    """
    Return ``[(stamp_s, label or None)]`` points of truth segments (the inverse of the above).

    None marks time no segment covers, so it is not scored.
    """
    points = [(a, 1, label) for a, _, label in segments] + [(b, 0, None) for _, b, _ in segments]
    return [(t, label) for t, _, label in sorted(points, key=lambda p: (p[0], p[1]))]


def _clip(segments, lo, hi):
    return [(max(a, lo), min(b, hi), lab) for a, b, lab in segments if min(b, hi) > max(a, lo)]


def segment_hits(pred, truth, overlap):
    """Return ``(tp, fp, fn)`` of ``pred`` vs ``truth`` segments at IoU ``overlap`` (MS-TCN)."""
    hits = np.zeros(len(truth), bool)
    t_start = np.array([a for a, _, _ in truth], np.float64)
    t_end = np.array([b for _, b, _ in truth], np.float64)
    tp = fp = 0
    for a, b, lab in pred:
        same = np.array([x == lab for _, _, x in truth], bool)
        if not same.any():
            fp += 1
            continue
        inter = np.clip(np.minimum(b, t_end) - np.maximum(a, t_start), 0.0, None)
        union = np.maximum(b, t_end) - np.minimum(a, t_start)
        iou = np.where(same, inter / union, 0.0)
        best = int(np.argmax(iou))
        if iou[best] >= overlap and not hits[best]:
            tp += 1
            hits[best] = True
        else:
            fp += 1
    return tp, fp, len(truth) - int(hits.sum())


def f1_from_hits(tp, fp, fn):
    """Return F1 from segment counts (0 when nothing was predicted or nothing matched)."""
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    return 2 * precision * recall / (precision + recall) if precision + recall else 0.0


def edit_score(pred_labels, truth_labels):
    """Return 1 - the Levenshtein distance of two label sequences / the longer one's length."""
    m, n = len(pred_labels), len(truth_labels)
    if max(m, n) == 0:
        return 1.0
    row = list(range(n + 1))
    for i in range(1, m + 1):
        prev, row = row, [i] + [0] * n
        for j in range(1, n + 1):
            row[j] = min(prev[j] + 1, row[j - 1] + 1,
                         prev[j - 1] + (pred_labels[i - 1] != truth_labels[j - 1]))
    return 1.0 - row[n] / max(m, n)


def stream_counts(truth, decisions, step=None):
    """
    Return the countable evidence of one stream: what :func:`pool_counts` sums over streams.

    ``truth`` ``[(start_s, end_s, label)]``, ``decisions`` ``[(stamp_s, label)]``;
    ``step`` is how long the last decision holds (default: the median gap
    between decisions).
    """
    truth = merge_segments(truth)
    decisions = sorted((float(t), lab) for t, lab in decisions)
    counts = {'windows': 0, 'correct': 0, 'agree_s': 0.0, 'span_s': 0.0, 'edits': [],
              'delays': [], 'segments': 0, 'missed': 0, 'changes': 0, 'truth_changes': 0,
              **{f'hits_{k}': (0, 0, 0) for k in F1_OVERLAPS}}
    if not truth or not decisions:
        return counts
    stamps = np.array([t for t, _ in decisions])
    labels = [lab for _, lab in decisions]
    if step is None:
        step = float(np.median(np.diff(stamps))) if len(stamps) > 1 else 0.0
    lo, hi = max(truth[0][0], stamps[0]), min(truth[-1][1], stamps[-1] + step)
    if not hi > lo:
        return counts
    truth_in = _clip(truth, lo, hi)
    bounds = np.append(stamps[1:], stamps[-1] + step)
    pred_in = merge_segments(_clip([(a, b, lab) for a, b, lab in zip(stamps, bounds, labels)
                                    if b > a], lo, hi))
    in_span = [(s, lab) for s, lab in decisions if lo - _EPS <= s < hi]
    t_start = np.array([a for a, _, _ in truth])
    idx = np.searchsorted(t_start, np.array([s for s, _ in in_span]) + _EPS, side='right') - 1
    at_stamp = [truth[i][2] if i >= 0 and s < truth[i][1] else None
                for i, (s, _) in zip(idx.tolist(), in_span)]
    scored = [(gt, lab) for gt, (_, lab) in zip(at_stamp, in_span) if gt is not None]
    # time where the two piecewise-constant labelings agree
    cuts = np.unique([lo, hi] + [x for a, b, _ in truth_in + pred_in for x in (a, b)])
    mids = 0.5 * (cuts[:-1] + cuts[1:])

    def at(segs):
        starts = np.array([a for a, _, _ in segs])
        k = np.searchsorted(starts, mids, side='right') - 1
        return [segs[i][2] if i >= 0 and m < segs[i][1] else None for i, m in zip(k, mids)]
    agree = sum(b - a for a, b, t, p in zip(cuts[:-1], cuts[1:], at(truth_in), at(pred_in))
                if t is not None and t == p)
    for start, end, label in truth:
        if not lo - _EPS <= start < hi:
            continue  # in progress before the first decision: no start to be late for
        counts['segments'] += 1
        named = [s for s, lab in decisions if start - _EPS <= s < end and lab == label]
        if named:
            counts['delays'].append(named[0] - start)
        else:
            counts['missed'] += 1
    counts.update(
        windows=len(scored), correct=sum(gt == lab for gt, lab in scored), agree_s=agree,
        span_s=hi - lo,
        edits=[edit_score([lab for _, _, lab in pred_in], [lab for _, _, lab in truth_in])],
        changes=sum(a[1] != b[1] for a, b in zip(in_span, in_span[1:])),
        truth_changes=len(truth_in) - 1,
        **{f'hits_{k}': segment_hits(pred_in, truth_in, k / 100.0) for k in F1_OVERLAPS})
    return counts


def pool_counts(counts):
    """Return the :data:`SEGMENT_KEYS` figures of one or more streams' :func:`stream_counts`."""
    counts = list(counts)

    def total(key):
        return sum(c[key] for c in counts)
    windows, span = total('windows'), total('span_s')
    delays = [d for c in counts for d in c['delays']]
    edits = [e for c in counts for e in c['edits']]
    minutes = span / 60.0
    out = {
        'scored_windows': windows,
        'window_top1': total('correct') / windows if windows else None,
        'frame_accuracy': total('agree_s') / span if span else None,
        'edit': float(np.mean(edits)) if edits else None,
        'delay_median_s': float(np.median(delays)) if delays else None,
        'delay_p90_s': float(np.percentile(delays, 90)) if delays else None,
        'segments': total('segments'),
        'missed_segments': total('missed'),
        'switches_per_min': total('changes') / minutes if minutes else None,
        'truth_switches_per_min': total('truth_changes') / minutes if minutes else None,
        'span_s': span,
    }
    for k in F1_OVERLAPS:
        hits = [sum(c[f'hits_{k}'][i] for c in counts) for i in range(3)]
        out[f'f1_{k}'] = f1_from_hits(*hits) if span else None
    return {key: out[key] for key in SEGMENT_KEYS}


def segment_metrics(truth, decisions, step=None):
    """Return the :data:`SEGMENT_KEYS` figures of one stream (see the comment above them)."""
    return pool_counts([stream_counts(truth, decisions, step)])


def stream_metrics(truth, raw, smoothed=None, step=None):
    """
    Return :func:`segment_metrics` of ``raw`` plus ``smoothed_`` twins of ``smoothed``.

    ``raw`` / ``smoothed``: ``[(stamp_s, label)]`` -- each window's own label
    and the published (smoothed) one.  Flat and JSON-ready.
    """
    out = segment_metrics(truth, raw, step)
    if smoothed is not None:
        out.update({f'smoothed_{k}': v for k, v in segment_metrics(truth, smoothed, step).items()})
    return out


# -- what comes next: the next action and when, as online action anticipation scores it ---------
#
# A cobot that fetches parts needs the next action some time before it starts.  The decisions
# are ``(stamp_s, next_labels, next_in_s)``: each window's ranked ``next_actions`` labels (best
# first; empty when it names none) and its ``next_in_s`` (seconds until the current action
# ends; None when it gives none), in force from its stamp until the next window's.
#
# * ``next_top1_1s`` / ``next_top3_1s``: for each true action start s (one that directly
#   follows another true action which was already going on at s - 1 s), is the action starting
#   at s the first / among the first three ``next_actions`` of the window in force at s - 1 s?
#   The fraction of those ``next_points_1s``; the same at 2 s (``_2s``).  A point before the
#   first window, or whose window names no next action, is not scored.
# * ``next_in_mae_s``: the mean absolute error of ``next_in_s`` against the true remaining time
#   (the end of the true segment the window's stamp lies in, minus the stamp) over the
#   ``next_in_windows`` windows inside true segments whose start and end are both true action
#   boundaries (not the first or the last segment of the truth, cut by the recording).
# * Baselines on the same points and windows: ``task_next_*`` names the ``successors`` of the
#   *true* current action (a perfect recognizer of the current action plus the task model),
#   ``frequent_next_*`` the ``frequent`` ranking (the most frequent successors overall, the
#   same whatever the current action), and ``prior_next_in_mae_s`` the true current action's mean
#   duration (``durations``) less its true elapsed time, floored at 0.
# Pooled over streams the hits, points, errors and windows are summed.

#: Seconds before a true action start at which the next action is scored (``next_top*_<h>s``).
NEXT_HORIZONS_S = (1.0, 2.0)
#: Ranks scored: top-1 and top-3.
NEXT_RANKS = (1, 3)
#: Keys of :func:`anticipation_metrics` (the system's, then the baselines').
ANTICIPATION_KEYS = (
    *(f'next_top{k}_{h:g}s' for h in NEXT_HORIZONS_S for k in NEXT_RANKS),
    *(f'next_points_{h:g}s' for h in NEXT_HORIZONS_S), 'next_in_mae_s', 'next_in_windows',
    *(f'{base}_next_top{k}_{h:g}s' for base in ('task', 'frequent')
      for h in NEXT_HORIZONS_S for k in NEXT_RANKS),
    'prior_next_in_mae_s')


def anticipation_counts(truth: list, decisions: list, successors: dict = None,
                        frequent: list = None, durations: dict = None) -> dict:
    """
    Return the countable evidence of one stream's next-action scores (see the comment above).

    ``truth`` ``[(start_s, end_s, label)]``; ``decisions`` ``[(stamp_s, next_labels,
    next_in_s)]``; ``successors`` {label: ranked next labels} and ``frequent`` (ranked
    labels) are the baselines' rankings, ``durations`` {label: mean seconds} the prior's
    (None: that baseline is not scored).
    """
    truth = merge_segments(truth)
    decisions = sorted(((float(t), list(nxt or ()), rem) for t, nxt, rem in decisions),
                       key=lambda d: d[0])
    counts = {'points': dict.fromkeys(NEXT_HORIZONS_S, 0), 'abs_err_s': 0.0, 'windows': 0,
              'prior_abs_err_s': 0.0, 'prior_windows': 0,
              'baselines': {'task': successors is not None, 'frequent': frequent is not None},
              **{f'hits_{who}': {(h, k): 0 for h in NEXT_HORIZONS_S for k in NEXT_RANKS}
                 for who in ('next', 'task', 'frequent')}}
    if not truth or not decisions:
        return counts
    stamps = np.array([t for t, _, _ in decisions])
    for (a0, b0, before), (start, _, label) in zip(truth, truth[1:]):
        if abs(b0 - start) > _EPS:
            continue  # unlabelled time between them: no action that this one follows
        for h in NEXT_HORIZONS_S:
            at = start - h
            i = int(np.searchsorted(stamps, at + _EPS, side='right')) - 1
            if at < a0 - _EPS or i < 0 or not decisions[i][1]:
                continue
            counts['points'][h] += 1
            ranked = {'next': decisions[i][1],
                      'task': list((successors or {}).get(before, ())),
                      'frequent': list(frequent or ())}
            for who, names in ranked.items():
                for k in NEXT_RANKS:
                    counts[f'hits_{who}'][(h, k)] += label in names[:k]
    starts = np.array([a for a, _, _ in truth])
    for t, _, remaining in decisions:
        k = int(np.searchsorted(starts, t + _EPS, side='right')) - 1
        if not 0 < k < len(truth) - 1 or t >= truth[k][1]:
            continue  # outside the truth, in a gap, or in a segment the recording cuts
        start, end, label = truth[k]
        if remaining is not None:
            counts['abs_err_s'] += abs(float(remaining) - (end - t))
            counts['windows'] += 1
        if durations is not None and label in durations:
            prior = max(0.0, float(durations[label]) - (t - start))
            counts['prior_abs_err_s'] += abs(prior - (end - t))
            counts['prior_windows'] += 1
    return counts


def pool_anticipation(counts) -> dict:
    """Return the :data:`ANTICIPATION_KEYS` figures of one or more streams' counts."""
    counts = list(counts)
    out = {}
    for h in NEXT_HORIZONS_S:
        points = sum(c['points'][h] for c in counts)
        out[f'next_points_{h:g}s'] = points
        for who in ('next', 'task', 'frequent'):
            for k in NEXT_RANKS:
                hits = sum(c[f'hits_{who}'][(h, k)] for c in counts)
                name = f'next_top{k}_{h:g}s' if who == 'next' else f'{who}_next_top{k}_{h:g}s'
                scored = who == 'next' or all(c['baselines'][who] for c in counts)
                out[name] = hits / points if points and scored else None
    windows = sum(c['windows'] for c in counts)
    out['next_in_windows'] = windows
    out['next_in_mae_s'] = sum(c['abs_err_s'] for c in counts) / windows if windows else None
    prior = sum(c['prior_windows'] for c in counts)
    out['prior_next_in_mae_s'] = (sum(c['prior_abs_err_s'] for c in counts) / prior
                                  if prior else None)
    return {key: out[key] for key in ANTICIPATION_KEYS}


def anticipation_metrics(truth: list, decisions: list, successors: dict = None,
                         frequent: list = None, durations: dict = None) -> dict:
    """Return the :data:`ANTICIPATION_KEYS` figures of one stream (arguments: the counts')."""
    return pool_anticipation([anticipation_counts(truth, decisions, successors, frequent,
                                                  durations)])


#: Resamples of :func:`scene_spread`'s bootstrap interval (seeded: the same counts, the same
#: interval).
BOOTSTRAP_RESAMPLES = 2000


def scene_spread(correct, windows, confidence=0.95, resamples=BOOTSTRAP_RESAMPLES, seed=0):
    """
    Return how window top-1 varies over scenes: per-scene quantiles and a bootstrap interval.

    ``correct`` / ``windows``: per scene (bag), the windows right and scored.
    ``min``, ``p10``, ``median`` are quantiles of the per-scene top-1
    (numpy's linear interpolation; scenes without a scored window are left
    out); ``pooled`` is sum(correct) / sum(windows); ``ci_low`` / ``ci_high``
    the ``confidence`` percentile interval of the pooled top-1 when the scenes
    are resampled with replacement (a cluster bootstrap: windows of one scene
    are not independent, scenes are). ``scenes`` counts the scenes used. All
    fractions are None without a scored scene.
    """
    correct = np.asarray(correct, np.float64)
    windows = np.asarray(windows, np.float64)
    if correct.shape != windows.shape:
        raise ValueError(f'{correct.size} correct counts but {windows.size} window counts')
    if not 0 < confidence < 1:
        raise ValueError(f'confidence must be in (0, 1), got {confidence!r}')
    keep = windows > 0
    correct, windows = correct[keep], windows[keep]
    out = {'scenes': int(keep.sum()), 'min': None, 'p10': None, 'median': None,
           'pooled': None, 'ci_low': None, 'ci_high': None, 'confidence': confidence}
    if not windows.size:
        return out
    top1 = correct / windows
    draw = np.random.default_rng(seed).integers(0, windows.size, (int(resamples), windows.size))
    pooled = correct[draw].sum(axis=1) / windows[draw].sum(axis=1)
    tail = 100.0 * (1.0 - confidence) / 2.0
    out.update(min=float(top1.min()), p10=float(np.percentile(top1, 10)),
               median=float(np.median(top1)), pooled=float(correct.sum() / windows.sum()),
               ci_low=float(np.percentile(pooled, tail)),
               ci_high=float(np.percentile(pooled, 100.0 - tail)))
    return out
