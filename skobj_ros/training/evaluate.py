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
import json
from pathlib import Path
import sys

import numpy as np
from skobj_ros.datasets.annotations import (check_modality, DataError, load_annotations,
                                            split_clips)
from skobj_ros.training.device import (autocast, memory_format, PRECISIONS, resolve_device,
                                       run_line, to_input)
from skobj_ros.training.metrics import format_summary, summarize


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

    ``quiet`` false: a progress bar on a terminal's stderr (skobj_ros.cli.progress).
    """
    import torch
    from skobj_ros.cli import progress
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


def main(argv=None):
    """Run ``python -m skobj_ros evaluate``: score a checkpoint on one split."""
    from skobj_ros.cli import command_parser
    parser = command_parser(
        'evaluate',
        description='Score a checkpoint (PC3D or 2D-CNN) on a PYSKL annotation file: mAcc '
                    '(mean of per-class accuracies over the classes present in the split; absent '
                    'classes are excluded) and top-1 (every clip counts the same), a '
                    'per-class table and optionally a confusion-matrix PNG.')
    parser.add_argument('--model', help='checkpoint (.safetensors); default: the bundled model')
    parser.add_argument('--data', required=True, help='annotation pickle (trusted files only)')
    parser.add_argument('--split', default='test', help='split to score (default: test)')
    parser.add_argument('--json', action='store_true', help='print one JSON object instead')
    parser.add_argument('--confusion', metavar='PNG', help='write the confusion matrix here')
    parser.add_argument('--object-mode', choices=('all', 'most_relevant'),
                        help="override the checkpoint's object mode")
    parser.add_argument('--persons', choices=('worker', 'all', 'active'),
                        help="persons each clip keeps (default: the checkpoint's training choice)")
    parser.add_argument('--keypoint-score-threshold', type=float, metavar='S',
                        help="joints scored below S are missing (default: the checkpoint's)")
    parser.add_argument('--precision', choices=PRECISIONS, default='auto',
                        help='auto = bf16 where the hardware computes it (CUDA, AMX, '
                             'AVX512-BF16), else fp32 (bf16 is emulated and far slower there)')
    parser.add_argument('--batch-size', type=int, default=16)
    parser.add_argument('--threads', type=int, default=2, help='torch CPU threads')
    parser.add_argument('--device', default='auto', help="'auto', 'cpu' or 'cuda'")
    parser.add_argument('--quiet', action='store_true',
                        help='no progress bar (there is none either when stderr is no terminal)')
    args = parser.parse_args(argv)

    import torch
    from skobj_ros.networks.checkpoint import CheckpointError, load_checkpoint
    from skobj_ros.networks.provenance import training_summary
    from skobj_ros.paths import default_model_path
    torch.set_num_threads(max(1, args.threads))
    model_path = args.model or default_model_path()
    if model_path is None:
        print('evaluate: no --model given and no bundled model found', file=sys.stderr)
        return 2
    try:
        model, meta, cid = load_checkpoint(model_path)
        data = load_annotations(args.data)
        clips = split_clips(data, args.split)
        if data.get('classes') and tuple(data['classes']) != tuple(meta.class_names):
            raise DataError('the classes of the data set differ from the class names of the '
                            'checkpoint')
        device = resolve_device(args.device)
        print(run_line('evaluate', device, args.precision), file=sys.stderr, flush=True)
        model.to(device).to(memory_format=memory_format(meta))
        summary = evaluate_model(model, meta, clips, device, args.precision, args.batch_size,
                                 args.object_mode, quiet=args.quiet,
                                 person_selection=args.persons,
                                 keypoint_score_threshold=args.keypoint_score_threshold)
    except (CheckpointError, DataError, ValueError) as exc:
        print(f'evaluate: {exc}', file=sys.stderr)
        return 2
    summary.update({'model': cid, 'model_path': str(model_path), 'data': str(args.data),
                    'split': args.split, 'model_type': meta.model_type,
                    'modality': meta.modality,
                    'object_mode': args.object_mode or meta.object_mode,
                    'trained_on': training_summary(meta)})
    if args.confusion:
        save_confusion_png(args.confusion, summary,
                           f'{cid} on {Path(args.data).name}:{args.split}')
        summary['confusion_png'] = str(args.confusion)
    if args.json:
        print(json.dumps(summary))
    else:
        print(format_summary(summary, f'{cid} on {args.data} [{args.split}], {meta.model_type} '
                                      f'{meta.modality} / {summary["object_mode"]}'))
        print(f'model: {summary["trained_on"]}')
        if args.confusion:
            print(f'confusion matrix: {args.confusion}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
