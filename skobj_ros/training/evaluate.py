"""
Evaluate a PC3D checkpoint on a PYSKL-layout annotation file, as the paper scores it.

The paper reports two numbers for pre-trimmed clips: top-1, where every clip
counts the same, and mAcc, the mean over action classes of each class's
accuracy, which keeps a rare class from vanishing behind frequent ones.  A
class with no clip in the evaluated split has no accuracy; it is left out of
the mean (and listed as absent) rather than counted as 0 or 1, so a split
that lacks a class is not penalized or flattered for it.

The clips are encoded by the same test pipeline the online node builds from
the checkpoint (:func:`skobj_ros.encoding.pipeline_for`, ``train=False``),
so the figures describe what the node would output on the same windows.

The metric functions are pure numpy; the data and model helpers here are
shared with :mod:`skobj_ros.training.loop`.
"""

import hashlib
from pathlib import Path

import numpy as np
from skobj_ros.datasets.annotations import check_modality
from skobj_ros.training.device import autocast, resolve_device, to_input
from skobj_ros.training.metrics import summarize


def save_confusion_png(path, summary, title='confusion matrix'):
    """Draw the row-normalized confusion matrix (counts in the cells) to a PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    cm = np.asarray(summary['confusion'], np.float64)
    names = [c['name'] for c in summary['per_class']]
    norm = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1)
    size = 3 + 0.45 * len(names)
    fig, ax = plt.subplots(figsize=(size + 1.5, size))
    image = ax.imshow(norm, cmap='Blues', vmin=0, vmax=1)
    ax.set_xticks(range(len(names)), names, rotation=60, ha='right', fontsize=8)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.set_xlabel('predicted')
    ax.set_ylabel('true')
    for i, j in zip(*np.nonzero(cm)):
        ax.text(j, i, str(int(cm[i, j])), ha='center', va='center', fontsize=6,
                color='white' if norm[i, j] > 0.5 else 'black')
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label='fraction of true class')
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --------------------------------------------------------------------------- data

def file_sha256(path):
    """Return the hex sha256 of a file, read in chunks (provenance of data sets)."""
    digest = hashlib.sha256()
    with open(path, 'rb') as f:
        for block in iter(lambda: f.read(1 << 20), b''):
            digest.update(block)
    return digest.hexdigest()


# --------------------------------------------------------------------------- model

def predict(model, clips, pipeline, device, precision='auto', batch_size=16, quiet=True):
    """
    Return class probabilities ``float32 [N, classes]`` of ``clips`` through ``pipeline``.

    ``quiet`` false: a progress bar on a terminal's stderr (skobj_ros.progress.progress).
    """
    import torch
    from skobj_ros.progress import progress
    model.eval()
    out = []
    with torch.no_grad():
        for start in progress(range(0, len(clips), batch_size), desc='evaluate', unit='batch',
                              quiet=quiet):
            batch = np.stack([pipeline(dict(c))['imgs'] for c in clips[start:start + batch_size]])
            with autocast(device, precision):
                logits = model(to_input(batch, device))
            out.append(torch.softmax(logits.float(), dim=1).cpu().numpy())
    if not out:
        return np.zeros((0, getattr(model, 'num_classes', 0)), np.float32)
    return np.concatenate(out).astype(np.float32)


def evaluate_model(model, meta, clips, device=None, precision='auto', batch_size=16,
                   object_mode=None, quiet=True, person_selection=None,
                   keypoint_score_threshold=None):
    """
    Return :func:`summarize` of a model on annotated clips (labels from ``clip['label']``).

    The clips' persons are selected as the model was trained (``person_selection``
    None: the checkpoint's record, :func:`~skobj_ros.core.persons.trained_selection`),
    and joints below its keypoint floor dropped (``keypoint_score_threshold``
    None: the checkpoint's).
    """
    device = device or resolve_device()
    check_modality(clips, meta.modality)
    from skobj_ros.core.persons import trained_selection
    from skobj_ros.encoding import pipeline_for
    selection = person_selection or trained_selection(meta)
    pipeline = pipeline_for(meta, object_mode, person_selection=selection,
                            keypoint_score_threshold=keypoint_score_threshold)
    probs = predict(model, clips, pipeline, device, precision, batch_size, quiet=quiet)
    labels = np.array([int(c['label']) for c in clips], np.int64)
    preds = probs.argmax(axis=1) if len(clips) else np.zeros(0, np.int64)
    return summarize(labels, preds, meta.class_names)
