"""
Pick the label smoothing settings by measurement: accuracy against delay on a labelled bag.

``python -m skobj_ros.tools.smoothing_sweep BAG`` runs the recognizer core once
over a bag with a ground-truth topic (``make-demo-bag`` writes one), keeps every
window's raw probabilities, then replays them through the core's own
:class:`~skobj_ros.core.smoothing.LabelSmoother` for each ``smoothing_windows``
x ``min_score`` pair -- the smoother is a causal function of the probabilities
and stamps, so this equals running the node once per setting, at the cost of
one inference pass.  Per setting it prints:

* ``end``: windows whose decision equals the label in force at the window's end
  (infer-bag's scoring), ``majority``: ... equals the majority label inside the
  window (the live demo's scoring); an unknown decision counts as wrong;
* ``decided``: windows not unknown, and the accuracy among them;
* ``delay``: for every ground-truth label change, the time from the change to
  the first window ending after it whose decision is the new label (median and
  90th percentile over the changes caught), and the share of changes caught
  before the next change;
* ``switches/min``: how often the published decision changes (the truth changes
  ``truth/min`` times a minute): the flicker smoothing is meant to remove.
"""

import argparse
import json
import sys

import numpy as np

from skobj_ros.core.smoothing import LabelSmoother


def label_changes(timeline):
    """Return ``[(time, label, until)]``: each ground-truth segment's start, label and end."""
    changes = []
    for t, label in timeline:
        if not changes or changes[-1][1] != label:
            changes.append([t, label, None])
    for a, b in zip(changes, changes[1:]):
        a[2] = b[0]
    if changes:
        changes[-1][2] = float('inf')
    return [tuple(c) for c in changes]


def sweep(results, timeline, class_names, windows_list, min_scores, window_sec,
          unknown='unknown'):
    """Return one metrics dict per (smoothing_windows, min_score), results in window order."""
    from skobj_ros.bags.infer import label_at
    from skobj_ros.tools.demo import window_truth
    stamps = np.array([r['stamp'] for r in results])
    probs = np.array([[r['scores'][n] for n in class_names] for r in results])
    end_truth = label_at(timeline, stamps)
    majority = [window_truth(timeline, r['window_start'], r['stamp']) for r in results]
    changes = label_changes(timeline)[1:]  # the first segment has no change to catch
    minutes = (timeline[-1][0] - timeline[0][0]) / 60.0 if timeline else float('nan')
    rows = []
    for k in windows_list:
        for min_score in min_scores:
            smoother = LabelSmoother(class_names, windows=k, min_score=min_score,
                                     unknown_label=unknown, max_gap_sec=window_sec)
            labels = [smoother.update(p, s).label for p, s in zip(probs, stamps)]
            scored = [(gt, lab) for gt, lab in zip(end_truth, labels) if gt is not None]
            maj = [(gt, lab) for gt, lab in zip(majority, labels) if gt is not None]
            decided = [(gt, lab) for gt, lab in scored if lab != unknown]
            delays, caught = [], 0
            for start, label, until in changes:
                after = np.flatnonzero((stamps >= start - 1e-6) & (stamps < until))
                hit = next((i for i in after if labels[i] == label), None)
                if hit is not None:
                    caught += 1
                    delays.append(stamps[hit] - start)
            switches = sum(a != b for a, b in zip(labels, labels[1:]))
            rows.append({
                'smoothing_windows': k, 'min_score': min_score,
                'end_accuracy': float(np.mean([g == p for g, p in scored])),
                'majority_accuracy': float(np.mean([g == p for g, p in maj])),
                'decided': len(decided) / max(1, len(scored)),
                'decided_accuracy': (float(np.mean([g == p for g, p in decided]))
                                     if decided else float('nan')),
                'changes': len(changes), 'caught': caught / max(1, len(changes)),
                'delay_median_s': float(np.median(delays)) if delays else float('nan'),
                'delay_p90_s': float(np.percentile(delays, 90)) if delays else float('nan'),
                'switches_per_min': switches / minutes,
                'truth_changes_per_min': len(changes) / minutes,
            })
    return rows


def format_rows(rows):
    """Return the sweep as a Markdown table."""
    lines = ['| k | min_score | end | majority | decided (acc) | changes caught | '
             'delay median / p90 s | switches/min (truth) |',
             '|--:|--:|--:|--:|--:|--:|--:|--:|']
    for r in rows:
        lines.append(
            f'| {r["smoothing_windows"]} | {r["min_score"]:g} | {100 * r["end_accuracy"]:.1f} | '
            f'{100 * r["majority_accuracy"]:.1f} | {100 * r["decided"]:.0f} % '
            f'({100 * r["decided_accuracy"]:.1f}) | {100 * r["caught"]:.0f} % | '
            f'{r["delay_median_s"]:.1f} / {r["delay_p90_s"]:.1f} | '
            f'{r["switches_per_min"]:.1f} ({r["truth_changes_per_min"]:.1f}) |')
    return '\n'.join(lines)


def main(argv=None):
    """Run the sweep; print a Markdown table (and JSON with ``--json``)."""
    parser = argparse.ArgumentParser(
        prog='python -m skobj_ros.tools.smoothing_sweep',
        description='Accuracy vs delay of label smoothing settings on a labelled bag (one '
                    'inference pass, the core smoother replayed per setting).')
    parser.add_argument('bag', help='bag with skeletons, objects and a ground_truth topic')
    parser.add_argument('--model', help='checkpoint; default: the bundled model')
    parser.add_argument('--windows', default='1,2,3,4,6,8', help='smoothing_windows values')
    parser.add_argument('--min-scores', default='0,0.3,0.5', help='min_score values')
    parser.add_argument('-p', dest='params', action='append', default=[], metavar='NAME:=VALUE',
                        help='recognizer parameter, as infer-bag takes it')
    parser.add_argument('--json', help='also write the rows to this JSON file')
    args = parser.parse_args(argv)
    from skobj_ros.bags.bagio import open_bag
    from skobj_ros.bags.infer import build_recognizer, infer_bag, parse_assignments
    from skobj_ros.bags.infer import resolve_params
    overrides = parse_assignments(args.params)
    if args.model:
        overrides['model_path'] = args.model
    params = resolve_params(overrides)
    params['smoothing_windows'] = 1  # raw probabilities; the sweep smooths them itself
    with open_bag(args.bag) as bag:
        recognizer = build_recognizer(params)
        report = infer_bag(bag, recognizer)
    if not report.ground_truth:
        print('smoothing_sweep: the bag has no ground-truth topic', file=sys.stderr)
        return 2
    rows = sweep(report.results, report.ground_truth, recognizer.meta.class_names,
                 [int(v) for v in args.windows.split(',')],
                 [float(v) for v in args.min_scores.split(',')],
                 recognizer.config.window_sec)
    print(f'{len(report.results)} windows, model {recognizer.checkpoint_id}, '
          f'window {recognizer.config.window_sec:g} s every {recognizer.config.stride_sec:g} s')
    print(format_rows(rows))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == '__main__':
    sys.exit(main())
