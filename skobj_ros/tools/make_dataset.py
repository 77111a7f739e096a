"""
``make-dataset``: bags of your own cell and their labels -> the annotation pickle.

The command line over :mod:`skobj_ros.datasets.make_dataset` (the library:
reading the bags, cutting segments and windows, the splits).  Exit 2 with
one line on bad input, leaving nothing at ``--out``.
"""

from pathlib import Path
import sys

from skobj_ros.core.persons import DEFAULT_SELECTION, PERSON_SELECTIONS
from skobj_ros.datasets.make_dataset import (build_dataset, format_report, Labels, Options,
                                             parse_windows)
from skobj_ros.datasets.segments import DatasetError, write_segments_csv


def build_parser():
    """Return the argparse parser of ``python -m skobj_ros make-dataset``."""
    from skobj_ros.cli import command_parser, renamed
    from skobj_ros.core.params import default
    p = command_parser(
        'make-dataset',
        description='Turn recorded bags of your own cell and their labels (a segments CSV or a '
                    'label topic) into the annotation pickle train / evaluate read. See '
                    'docs/your-own-cell.md.')
    p.add_argument('bags', nargs='+', metavar='BAG', help='rosbag2 folders or .mcap/.db3 files')
    p.add_argument('--out', help='annotation pickle to write')
    p.add_argument('--export-segments', metavar='CSV',
                   help='also write the segments used (after --label-map) as a segments CSV: '
                        'a label topic turned into a file to correct, or to score with')
    p.add_argument('--segments', metavar='SEGMENTS.csv',
                   help='labels: header bag,start_sec,end_sec,label (seconds from each bag '
                        'first skeletons stamp, end exclusive)')
    p.add_argument('--segments-from-topic', metavar='TOPIC',
                   help='labels from a std_msgs/String topic of each bag (e.g. /ground_truth)')
    p.add_argument('--label-map', metavar='MAP.csv',
                   help='label,class rows merging or renaming labels (an empty class drops '
                        'the label); every label used must be listed, and a class within 2 '
                        'edits of another (or differing only in case or spacing) is refused')
    p.add_argument('--allow-similar-classes', action='store_true',
                   help='keep label-map classes that look like typos of one another')
    p.add_argument('--classes', metavar='FILE', help='class names, one a line, in this order '
                                                     '(default: the sorted labels)')
    p.add_argument('--online-windows', dest='windows', metavar='WINDOW_SEC:STRIDE_SEC',
                   help='also cut the windows online recognition sees, e.g. 2:0.5 '
                        '(labelled by the action at the end of the window)')
    p.add_argument('--split', metavar='test=BAG,...', help='the test bags')
    p.add_argument('--test-fraction', type=float, metavar='F',
                   help='this fraction of the bags (seeded by --seed) is the test split')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--cameras', metavar='CAM,...',
                   help='multi-camera bags: read <cam>/skeletons and <cam>/objects of each '
                        'camera and keep the clips of every view')
    p.add_argument('--skeletons', help='skeleton topic (default: the one ending in "skeletons")')
    p.add_argument('--objects', help='object topic (default: the one ending in "objects")')
    p.add_argument('--min-frames', type=int, default=default('min_frames'),
                   help='drop segments and windows with fewer skeleton frames (default: the '
                        "node's min_frames)")
    p.add_argument('--persons', choices=PERSON_SELECTIONS, default=DEFAULT_SELECTION,
                   help="the worker (the node's default rule: the track at the parts, held over "
                        'the window), all persons (up to --max-persons tracks) or each '
                        "frame's active person (IKEA ASM's rule); recorded in the data and so "
                        'in the model (person_selection auto)')
    p.add_argument('--keypoint-score-threshold', type=float,
                   default=default('keypoint_score_threshold'),
                   help="joints scored below this do not count for the worker rule (the node's "
                        'parameter)')
    p.add_argument('--max-persons', type=int, default=default('max_persons'))
    p.add_argument('--sync-slop', type=float, default=default('sync_slop'))
    p.add_argument('--image-width', type=int, default=default('image_width'))
    p.add_argument('--image-height', type=int, default=default('image_height'))
    renamed(p, '--windows', '--online-windows', 'windows')
    return p


def main(argv=None):
    """Run ``make-dataset``; exit 2 with one line on bad input, leaving nothing at --out."""
    args = build_parser().parse_args(argv)
    from skobj_ros.bags.bagio import BagError
    from skobj_ros.datasets.annotations import write_annotations
    try:
        if not args.out and not args.export_segments:
            raise DatasetError('nothing to write: give --out OUT.pkl and/or --export-segments '
                               'CSV')
        if args.out and Path(args.out).is_dir():
            raise DatasetError(f'--out {args.out} is a folder')
        cameras = tuple(c.strip() for c in args.cameras.split(',') if c.strip()) \
            if args.cameras else ()
        if cameras and (args.skeletons or args.objects):
            raise DatasetError('--cameras picks <cam>/skeletons itself; leave out --skeletons '
                               '/ --objects')
        options = Options(
            windows=parse_windows(args.windows) if args.windows else None,
            min_frames=args.min_frames, person_selection=args.persons,
            keypoint_score_threshold=args.keypoint_score_threshold,
            max_persons=args.max_persons, sync_slop=args.sync_slop,
            image_width=args.image_width, image_height=args.image_height, cameras=cameras,
            skeletons=args.skeletons, objects=args.objects)
        labels = Labels(csv=args.segments, topic=args.segments_from_topic,
                        classes=args.classes, label_map=args.label_map,
                        allow_similar=args.allow_similar_classes)
        data, stats, by_bag = build_dataset(args.bags, options, labels, args.split,
                                            args.test_fraction, args.seed)
        if args.out:
            write_annotations(args.out, data)
        if args.export_segments:
            write_segments_csv(args.export_segments,
                               [s for segs in by_bag.values() for s in segs])
    except (DatasetError, BagError, ValueError) as exc:
        print(f'make-dataset: {exc}', file=sys.stderr)
        return 2
    if args.export_segments:
        print(f'wrote {args.export_segments}: {sum(len(v) for v in by_bag.values())} segments')
    if args.out:
        print(f'wrote {args.out}: {stats["clips"]} clips from {len(args.bags)} bags, '
              f'{len(data["classes"])} classes ({", ".join(data["classes"])}), persons '
              f'{options.person_selection}')
        print(format_report(data, stats))
    return 0


if __name__ == '__main__':
    sys.exit(main())
