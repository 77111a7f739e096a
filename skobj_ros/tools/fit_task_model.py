"""
``python -m skobj_ros fit-task-model``: the station's task model from labelled recordings.

Counts which action follows which and how long each lasts
(:func:`skobj_ros.core.task_model.fit`) in the truth of

* bags with a label topic (``ground_truth`` by default, one label per frame,
  as ``make-demo-bag`` and ``record`` write them), or
* bags with a ``--segments`` CSV (``bag,start_sec,end_sec,label``,
  the file ``make-dataset`` reads), or
* ``--synth N``: N streams of the synthetic LACK program (the bundled file).

and writes ``NAME.task.json`` beside ``--model NAME.safetensors`` (or
``--out``), where the recognizer finds it for ``smoothing_mode:=task`` and for
what comes next (``next_actions``, ``next_in_s``: docs/anticipation.md).
``--label-map`` (the ``label,class`` file ``make-dataset`` reads) turns the
recordings' labels into the model's classes first.
The class names are the checkpoint's (or a ``--classes`` file's); a
label outside them is an error naming the bag. Recordings should be
whole sessions: a transition is counted between consecutive segments.
"""

from collections import defaultdict
import sys

from skobj_ros.core.task_model import (DEFAULT_DEVIATION, fit, save, sidecar_path,
                                       TaskModelError)


def class_names_of(model=None, classes=None):
    """Return the class names of a checkpoint (its metadata, no weights) or a classes file."""
    if classes:
        from skobj_ros.datasets.segments import read_classes
        return read_classes(classes)
    from skobj_ros.networks.checkpoint import read_checkpoint_meta
    return tuple(read_checkpoint_meta(model)[0].class_names)


def bag_recordings(bags: list, labels: str = None, topic: str = None,
                   label_map: str = None) -> tuple:
    """
    Return ``([segments per bag], description)`` from label topics or a segments CSV.

    ``label_map``: a ``label,class`` file applied to every segment (an empty
    class drops it; a label it does not list is a DatasetError naming it).
    """
    recordings, source = _bag_recordings(bags, labels, topic)
    if not label_map:
        return recordings, source
    from skobj_ros.datasets.segments import DatasetError, read_label_map
    mapping = read_label_map(label_map)
    out = []
    for segments in recordings:
        for start, end, label in segments:
            if label not in mapping:
                raise DatasetError(f'label {label!r} at {start:.2f}-{end:.2f} s is not in the '
                                   f'label map {label_map}')
        out.append([(a, b, mapping[lab]) for a, b, lab in segments if mapping[lab]])
    return out, f'{source}, mapped by {label_map}'


def _bag_recordings(bags, labels=None, topic=None):
    from skobj_ros.bags.bagio import open_bag
    from skobj_ros.training.metrics import segments_from_timeline
    if labels:
        from skobj_ros.datasets.segments import bag_names, read_segments_csv
        per_bag = defaultdict(list)
        for seg in read_segments_csv(labels, bag_names(bags)):
            per_bag[seg.bag].append((seg.start, seg.end, seg.label))
        return list(per_bag.values()), f'{len(per_bag)} bags labelled by {labels}'
    out = []
    for path in bags:
        with open_bag(path) as bag:
            roles = bag.pick_roles(ground_truth=topic)
            if not roles.ground_truth:
                raise TaskModelError(f'{path}: no label topic (no topic name ends in '
                                     '"ground_truth"; name one with --ground-truth TOPIC, or '
                                     'give --segments CSV)')
            timeline = [(m.log_ns * 1e-9, str(msg.data))
                        for m, msg in bag.decoded([roles.ground_truth])]
        out.append(segments_from_timeline(timeline))
    return out, f'{len(out)} bags ({topic or "ground_truth"} topic)'


def synth_recordings(count, seed):
    """Return the segments (seconds) of ``count`` synthetic streams seeded ``[seed, i]``."""
    import numpy as np
    from skobj_ros.datasets.synth import ACTIONS, generate_stream
    out = []
    for i in range(count):
        stream_seed, _ = np.random.SeedSequence([int(seed), i]).spawn(2)
        stream = generate_stream(seed=np.random.default_rng(stream_seed))
        fps = float(stream['fps'])
        out.append([(a / fps, b / fps, ACTIONS[int(lab)]) for a, b, lab in stream['segments']])
    return out, f'{count} synthetic LACK streams (seeds [{seed}, 0..{count - 1}])'


def build_parser():
    """Return the argument parser (``--help`` lists the sources of truth)."""
    from skobj_ros.cli import command_parser, renamed
    parser = command_parser('fit-task-model',
                            description="Fit the station's task model (which action follows "
                                        'which, how long each lasts) from labelled recordings.')
    parser.add_argument('bags', nargs='*', metavar='BAG', help='labelled recordings')
    parser.add_argument('--model', help='checkpoint: its class names, and where the file goes')
    parser.add_argument('--classes', help='class names file (one a line) instead of --model')
    parser.add_argument('--out', help="task model file (default: the checkpoint's "
                                      'NAME.task.json)')
    parser.add_argument('--segments', dest='labels',
                        help='segments CSV (bag,start_sec,end_sec,label) of BAGs')
    renamed(parser, '--labels', '--segments', 'labels')
    parser.add_argument('--ground-truth', help='label topic of the BAGs (default: the topic '
                                               'ending in "ground_truth")')
    parser.add_argument('--label-map', help='label,class file turning the labels into the '
                                            "model's classes (as make-dataset reads it)")
    parser.add_argument('--synth', type=int, default=0, metavar='N',
                        help='fit on N synthetic LACK streams instead of bags')
    parser.add_argument('--seed', type=int, default=2000, help='--synth stream seed')
    parser.add_argument('--deviation', type=float, default=DEFAULT_DEVIATION,
                        help='share of each row spread over unscripted next actions, [0, 1]')
    return parser


def main(argv=None):
    """Fit, write and summarize the task model; 2 with a one-line reason on bad input."""
    args = build_parser().parse_args(argv)
    from skobj_ros.bags.bagio import BagError
    from skobj_ros.datasets.segments import DatasetError
    from skobj_ros.networks.checkfile import CheckpointError
    try:
        if not (args.model or args.classes):
            raise TaskModelError('give --model CHECKPOINT (or --classes FILE with --out)')
        out = args.out or (sidecar_path(args.model) if args.model else None)
        if out is None:
            raise TaskModelError('--classes needs --out FILE')
        if bool(args.synth) == bool(args.bags):
            raise TaskModelError('give either labelled BAGs or --synth N')
        names = class_names_of(args.model, args.classes)
        recordings, source = (synth_recordings(args.synth, args.seed) if args.synth else
                              bag_recordings(args.bags, args.labels, args.ground_truth,
                                             args.label_map))
        model = fit(recordings, names, deviation=args.deviation, source=source)
        save(out, model)
    except (TaskModelError, DatasetError, BagError, CheckpointError, OSError) as exc:
        print(f'fit-task-model: {exc}', file=sys.stderr)
        return 2
    rows = model.next_action()
    print(f'{out}: {len(names)} classes from {source}, deviation {model.deviation:g}')
    for i, name in enumerate(names):
        nxt = names[int(rows[i].argmax())]
        print(f'  {name}: {model.mean_duration_s[i]:.2f} s, then most likely {nxt} '
              f'({rows[i].max():.0%})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
