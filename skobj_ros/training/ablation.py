"""
The paper's modality ablation: train and score the five input rows with one recipe.

Rows, in the order and layout of the paper's tables: skeleton only; objects
only with the most relevant / all objects; skeleton and objects with the
most relevant / all objects.  Every row is trained by :func:`skobj_ros.training.loop.train`
with the same configuration apart from its modality and object mode, and
reported at its last epoch: the schedule is fixed in advance, so no figure
is picked on the test split (the best epoch is kept in the JSON too).

A row whose run directory already holds a finished run of the same
configuration is not trained again, so an interrupted ablation resumes by
running the same command.

``--models pc3d,cnn2d`` runs the rows for both classifiers and prints the
paper's two column pairs (2D-CNN, PC3D); the 2D-CNN encodes one object per
class, so its "all objects" rows are ``---`` as in the paper.  PC3D runs go
to ``OUT/<row>``, 2D-CNN runs to ``OUT/cnn2d/<row>``.  ``--labels verbs``
first maps every class to its verb (:mod:`skobj_ros.datasets.verbs`, the
paper's "only verbs" study), writes the relabelled set to
``OUT/verbs.pkl`` and trains on it.
"""

from dataclasses import replace
import json
import math
from pathlib import Path
import sys

from skobj_ros import families

#: (key, modality, object mode) in the paper's row order.
ROWS = (
    ('skeleton', 'skeleton', 'all'),
    ('objects_most_relevant', 'objects', 'most_relevant'),
    ('objects_all', 'objects', 'all'),
    ('both_most_relevant', 'both', 'most_relevant'),
    ('both_all', 'both', 'all'),
)
COLUMNS = ('skeleton', 'object', 'used objects', 'mAcc', 'top1')
#: Column titles of the models, in the paper's order (2D-CNN first).
MODEL_TITLES = {family.name: family.title for family in families.by_paper_column()}


def rows_of(model):
    """Return the rows a model can run: those of its object modes (the 2D-CNN has no "all")."""
    modes = families.get(model).object_modes
    return tuple(r for r in ROWS if r[1] == 'skeleton' or r[2] in modes)


def relabel_by_verb(data):
    """
    Return a copy of an annotation set whose classes are the verbs of its classes.

    The verb of a class comes from :func:`skobj_ros.datasets.verbs.verb_classes`
    (``NA`` kept as its own class); only the verbs that occur are kept, in the
    paper's order.  Clips of a class without a verb (``other``) are dropped
    from the splits.
    """
    from skobj_ros.datasets.verbs import verb_classes
    from skobj_ros.datasets.annotations import class_names_of
    names, mapping = verb_classes(class_names_of(data), keep_na=True)
    used = sorted({m for m in mapping if m >= 0})
    renumber = {old: new for new, old in enumerate(used)}
    annotations, kept = [], set()
    for clip in data['annotations']:
        target = mapping[int(clip['label'])]
        if target < 0:
            continue
        annotations.append({**clip, 'label': renumber[target]})
        kept.add(clip['frame_dir'])
    out = dict(data)
    out['annotations'] = annotations
    out['classes'] = [names[i] for i in used]
    out['split'] = {k: [d for d in v if d in kept] for k, v in data['split'].items()}
    out['labels'] = 'verbs'
    return out


def _pct(value):
    return '---' if value is None or not math.isfinite(value) else f'{100 * value:.1f}'


def _cells(row, mark):
    skeleton = mark if row['modality'] in ('skeleton', 'both') else ''
    objects = row['modality'] in ('objects', 'both')
    used = row['object_mode'].replace('_', ' ') if objects else ''
    return (skeleton, mark if objects else '', used, _pct(row['mAcc']), _pct(row['top1']))


def _merged(rows):
    """Return one-model rows unchanged, else (header, cells) with a column pair per model."""
    models = [m for m in MODEL_TITLES if any(r.get('model', families.DEFAULT) == m for r in rows)]
    if len(models) < 2:
        return COLUMNS, None, models
    header = COLUMNS[:3] + tuple(f'{MODEL_TITLES[m]} {c}' for m in models for c in COLUMNS[3:])
    by_key = {(r.get('model', families.DEFAULT), r['row']): r for r in rows}
    merged = []
    for key, modality, object_mode in ROWS:
        found = [by_key.get((m, key)) for m in models]
        if not any(found):
            continue
        merged.append((key, modality, object_mode, found))
    return header, merged, models


def format_table(rows, markdown=False):
    """
    Return the ablation table in the paper's layout (figures in percent).

    ``rows`` are dicts with ``modality``, ``object_mode``, ``mAcc`` and
    ``top1`` (fractions; None for not measured) and optionally ``model`` and
    ``row``.  Rows of two models become one table with a column pair per
    model (2D-CNN first, as in the paper; ``---`` where a model has no such
    row).  Plain text marks a used input with ``x``, markdown with a check
    mark.
    """
    mark = '✓' if markdown else 'x'
    header, merged, _ = _merged(rows)
    if merged is None:
        cells = [_cells(r, mark) for r in rows]
    else:
        cells = []
        for _, modality, object_mode, found in merged:
            base = _cells({'modality': modality, 'object_mode': object_mode, 'mAcc': None,
                           'top1': None}, mark)[:3]
            figures = ()
            for r in found:
                figures += (_pct(r['mAcc']), _pct(r['top1'])) if r else ('---', '---')
            cells.append(base + figures)
    if markdown:
        lines = ['| ' + ' | '.join(header) + ' |',
                 '|:-:|:-:|:-:|' + '--:|' * (len(header) - 3)]
        lines += ['| ' + ' | '.join(c) + ' |' for c in cells]
        return '\n'.join(lines)
    widths = [max([len(h)] + [len(c[i]) for c in cells]) for i, h in enumerate(header)]
    align = ('^', '^', '<') + ('>',) * (len(header) - 3)

    def line(values):
        return '  '.join(f'{v:{a}{w}}' for v, a, w in zip(values, align, widths)).rstrip()
    return '\n'.join([line(header), line(['-' * w for w in widths])] + [line(c) for c in cells])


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
                 configs=None, **train_kwargs):
    """
    Train and score each row; write ``table.md`` and ``results.json``; return the rows.

    ``train_fn`` defaults to :func:`skobj_ros.training.loop.train` (tests inject a
    stub); it gets ``(data_path, run_dir, config, **train_kwargs)`` and
    returns a dict with ``last_metrics`` and ``best_metrics``.  ``configs``
    (model type -> base TrainConfig) runs several models, in that order;
    without it, the one model of ``base_config``.
    """
    stream = stream or sys.stderr
    if train_fn is None:
        from skobj_ros.training.loop import train as train_fn
    configs = configs or {base_config.model: base_config}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    wanted = [(model, config, row) for model, config in configs.items()
              for row in rows_of(model) if rows is None or row[0] in rows]
    results = []
    for model, model_config, (key, modality, object_mode) in wanted:
        modes = families.get(model).object_modes
        if object_mode not in modes:
            object_mode = modes[0]  # the skeleton row: no object is encoded, any mode does
        config = replace(model_config, modality=modality, object_mode=object_mode)
        run_dir = out_dir / key if model == families.DEFAULT else out_dir / model / key
        done = _finished(run_dir, config)
        if done is None:
            print(f'ablation: training {key} ({modality}, {object_mode}) -> {run_dir}',
                  file=stream, flush=True)
            done = train_fn(data_path, run_dir, config, overwrite=True, **train_kwargs)
        else:
            print(f'ablation: {key} already trained in {run_dir}, reusing it', file=stream)
        last = done['last_metrics'] or {}
        results.append({'row': key, 'model': model, 'modality': modality,
                        'object_mode': object_mode,
                        'mAcc': last.get('mAcc'), 'top1': last.get('top1'),
                        'epoch': last.get('epoch'), 'best': done.get('best_metrics'),
                        'wall_time_s': done.get('wall_time_s'),
                        'checkpoint': done.get('last')})
        # Written after every row, so an interrupted ablation still leaves its table.
        (out_dir / 'table.md').write_text(format_table(results, markdown=True) + '\n')
        (out_dir / 'results.json').write_text(json.dumps(
            {'data': str(data_path), 'config': base_config.to_dict(),
             'configs': {m: c.to_dict() for m, c in configs.items()}, 'rows': results,
             'reported': 'last epoch'}, indent=1) + '\n')
    return results
