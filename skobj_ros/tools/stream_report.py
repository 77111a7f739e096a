"""
``python -m skobj_ros stream-report``: how right and how early the recognizer is on streams.

Trimmed-clip accuracy says little about what a user of the node sees: a label
every stride while actions follow each other every few seconds.  This runs
``infer-bag``'s core over labelled bags and prints, per bag and pooled over
all of them, the stream scores of :mod:`skobj_ros.training.metrics` for the
raw and the smoothed (published) decisions: window top-1, segmental
F1@{10,25,50}, edit, delay from a true action start to the first window that
publishes it (median, p90), missed actions and switches per minute against
the truth's.

Without BAG arguments it scores a scene set of
:mod:`skobj_ros.tools.scene_sets` it writes itself: ``--set test`` (the
default, 24 scenes of 60 s nobody chose anything on) or ``--set validation``
(24 others, the one to choose settings and models on), and prints beside
the pooled scores how window top-1 spreads over the scenes (minimum, 10th
percentile, median, and a 95 % bootstrap interval of the pooled top-1 with
the scenes resampled). ``--bag-dir DIR`` keeps the bags there and reuses
them on the next run. The model is loaded and its backend built once; each
bag gets a fresh recognizer over it (so nothing carries over between
bags), and windows go through the network :data:`BATCH` at a time.

``--shifts [NAME[:VALUE] ...]`` scores the same bags once more under each
shift of :mod:`skobj_ros.encoding.shifts` (every one at its default
strength when none is named; ``perturb`` writes each shifted bag, cached
under ``DIR/shifted/``), one row per shift beside the clean row.

``--sweep`` picks the smoothing settings by measurement: each bag is run
once with raw labels, then every ``--modes`` x ``--smoothing-windows`` x
``--switch-scores`` (agree) x ``--evidence-weights`` (task) x
``--min-scores`` setting replays the windows' probabilities through the
core's own :class:`~skobj_ros.core.smoothing.LabelSmoother` (a causal
function of probabilities and stamps, so this equals one node run per
setting at the cost of one inference pass) and one pooled row is printed
per setting, scored by the same metrics.
"""

import json
from pathlib import Path
import sys
import tempfile

from skobj_ros.bags.bagio import BagError, CLOCK_LAG_SEC, open_bag
from skobj_ros.core.params import default

#: Windows classified in one forward pass (the results are the same as one at a time).
BATCH = 16
#: Columns of the text table: (title, key, format); smoothed keys carry the prefix.
COLUMNS = (('top-1 raw', 'window_top1', '{:.1%}'), ('top-1', 'smoothed_window_top1', '{:.1%}'),
           ('F1@10', 'smoothed_f1_10', '{:.2f}'), ('F1@25', 'smoothed_f1_25', '{:.2f}'),
           ('F1@50', 'smoothed_f1_50', '{:.2f}'), ('edit', 'smoothed_edit', '{:.2f}'),
           ('delay', 'smoothed_delay_median_s', '{:.2f} s'),
           ('p90', 'smoothed_delay_p90_s', '{:.2f} s'),
           ('missed', 'smoothed_missed_segments', '{}'),
           ('switch/min', 'smoothed_switches_per_min', '{:.1f}'),
           ('truth/min', 'smoothed_truth_switches_per_min', '{:.1f}'))
#: Columns of the what-comes-next table (docs/anticipation.md).
NEXT_COLUMNS = (('next@1s', 'next_top1_1s', '{:.1%}'), ('top-3@1s', 'next_top3_1s', '{:.1%}'),
                ('next@2s', 'next_top1_2s', '{:.1%}'), ('top-3@2s', 'next_top3_2s', '{:.1%}'),
                ('starts', 'next_points_1s', '{}'), ('next_in MAE', 'next_in_mae_s', '{:.2f} s'),
                ('task@1s', 'task_next_top1_1s', '{:.1%}'),
                ('task@2s', 'task_next_top1_2s', '{:.1%}'),
                ('freq@1s', 'frequent_next_top1_1s', '{:.1%}'),
                ('prior MAE', 'prior_next_in_mae_s', '{:.2f} s'))


def fresh_recognizer(core, **changes):
    """
    Return a new Recognizer over ``core``'s backend, model and task model, ``changes`` applied.

    Building the backend (``auto`` times its engines) costs seconds; a
    fresh recognizer over the built one costs nothing and carries no window,
    smoothing or person history over from the last bag.
    """
    from dataclasses import replace
    from skobj_ros.core.recognizer import Recognizer
    return Recognizer(core.backend, core.meta, core.checkpoint_id, replace(core.config, **changes),
                      task=core.smoother.task)


def score_bag(path, params: dict, lag: float = CLOCK_LAG_SEC, core=None,
              batch: int = BATCH) -> tuple:
    """
    Run a fresh recognizer over one bag; return ``(metrics, counts, results, truth, task)``.

    ``counts`` are the raw and smoothed :func:`~skobj_ros.training.metrics.stream_counts`
    and (``next``) the :func:`~skobj_ros.training.metrics.anticipation_counts`
    that pooling sums, ``truth`` the bag's segments, ``task`` the task model
    the recognizer filtered with (what a sweep replays); ValueError when the
    bag has no ground truth. ``core`` (a Recognizer built from ``params``)
    lends its backend (:func:`fresh_recognizer`), else one is built.
    """
    from skobj_ros.bags.infer import build_recognizer, infer_bag, next_decisions
    from skobj_ros.core.anticipation import baselines
    from skobj_ros.training.metrics import (anticipation_counts, segments_from_timeline,
                                            stream_counts)
    core = build_recognizer(params) if core is None else fresh_recognizer(core)
    with open_bag(path) as bag:
        report = infer_bag(bag, core, lag=lag, batch=batch)
    if not report.ground_truth:
        raise ValueError(f'{path}: no ground-truth topic to score against')
    truth = segments_from_timeline(report.ground_truth)
    step = float(params['stride_sec'])
    counts = {prefix: stream_counts(truth, [(r['stamp'], r[key]) for r in report.results], step)
              for prefix, key in (('', 'label'), ('smoothed_', 'smoothed_label'))}
    counts['next'] = anticipation_counts(truth, next_decisions(report.results),
                                         **baselines(core.smoother.task))
    metrics = {k: v for k, v in report.metrics.items()
               if k not in ('windows', 'top1', 'mean_class_accuracy', 'per_class', 'smoothed')}
    return metrics, counts, report.results, truth, core.smoother.task


def replay_smoothing(results, setting, task=None):
    """
    Return the ``(stamp, label)`` decisions the core smoother makes from ``results``' scores.

    ``setting``: smoothing parameters by their names (``smoothing_mode``, ...;
    the others at the smoother's own defaults), ``task`` the task model.
    """
    from skobj_ros.core.smoothing import keywords, LabelSmoother
    if not results:
        return []
    names = list(results[0]['scores'])
    smoother = LabelSmoother(names, task=task, **keywords(setting))
    return [(r['stamp'], smoother.update([r['scores'][n] for n in names], r['stamp']).label)
            for r in results]


#: A sweep setting's fields, in the order of its tuples.
SETTING_KEYS = ('smoothing_mode', 'smoothing_windows', 'switch_score', 'min_score',
                'evidence_weight', 'switch_ratio', 'switch_margin')


def sweep(runs, settings, step, task=None):
    """
    Return one pooled metrics row per setting (a tuple of :data:`SETTING_KEYS`' values).

    ``runs``: ``[(results, truth)]`` per bag, each run with raw labels;
    ``task``: the task model of the ``task`` mode.
    """
    from skobj_ros.training.metrics import pool_counts, stream_counts
    rows = []
    for setting in settings:
        named = dict(zip(SETTING_KEYS, setting))
        counts = [stream_counts(truth, replay_smoothing(results, named, task), step)
                  for results, truth in runs]
        rows.append({**named, **pool_counts(counts)})
    return rows


def sweep_settings(modes, windows, switch_scores, min_scores, evidence_weights,
                   switch_ratios=(1.0,), switch_margins=(1.0,)):
    """
    Return the settings of a sweep: each mode with the values its rule reads.

    ``agree`` takes every switch score, ``task`` every evidence weight,
    switch ratio and switch margin and no k (it does not read one); the
    others take none.
    """
    out = []
    for m in modes:
        task = m == 'task'
        for k in (windows[:1] if task else windows):
            for w in (switch_scores if m == 'agree' else [1.0]):
                for e in (evidence_weights if task else [1.0]):
                    for r in (switch_ratios if task else [1.0]):
                        for g in (switch_margins if task else [1.0]):
                            out += [(m, k, w, s, e, r, g) for s in min_scores]
    return out


def format_sweep(rows):
    """Return the sweep as a Markdown table (the scores of the published label per setting)."""
    lines = ['| mode | k | switch_score | evidence_weight | switch_ratio | switch_margin | '
             'min_score | window top-1 | F1@25 | F1@50 | edit | delay median / p90 | missed | '
             'switches/min (truth) |',
             '|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|']
    for r in rows:
        def f(key, fmt):
            return 'n/a' if r[key] is None else fmt.format(r[key])
        lines.append(
            f'| {r["smoothing_mode"]} | {r["smoothing_windows"]} | {r["switch_score"]:g} | '
            f'{r["evidence_weight"]:g} | {r["switch_ratio"]:g} | {r["switch_margin"]:g} | '
            f'{r["min_score"]:g} | '
            f'{f("window_top1", "{:.1%}")} | {f("f1_25", "{:.2f}")} | {f("f1_50", "{:.2f}")} | '
            f'{f("edit", "{:.2f}")} | {f("delay_median_s", "{:.2f}")} / '
            f'{f("delay_p90_s", "{:.2f}")} s | {r["missed_segments"]} of {r["segments"]} | '
            f'{f("switches_per_min", "{:.1f}")} ({f("truth_switches_per_min", "{:.1f}")}) |')
    return '\n'.join(lines)


def _values(kind, text):
    """Parse a comma-separated ``--modes`` / ``--smoothing-windows`` / ``--min-scores`` value."""
    try:
        return [kind(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise ValueError(f'{text!r}: expected comma-separated {kind.__name__} values') from None


def pool(counts_per_bag) -> dict:
    """Return the pooled raw, ``smoothed_`` and next-action figures of several bags' counts."""
    from skobj_ros.training.metrics import pool_anticipation, pool_counts
    counts_per_bag = list(counts_per_bag)
    out = {}
    for prefix in ('', 'smoothed_'):
        out.update({prefix + k: v for k, v in pool_counts(c[prefix]
                                                          for c in counts_per_bag).items()})
    out.update(pool_anticipation(c['next'] for c in counts_per_bag))
    return out


def spread(counts_per_bag):
    """
    Return how window top-1 spreads over the bags, raw and smoothed.

    ``{'raw': ..., 'smoothed': ...}``, each
    :func:`~skobj_ros.training.metrics.scene_spread` of the per-bag counts
    (a bag is a scene).
    """
    from skobj_ros.training.metrics import scene_spread
    return {name: scene_spread([c[prefix]['correct'] for c in counts_per_bag],
                               [c[prefix]['windows'] for c in counts_per_bag])
            for name, prefix in (('raw', ''), ('smoothed', 'smoothed_'))}


def format_spread(figures, title='window top-1'):
    """Return one line per decision kind: per-scene min / p10 / median and the interval."""
    lines = []
    for name, label in (('smoothed', 'as published'), ('raw', 'raw')):
        f = figures[name]
        if f['pooled'] is None:
            lines.append(f'{title} {label}: no scored window')
            continue
        lines.append(f'{title} {label} over {f["scenes"]} scenes: min {f["min"]:.1%}, '
                     f'p10 {f["p10"]:.1%}, median {f["median"]:.1%}; pooled {f["pooled"]:.1%} '
                     f'({f["confidence"]:.0%} bootstrap over scenes {f["ci_low"]:.1%}-'
                     f'{f["ci_high"]:.1%})')
    return '\n'.join(lines)


#: Columns of the shifts table: (title, key, format), pooled.
SHIFT_COLUMNS = (('top-1 raw', 'window_top1', '{:.1%}'), ('top-1', 'smoothed_window_top1',
                                                          '{:.1%}'),
                 ('p10 scene', 'p10', '{:.1%}'), ('F1@25', 'smoothed_f1_25', '{:.2f}'),
                 ('F1@50', 'smoothed_f1_50', '{:.2f}'),
                 ('delay', 'smoothed_delay_median_s', '{:.2f} s'),
                 ('missed', 'smoothed_missed_segments', '{}'),
                 ('switch/min', 'smoothed_switches_per_min', '{:.1f}'))


def format_shifts(rows):
    """Return the shifts table: one row per shift (clean first), top-1 against clean's."""
    clean = rows[0]['pooled'].get('smoothed_window_top1')
    width = max(len(r['shift']) for r in rows)
    head = f'{"shift":<{width}}  ' + '  '.join(f'{t:>10}' for t, _, _ in SHIFT_COLUMNS)
    lines = [head + f'  {"vs clean":>9}']
    for r in rows:
        values = dict(r['pooled'], p10=r['spread']['smoothed']['p10'])
        cells = ['n/a' if values.get(k) is None else f.format(values[k])
                 for _, k, f in SHIFT_COLUMNS]
        top1 = values.get('smoothed_window_top1')
        delta = ('' if top1 is None or clean is None or r is rows[0]
                 else f'{100 * (top1 - clean):+.1f} pt')
        lines.append(f'{r["shift"]:<{width}}  ' + '  '.join(f'{c:>10}' for c in cells)
                     + f'  {delta:>9}')
    return '\n'.join(lines)


def shifted_bags(bags, shift, bag_dir, on_bag=None):
    """
    Return ``bags`` as ``shift`` (a Shift) leaves them, written or reused under ``bag_dir``.

    Each bag's shifted copy is ``bag_dir/shifted/<spec>/<name>`` (``:`` made
    ``_``), seeded by the bag's name, so a cached copy equals a fresh one.
    """
    import zlib
    from skobj_ros.bags.perturb import perturb_bag
    folder = Path(bag_dir) / 'shifted' / shift.spec.replace(':', '_')
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for path in bags:
        target = folder / Path(path).name
        if not target.exists():
            perturb_bag(path, target, [shift], seed=zlib.crc32(Path(path).name.encode()))
            if on_bag is not None:
                on_bag(target)
        out.append(target)
    return out


def format_table(rows: list, columns: tuple = COLUMNS) -> str:
    """Return the per-bag and pooled table, smoothed figures unless named raw."""
    def cell(m, key, fmt):
        v = m.get(key)
        return 'n/a' if v is None else fmt.format(v)
    names = [name for name, _ in rows]
    width = max(len(n) for n in names)
    lines = [f'{"bag":<{width}}  ' + '  '.join(f'{t:>10}' for t, _, _ in columns)]
    for name, m in rows:
        line = '  '.join(f'{cell(m, k, f):>10}' for _, k, f in columns)
        lines.append(f'{name:<{width}}  {line}')
    return '\n'.join(lines)


def _score_all(bags, params, core, results_dir=None, quiet=False, tag=''):
    """
    Score every bag with a fresh recognizer over ``core``; return per-bag rows, counts, runs.

    Says each bag on stderr as it is done (``--json`` keeps stdout for the one object).
    """
    per_bag, counts, runs, task = [], [], [], None
    for path in bags:
        metrics, c, results, truth, task = score_bag(path, params, core=core)
        per_bag.append({'bag': Path(path).name, **metrics})
        counts.append(c)
        runs.append((results, truth))
        if results_dir:
            folder = Path(results_dir) / tag if tag else Path(results_dir)
            folder.mkdir(parents=True, exist_ok=True)
            with open(folder / f'{Path(path).stem}.jsonl', 'w') as f:
                f.writelines(json.dumps(r) + '\n' for r in results)
        if not quiet:
            print(f'scored {tag + "/" if tag else ""}{Path(path).name}', file=sys.stderr)
    return per_bag, counts, runs, task


def main(argv=None):
    """Run ``python -m skobj_ros stream-report [BAG...]``; exit 2 with one line on bad input."""
    from skobj_ros.cli import command_parser, renamed
    from skobj_ros.tools import scene_sets
    parser = command_parser(
        'stream-report',
        description='Score the recognizer on labelled streams: window top-1, segmental F1, '
                    'edit, delay to a new action, missed actions and switches per minute, per '
                    'bag and pooled (raw and smoothed), and how top-1 spreads over the scenes. '
                    f'Without BAG: the {scene_sets.SCENES} scenes of a scene set (test by '
                    'default; choose settings on validation).')
    parser.add_argument('bags', nargs='*', metavar='BAG', help='bags with a ground-truth topic')
    parser.add_argument('--model', help='checkpoint (.safetensors); default: the bundled model')
    parser.add_argument('--params-file', help='ROS 2 params file (as the node takes)')
    parser.add_argument('-p', dest='params', action='append', default=[], metavar='NAME:=VALUE',
                        help='recognizer parameter (repeatable), e.g. -p stride_sec:=0.25')
    parser.add_argument('--set', dest='scene_set', choices=scene_sets.SET_NAMES, default='test',
                        help='scene set of the default bags: test (report) or validation '
                             '(choose settings and models)')
    parser.add_argument('--scenes', type=int, default=scene_sets.SCENES,
                        help='use the first N scenes of the set (fewer: a quick look, not a '
                             'figure)')
    parser.add_argument('--seconds', type=float, default=scene_sets.SECONDS,
                        help='length of each default bag')
    parser.add_argument('--bag-dir', help='write the default bags here and reuse them '
                                          '(default: a temporary folder)')
    parser.add_argument('--results', metavar='DIR',
                        help="write each bag's window results (JSON lines) here")
    parser.add_argument('--shifts', nargs='*', metavar='NAME[:VALUE]',
                        help='also score the bags under each of these shifts (perturb; none '
                             'named: every shift at its default), a row each beside clean')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--sweep', action='store_true',
                        help='score every smoothing setting of --modes x --smoothing-windows x '
                             '--min-scores from one raw-label pass (a row each, pooled)')
    parser.add_argument('--modes', default='mean,agree,task',
                        help='smoothing_mode values (--sweep)')
    parser.add_argument('--smoothing-windows', dest='windows', default='1,2,3,4',
                        help='smoothing_windows values (--sweep)')
    renamed(parser, '--windows', '--smoothing-windows', 'windows')
    parser.add_argument('--switch-scores', default='1',
                        help='switch_score values (--sweep; used by agree)')
    parser.add_argument('--evidence-weights', default=f"{default('evidence_weight'):g}",
                        help='evidence_weight values (--sweep; used by task)')
    parser.add_argument('--switch-ratios', default=f"{default('switch_ratio'):g}",
                        help='switch_ratio values (--sweep; used by task)')
    parser.add_argument('--switch-margins', default=f"{default('switch_margin'):g}",
                        help='switch_margin values (--sweep; used by task)')
    parser.add_argument('--min-scores', default='0', help='min_score values (--sweep)')
    args = parser.parse_args(argv)
    from skobj_ros.bags.infer import build_recognizer, resolve_params
    from skobj_ros.core.params import command_overrides
    from skobj_ros.networks.checkpoint import CheckpointError
    try:
        overrides = command_overrides(args.params_file, args.params, model_path=args.model)
        shifts = None
        if args.shifts is not None:
            from skobj_ros.encoding.shifts import parse_shift, SHIFTS
            shifts = [parse_shift(spec) for spec in (args.shifts or SHIFTS)]
            if args.sweep:
                raise ValueError('--shifts and --sweep: one at a time')
        if args.sweep:
            from skobj_ros.core.smoothing import check_settings, keywords
            settings = sweep_settings(_values(str, args.modes), _values(int, args.windows),
                                      _values(float, args.switch_scores),
                                      _values(float, args.min_scores),
                                      _values(float, args.evidence_weights),
                                      _values(float, args.switch_ratios),
                                      _values(float, args.switch_margins))
            why = next(filter(None, (check_settings(unknown_label='unknown',
                                                    **keywords(dict(zip(SETTING_KEYS, s))))
                                     for s in settings)), None)
            if why:
                raise ValueError(why)
            overrides['smoothing_windows'] = 1  # raw labels: the sweep smooths them itself
        params = resolve_params(overrides)
        chosen = None if args.bags else scene_sets.scenes(args.scene_set, args.scenes)
        if not 0 < args.seconds <= 3600:
            raise ValueError(f'--seconds must be in (0, 3600], got {args.seconds:g}')
        with tempfile.TemporaryDirectory() as tmp:
            bag_dir = args.bag_dir or tmp
            bags = args.bags or scene_sets.scene_bags(bag_dir, chosen, args.seconds)
            for path in args.bags:
                open_bag(path).close()  # a bad bag is refused before the model loads
            core = build_recognizer(params)
            per_bag, counts, runs, task = _score_all(bags, params, core, args.results)
            shift_rows = []
            for shift in shifts or ():
                base = fresh_recognizer(core, **shift.params())
                moved = shifted_bags(bags, shift, bag_dir)
                _, c, _, _ = _score_all(moved, params, base, args.results,
                                        tag=shift.spec.replace(':', '_'))
                shift_rows.append({'shift': shift.spec, 'pooled': pool(c), 'spread': spread(c)})
    except (BagError, CheckpointError, ValueError, OSError) as exc:
        print(f'stream-report: {exc}', file=sys.stderr)
        return 2
    keys = ('model_path', 'window_sec', 'stride_sec', 'smoothing_mode', 'smoothing_windows',
            'switch_score', 'evidence_weight', 'switch_ratio', 'switch_margin', 'task_model_path',
            'min_score', 'person_selection', 'keypoint_score_threshold')
    keys = tuple(k for k in keys if k in params)
    scope = ({'scene_set': args.scene_set, 'scenes': len(chosen), 'seconds': args.seconds}
             if chosen else {})
    if args.sweep:
        rows = sweep(runs, settings, float(params['stride_sec']), task)
        fixed = {k: params[k] for k in keys[:3]}
        if args.json:
            print(json.dumps({'settings': fixed, **scope, 'bags': [b['bag'] for b in per_bag],
                              'sweep': rows}))
        else:
            print(', '.join(f'{k} {v!r}' for k, v in fixed.items()) + f', {len(bags)} bags')
            print(format_sweep(rows))
        return 0
    pooled, figures = pool(counts), spread(counts)
    settings = {k: params[k] for k in keys}
    if args.json:
        out = {'settings': settings, **scope, 'model': core.checkpoint_id, 'bags': per_bag,
               'pooled': pooled, 'spread': figures}
        if shifts is not None:
            out['shifts'] = [{'shift': 'clean', 'pooled': pooled, 'spread': figures}] + shift_rows
        print(json.dumps(out))
        return 0
    print(', '.join(f'{k} {v!r}' for k, v in settings.items()) + f', model {core.checkpoint_id}'
          + (f', scene set {args.scene_set} ({len(chosen)} scenes of {args.seconds:g} s)'
             if chosen else ''))
    rows = [(b['bag'], b) for b in per_bag] + [('pooled', pooled)]
    print(format_table(rows))
    print(format_spread(figures))
    print('\nwhat comes next (next_actions at 1 s / 2 s before each true action start; '
          'baselines: the task model on the true action, the most frequent next action, the '
          'duration prior):')
    print(format_table(rows, NEXT_COLUMNS))
    if shifts is not None:
        print()
        print(format_shifts([{'shift': 'clean', 'pooled': pooled, 'spread': figures}]
                            + shift_rows))
    return 0
