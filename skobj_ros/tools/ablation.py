"""
``ablation``: train and evaluate the paper's ablation rows.

The command line over :func:`skobj_ros.training.ablation.run_ablation`.
"""

from pathlib import Path
import sys

from skobj_ros import families
from skobj_ros.datasets.annotations import DataError
from skobj_ros.training.ablation import (format_table, MODEL_TITLES, relabel_by_verb, ROWS,
                                         run_ablation)


def main(argv=None):
    """Run ``python -m skobj_ros ablation``."""
    import argparse as _argparse
    from skobj_ros.training.config import config_from_args, PRESETS, TrainError
    from skobj_ros.training.device import PRECISIONS
    argv = list(sys.argv[1:] if argv is None else argv)
    from skobj_ros.cli import command_parser, family_as_model, renamed
    p = command_parser(
        'ablation',
        description='Train and evaluate the five modality rows of the paper (skeleton only; '
                    'objects only, most relevant / all; both, most relevant / all) with the '
                    'same recipe; print the table in the paper layout and write it to '
                    'OUT/table.md and OUT/results.json.  Rows already trained in OUT are '
                    'reused.')
    p.add_argument('--data', required=True, help='annotation pickle (trusted files only)')
    p.add_argument('--out', required=True, help='directory, one run per row')
    p.add_argument('--preset', choices=sorted(PRESETS), default='cpu')
    p.add_argument('--rows', help='comma-separated subset of ' + ','.join(r[0] for r in ROWS))
    p.add_argument('--family', dest='models', default=families.DEFAULT,
                   help='comma list of pc3d, cnn2d (default pc3d); two families give the '
                        "paper's table with a column pair each")
    renamed(p, '--models', '--family', 'models')
    family_as_model(p, 'models', families.NAMES, many=True)
    p.add_argument('--labels', choices=('actions', 'verbs'), default='actions',
                   help="verbs: map each class to its verb first (the paper's only-verbs study)")
    others = [name for name in families.NAMES if name != families.DEFAULT]
    for name in others:
        title = families.get(name).title
        for flag, kind in (('size', int), ('base-channels', int), ('batch-size', int),
                           ('lr', float), ('epochs', int)):
            p.add_argument(f'--{name}-{flag}', type=kind,
                           help=f'{title} runs only (default: its preset; the shared flag when '
                                f'only {name} is listed)')
    for flag, kind in (('--epochs', int), ('--batch-size', int), ('--lr', float),
                       ('--clip-len', int), ('--size', int), ('--base-channels', int),
                       ('--seed', int), ('--temporal-crop', float), ('--weight-decay', float)):
        p.add_argument(flag, type=kind)
    p.add_argument('--optimizer', choices=('adamw', 'sgd'))
    p.add_argument('--precision', choices=PRECISIONS,
                   help='auto (default): bf16 only where the hardware computes it, else fp32')
    p.add_argument('--threads', type=int, default=2)
    p.add_argument('--device', default='auto')
    p.add_argument('--no-progress', action='store_true')
    args = p.parse_args(argv)
    args.modality = args.object_mode = None
    rows = None if not args.rows else [r.strip() for r in args.rows.split(',') if r.strip()]
    unknown = sorted(set(rows or ()) - {r[0] for r in ROWS})
    if unknown:
        print(f'ablation: unknown row {unknown[0]!r}', file=sys.stderr)
        return 2
    models = [m.strip() for m in args.models.split(',') if m.strip()]
    bad = [m for m in models if m not in families.NAMES]
    if bad or not models:
        print(f'ablation: unknown family {bad[0] if bad else args.models!r} (one of '
              f'{", ".join(families.NAMES)})', file=sys.stderr)
        return 2
    try:
        configs = {}
        for model in sorted(models, key=list(MODEL_TITLES).index):
            values = vars(args).copy()
            if model in others and len(models) > 1:  # size and width flags are PC3D's then
                for name in ('clip_len', 'size', 'base_channels', 'batch_size', 'lr', 'epochs'):
                    values[name] = None
            if model in others:
                for name in ('size', 'base_channels', 'batch_size', 'lr', 'epochs'):
                    if values[f'{model}_{name}'] is not None:
                        values[name] = values[f'{model}_{name}']
                values['epochs'] = values['epochs'] or args.epochs
            values['model'] = model
            configs[model] = config_from_args(_argparse.Namespace(**values))
        data_path = args.data
        if args.labels == 'verbs':
            from skobj_ros.datasets.annotations import load_annotations, save_annotations
            data_path = Path(args.out) / 'verbs.pkl'
            data_path.parent.mkdir(parents=True, exist_ok=True)
            save_annotations(data_path, relabel_by_verb(load_annotations(args.data)))
        results = run_ablation(data_path, args.out, next(iter(configs.values())), rows,
                               configs=configs, progress=not args.no_progress,
                               threads=args.threads, device=args.device)
    except (DataError, TrainError, ValueError) as exc:
        print(f'ablation: {exc}', file=sys.stderr)
        return 2
    print(format_table(results))
    print(f'(last epoch of each run; written to {Path(args.out) / "table.md"} and '
          f'{Path(args.out) / "results.json"})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
