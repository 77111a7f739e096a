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
