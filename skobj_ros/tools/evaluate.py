"""
``evaluate``: mAcc, top-1 and the confusion matrix of a model on an annotation file.

The command line over :func:`skobj_ros.training.evaluate.evaluate_model`.
"""

import json
from pathlib import Path
import sys

from skobj_ros.datasets.annotations import DataError, load_annotations, split_clips
from skobj_ros.training.device import memory_format, PRECISIONS, resolve_device, run_line
from skobj_ros.training.evaluate import evaluate_model, save_confusion_png
from skobj_ros.training.metrics import format_summary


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
    parser.add_argument('--no-progress', '--quiet', dest='quiet', action='store_true',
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
