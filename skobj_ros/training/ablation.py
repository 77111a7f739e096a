"""
The paper's modality ablation: train and score the five input rows with one recipe.

Rows, in the order and layout of the paper's tables: skeleton only; objects
only with the most relevant / all objects; skeleton and objects with the
most relevant / all objects.  Every row is trained by :func:`skobj_ros.training.train.train`
with the same configuration apart from its modality and object mode, and
reported at its last epoch: the schedule is fixed in advance, so no figure
is picked on the test split (the best epoch is kept in the JSON too).

A row whose run directory already holds a finished run of the same
configuration is not trained again, so an interrupted ablation resumes by
running the same command.
"""

import argparse
from dataclasses import replace
import json
import math
from pathlib import Path
import sys

from skobj_ros.datasets.annotations import DataError

#: (key, modality, object mode) in the paper's row order.
ROWS = (
    ('skeleton', 'skeleton', 'all'),
    ('objects_most_relevant', 'objects', 'most_relevant'),
    ('objects_all', 'objects', 'all'),
    ('both_most_relevant', 'both', 'most_relevant'),
    ('both_all', 'both', 'all'),
)
COLUMNS = ('skeleton', 'object', 'used objects', 'mAcc', 'top1')


def _pct(value):
    return '---' if value is None or not math.isfinite(value) else f'{100 * value:.1f}'


def _cells(row, mark):
    skeleton = mark if row['modality'] in ('skeleton', 'both') else ''
    objects = row['modality'] in ('objects', 'both')
    used = row['object_mode'].replace('_', ' ') if objects else ''
    return (skeleton, mark if objects else '', used, _pct(row['mAcc']), _pct(row['top1']))


def format_table(rows, markdown=False):
    """
    Return the ablation table in the paper's layout (figures in percent).

    ``rows`` are dicts with ``modality``, ``object_mode``, ``mAcc`` and
    ``top1`` (fractions; None for not measured).  Plain text marks a used
    input with ``x``, markdown with a check mark.
    """
    cells = [_cells(r, '✓' if markdown else 'x') for r in rows]
    if markdown:
        lines = ['| ' + ' | '.join(COLUMNS) + ' |', '|:-:|:-:|:-:|--:|--:|']
        lines += ['| ' + ' | '.join(c) + ' |' for c in cells]
        return '\n'.join(lines)
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(COLUMNS)]
    align = ('^', '^', '<', '>', '>')

    def line(values):
        return '  '.join(f'{v:{a}{w}}' for v, a, w in zip(values, align, widths)).rstrip()
    return '\n'.join([line(COLUMNS), line(['-' * w for w in widths])] + [line(c) for c in cells])


def _finished(run_dir, config):
    """Return the last log row of a finished run of ``config`` in ``run_dir``, else None."""
    state_path = Path(run_dir) / 'last.state.json'
    if not state_path.is_file():
        return None
    state = json.loads(state_path.read_text())
    if state.get('config') != config.to_dict() or state.get('epoch') != config.epochs:
        return None
    return {'last_metrics': state['history'][-1], 'best_metrics': state['best'],
            'wall_time_s': state['wall_time_s'], 'last': str(Path(run_dir) / 'last.safetensors'),
            'best': str(Path(run_dir) / 'best.safetensors')}


def run_ablation(data_path, out_dir, base_config, rows=None, train_fn=None, stream=None,
                 **train_kwargs):
    """
    Train and score each row; write ``table.md`` and ``results.json``; return the rows.

    ``train_fn`` defaults to :func:`skobj_ros.training.train.train` (tests inject a
    stub); it gets ``(data_path, run_dir, config, **train_kwargs)`` and
    returns a dict with ``last_metrics`` and ``best_metrics``.
    """
    stream = stream or sys.stderr
    if train_fn is None:
        from skobj_ros.training.train import train as train_fn
    wanted = [r for r in ROWS if rows is None or r[0] in rows]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = []
    for key, modality, object_mode in wanted:
        config = replace(base_config, modality=modality, object_mode=object_mode)
        run_dir = out_dir / key
        done = _finished(run_dir, config)
        if done is None:
            print(f'ablation: training {key} ({modality}, {object_mode}) -> {run_dir}',
                  file=stream, flush=True)
            done = train_fn(data_path, run_dir, config, overwrite=True, **train_kwargs)
        else:
            print(f'ablation: {key} already trained in {run_dir}, reusing it', file=stream)
        last = done['last_metrics'] or {}
        results.append({'row': key, 'modality': modality, 'object_mode': object_mode,
                        'mAcc': last.get('mAcc'), 'top1': last.get('top1'),
                        'epoch': last.get('epoch'), 'best': done.get('best_metrics'),
                        'wall_time_s': done.get('wall_time_s'),
                        'checkpoint': done.get('last')})
        # Written after every row, so an interrupted ablation still leaves its table.
        (out_dir / 'table.md').write_text(format_table(results, markdown=True) + '\n')
        (out_dir / 'results.json').write_text(json.dumps(
            {'data': str(data_path), 'config': base_config.to_dict(), 'rows': results,
             'reported': 'last epoch'}, indent=1) + '\n')
    return results


def main(argv=None):
    """Run ``python -m skobj_ros ablation``."""
    from skobj_ros.training.train import config_from_args, PRESETS, TrainError
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(
        prog='python -m skobj_ros ablation',
        description='Train and evaluate the five modality rows of the paper (skeleton only; '
                    'objects only, most relevant / all; both, most relevant / all) with the '
                    'same recipe; print the table in the paper layout and write it to '
                    'OUT/table.md and OUT/results.json.  Rows already trained in OUT are '
                    'reused.')
    p.add_argument('--data', required=True, help='annotation pickle (trusted files only)')
    p.add_argument('--out', required=True, help='directory, one run per row')
    p.add_argument('--preset', choices=sorted(PRESETS), default='cpu')
    p.add_argument('--rows', help='comma-separated subset of ' + ','.join(r[0] for r in ROWS))
    for flag, kind in (('--epochs', int), ('--batch-size', int), ('--lr', float),
                       ('--clip-len', int), ('--size', int), ('--base-channels', int),
                       ('--seed', int), ('--temporal-crop', float), ('--weight-decay', float)):
        p.add_argument(flag, type=kind)
    p.add_argument('--optimizer', choices=('adamw', 'sgd'))
    p.add_argument('--precision', choices=('bf16', 'fp32'))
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
    try:
        results = run_ablation(args.data, args.out, config_from_args(args), rows,
                               progress=not args.no_progress, threads=args.threads,
                               device=args.device)
    except (DataError, TrainError) as exc:
        print(f'ablation: {exc}', file=sys.stderr)
        return 2
    print(format_table(results))
    print(f'(last epoch of each run; written to {Path(args.out) / "table.md"} and '
          f'{Path(args.out) / "results.json"})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
