"""``python -m skobj_ros infer-bag``: the command line of offline bag inference."""

import json
from pathlib import Path
import sys

from skobj_ros.bags.locate import BagError, resolve_bag_path
from skobj_ros.core.params import check_overrides, command_overrides, resolve

#: What --out may be called: it gets JSON lines (a bag is read here, never written).
OUT_SUFFIXES = ('.jsonl', '.ndjson', '.json')


def build_parser():
    """Return the argparse parser of ``python -m skobj_ros infer-bag``."""
    from skobj_ros.cli import command_parser
    parser = command_parser(
        'infer-bag',
        description='Run the recognizer core over a recorded bag without DDS, as fast as the '
                    'CPU allows; one action_result JSON line per window. With a ground-truth '
                    "topic, print top-1 and mAcc. Exit 2: bad bag or setting; 3: the truth's "
                    "labels are not the model's classes (results written).")
    parser.add_argument('bag', help='rosbag2 folder, or an .mcap / .db3 file')
    parser.add_argument('--model', help='checkpoint (.safetensors); default: the bundled model')
    parser.add_argument('--out', help='JSON-lines output file, ' + ' / '.join(OUT_SUFFIXES)
                        + ' (default: standard output)')
    parser.add_argument('--backend', help='inference backend (as the node parameter)')
    parser.add_argument('--skeletons', help='skeleton topic (default: the one ending in '
                                            '"skeletons")')
    parser.add_argument('--objects', help='object topic (default: the one ending in "objects")')
    parser.add_argument('--ground-truth', help='std_msgs/String label topic (default: the one '
                                               'ending in "ground_truth")')
    parser.add_argument('--params-file', help='ROS 2 params file (as the node takes)')
    parser.add_argument('-p', dest='params', action='append', default=[], metavar='NAME:=VALUE',
                        help='recognizer parameter (repeatable), e.g. -p stride_sec:=0.25')
    parser.add_argument('--segments', metavar='CSV',
                        help='truth as a bag,start_sec,end_sec,label file (as make-dataset '
                             "reads it; this bag's rows) instead of a ground-truth topic")
    parser.add_argument('--metrics-json', metavar='FILE',
                        help='with ground truth: write the scores (top-1, mAcc, segment '
                             'metrics raw and smoothed_) to FILE as one JSON object')
    parser.add_argument('--no-progress', '--quiet', dest='quiet', action='store_true',
                        help='no progress bar (there is none either when stderr is no terminal)')
    parser.add_argument('--lag', type=float, default=None,
                        help='delivery lead of replay --clock, bag seconds (match the replay; '
                             "default: the replayer's own)")
    return parser


def check_out(path):
    """Raise ValueError unless ``path`` (--out) can take the JSON lines."""
    if path is None:
        return
    path = Path(path)
    if path.suffix.lower() not in OUT_SUFFIXES:
        raise ValueError(f'--out {path}: the output is JSON lines: name it '
                         f'{" / ".join("*" + s for s in OUT_SUFFIXES)}')
    if path.is_dir():
        raise ValueError(f'--out {path}: is a directory')
    if not path.parent.is_dir():
        raise ValueError(f'--out {path}: no such directory {path.parent}')


def main(argv=None):
    """Run ``python -m skobj_ros infer-bag``; exit 2 with one line on a bad bag or setting."""
    args = build_parser().parse_args(argv)
    try:
        # Everything a typo can break is checked before torch is imported (seconds).
        overrides = command_overrides(args.params_file, args.params, model_path=args.model,
                                      backend=args.backend)
        params = resolve(overrides)
        reason = check_overrides({'model_path': params['model_path']})
        if reason:
            raise ValueError(reason)
        check_out(args.out)
        resolve_bag_path(args.bag)
        segments = read_truth_segments(args.segments, args.bag) if args.segments else None
        # Only now the heavy part: rosbags and numpy here, torch with the model.
        from skobj_ros.bags.bagio import CLOCK_LAG_SEC, open_bag
        from skobj_ros.bags.infer import build_recognizer, infer_bag
        from skobj_ros.core.memory import retain_freed_memory
        retain_freed_memory()  # the command owns its process (see the function)
        lag = CLOCK_LAG_SEC if args.lag is None else args.lag
        with open_bag(args.bag) as bag:
            if bag.recovered:
                print(f'infer-bag: {bag.recovered}', file=sys.stderr)
            roles = bag.pick_roles(args.skeletons, args.objects, args.ground_truth)
            from skobj_ros.networks.checkpoint import CheckpointError
            try:
                recognizer = build_recognizer(params)
            except CheckpointError as exc:
                raise ValueError(str(exc)) from None
            out = open(args.out, 'w') if args.out else sys.stdout
            try:
                from skobj_ros.progress import progress
                report = infer_bag(bag, recognizer, roles, lag=lag, wrap=lambda it, n: progress(
                    it, total=n, desc='infer-bag', unit='msg', quiet=args.quiet),
                                   on_result=lambda r: out.write(json.dumps(r) + '\n'),
                                   segments=segments)
            finally:
                if args.out:
                    out.close()
    except (BagError, ValueError) as exc:
        print(f'infer-bag: {exc}', file=sys.stderr)
        return 2
    if segments is not None and report.truth_source == 'segments':
        report.truth_source = f'{args.segments} ({len(segments)} segments)'
    summary = sys.stdout if args.out else sys.stderr
    print(format_summary(report), file=summary)
    mismatch = label_mismatch(report)
    if mismatch:
        print(f'infer-bag: {mismatch}', file=sys.stderr)
    if args.metrics_json:
        with open(args.metrics_json, 'w') as f:
            metrics = dict(report.metrics or {})
            if mismatch:
                metrics['truth_labels_not_classes'] = report.unknown_labels
            json.dump(metrics, f, indent=1)
            f.write('\n')
    return EXIT_LABEL_MISMATCH if mismatch else 0


#: infer-bag's exit code when the truth's labels are not the model's classes (results written).
EXIT_LABEL_MISMATCH = 3


def label_mismatch(report):
    """
    Return the one line saying the truth's labels are not the model's classes, or None.

    No truth label a class: nothing was scored (every window would be wrong).
    Some: the scores printed count those labels' windows as wrong.  Both
    name the fix: truth in the model's class names, or the model trained on
    these labels.
    """
    unknown = report.unknown_labels
    if report.metrics is None or not unknown:
        return None
    n, total = len(unknown), len(report.truth_labels)
    classes = ', '.join(repr(c) for c in report.classes[:4]) + (
        ', ...' if len(report.classes) > 4 else '')
    fix = ("give the truth in the model's class names (--segments CSV, e.g. from make-dataset "
           'BAG --segments-from-topic TOPIC --label-map MAP.csv --export-segments CSV) or the '
           'model trained on these labels (--model)')
    if n == total:
        return (f'not scored: the truth ({report.truth_source}) has {total} labels (e.g. '
                f'{unknown[0]!r}), none of them a class of this model ({len(report.classes)} '
                f'classes: {classes}); {fix}')
    return (f'{n} of the {total} truth labels ({report.truth_source}) are not classes of this '
            f'model (e.g. {unknown[0]!r}; classes: {classes}): their windows count as wrong; '
            f'{fix}')


def read_truth_segments(csv_path, bag):
    """
    Return ``bag``'s ``(start_s, end_s, label)`` rows of a segments CSV; ValueError if none.

    The file may be a whole cell's (make-dataset's): rows of other bags are
    checked the same way and left out.
    """
    import csv
    from skobj_ros.datasets.segments import bag_name, read_segments_csv
    try:
        with open(csv_path, encoding='utf-8-sig', newline='') as f:
            named = {row[0].strip() for row in csv.reader(f) if row and row[0].strip()}
    except OSError:
        named = set()  # read_segments_csv says why
    names = {bag_name(value): value for value in named}
    names[bag_name(bag)] = bag
    rows = [s for s in read_segments_csv(csv_path, names) if s.bag == bag_name(bag)]
    if not rows:
        raise ValueError(f'--segments {csv_path}: no row names the bag {bag_name(bag)!r}')
    return [(s.start, s.end, s.label) for s in rows]


def format_summary(report):
    """Return the human-readable lines printed after a run."""
    n = len(report.results)
    rate = n / report.seconds if report.seconds > 0 else float('inf')
    lines = [f'{n} windows from {report.messages["skeletons"]} skeleton and '
             f'{report.messages["objects"]} object messages in {report.seconds:.2f} s '
             f'({rate:.1f} windows/s); skeletons {report.roles.skeletons}, objects '
             f'{report.roles.objects or "none"}']
    if report.rejected:
        lines.append('rejected messages: ' + ', '.join(
            f'{role}/{reason} {count}'
            for (role, reason), count in sorted(report.rejected.items())))
    m = report.metrics
    if m is not None and len(report.unknown_labels) < len(report.truth_labels):
        lines.append(f'ground truth {report.truth_source}: top-1 {100 * m["top1"]:.1f} %, '
                     f'mAcc {100 * m["mean_class_accuracy"]:.1f} % over {len(m["per_class"])} '
                     f'classes ({m["windows"]} windows)')
        sm = m.get('smoothed')
        if sm is not None:
            lines.append(f'smoothed (what action publishes): top-1 {100 * sm["top1"]:.1f} %, '
                         f'mAcc {100 * sm["mean_class_accuracy"]:.1f} %')
        if m.get('segments') is not None:
            lines.append(format_stream_line(m, ''))
            lines.append(format_stream_line(m, 'smoothed_'))
        if 'next_in_mae_s' in m:
            lines.append(format_next_line(m))
    return '\n'.join(lines)


def format_stream_line(m, prefix):
    """Return one line of the segment metrics in ``m`` (``prefix`` '' raw, 'smoothed_')."""
    def num(key, fmt='.2f', unit=''):
        v = m.get(prefix + key)
        return 'n/a' if v is None else f'{v:{fmt}}{unit}'
    return (f'{"smoothed" if prefix else "raw"} stream: F1@10/25/50 {num("f1_10")}/'
            f'{num("f1_25")}/{num("f1_50")}, edit {num("edit")}, delay median '
            f'{num("delay_median_s", unit=" s")} p90 {num("delay_p90_s", unit=" s")}, missed '
            f'{m.get(prefix + "missed_segments")} of {m.get(prefix + "segments")} segments, '
            f'switches {num("switches_per_min", ".1f")}/min (truth '
            f'{num("truth_switches_per_min", ".1f")})')


def format_next_line(m: dict) -> str:
    """Return the line of the next-action scores in ``m`` and their baselines."""
    def pct(key):
        v = m.get(key)
        return 'n/a' if v is None else f'{100 * v:.1f}'

    def pair(prefix, h):
        return f'{pct(f"{prefix}next_top1_{h}s")}/{pct(f"{prefix}next_top3_{h}s")} %'

    def sec(key):
        v = m.get(key)
        return 'n/a' if v is None else f'{v:.2f} s'
    return (f'next action top-1/top-3: 1 s before a true start {pair("", 1)} '
            f'({m["next_points_1s"]} starts), 2 s before {pair("", 2)} '
            f'({m["next_points_2s"]}); next_in_s error {sec("next_in_mae_s")} over '
            f'{m["next_in_windows"]} windows | baselines: the task model on the true action '
            f'{pair("task_", 1)}, {pair("task_", 2)}; the most frequent next action '
            f'{pair("frequent_", 1)}, {pair("frequent_", 2)}; the duration prior '
            f'{sec("prior_next_in_mae_s")}')
