"""
What a checkpoint says it was trained on, in one line for logs.

``train`` stores the data file, its sha256, the clip counts, the person
selection, the epochs, the init checkpoint and the held-out metrics in the
checkpoint's provenance (:mod:`skobj_ros.training.loop`). The node's
start-up line and ``evaluate`` print :func:`training_summary` of it, so a
user sees which recording a running model came from without opening the
file.
"""

from pathlib import PurePath
from typing import Any, TYPE_CHECKING

if TYPE_CHECKING:  # the checkpoint module imports torch; this one is read without it
    from skobj_ros.networks.checkpoint import ModelMeta


def _pct(value: Any) -> str:
    return 'n/a' if not isinstance(value, (int, float)) else f'{100 * value:.1f} %'


def training_summary(meta: 'ModelMeta') -> str:
    """
    Return one line describing the training behind ``meta`` (a ModelMeta).

    Checkpoints without a training record (random bring-up weights, files
    written by other tools) say so rather than showing empty fields.
    """
    prov = meta.provenance or {}
    dataset = prov.get('dataset') if isinstance(prov.get('dataset'), dict) else None
    if not dataset or not dataset.get('path'):
        note = prov.get('note') or 'no training record in the checkpoint'
        return f'{note}; {len(meta.class_names)} classes'
    sha = str(dataset.get('sha256') or '')[:12] or 'unknown'
    parts = [f'trained on {PurePath(str(dataset["path"])).name} (sha256 {sha})',
             f'{dataset.get("train_clips", "?")} train / {dataset.get("test_clips", "?")} '
             f'held-out clips', f'{len(meta.class_names)} classes',
             f'persons {dataset.get("person_selection") or "all"}',
             f'epoch {prov.get("epochs", "?")} of {prov.get("epochs_planned", "?")}']
    init = prov.get('init')
    if init:
        head = prov.get('init_head')
        parts.append(f'fine-tuned from {PurePath(str(init)).name}'
                     + (f' ({head})' if head else ''))
    metrics = prov.get('metrics') or {}
    parts.append(f'held-out mAcc {_pct(metrics.get("mAcc"))}, top-1 {_pct(metrics.get("top1"))}')
    return ', '.join(parts)
