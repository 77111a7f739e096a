"""
``import-ikea-asm``: the IKEA ASM release as an annotation pickle, or one scan as a bag.

The command line over :mod:`skobj_ros.datasets.ikea_asm` (the library:
reading the release, choosing the person, the clips, the bag export).
Exit 2 with one line on bad input, leaving nothing at ``--out``.
"""

import sys

from skobj_ros.datasets import ikea_asm_release as rel
from skobj_ros.datasets.annotations import write_annotations
from skobj_ros.datasets.ikea_asm import (BAG_PERSONS, build_dataset, export_bag, LABEL_SETS,
                                         OBJECT_VIEWS, Options, PERSONS)


def build_parser():
    """Return the argparse parser of ``python -m skobj_ros import-ikea-asm``."""
    from skobj_ros.cli import command_parser, renamed
    p = command_parser(
        'import-ikea-asm',
        description='Import the IKEA ASM release: one trimmed clip per action segment and view '
                    '(Keypoint R-CNN skeleton of the worker, or with --persons active the '
                    "official loader's person, + centers of mass of the "
                    'part masks) as an annotation pickle for train/evaluate/ablation, or one '
                    'scan as a bag (--bag) for infer-bag and replay. See docs/ikea-asm.md.')
    p.add_argument('root', help='the release folder (holds indexing_files/, gt_segments.json)')
    p.add_argument('--out', help='annotation pickle to write')
    p.add_argument('--views', nargs='+', default=list(rel.VIEWS), metavar='VIEW',
                   help='camera views to import (default: dev1 dev2 dev3; dev3 = top view)')
    p.add_argument('--object-source', dest='objects', default='gt', metavar='gt|none|PATTERN',
                   help='object masks: the release ground truth (top view), none, or a '
                        'pattern of segmenter COCO files with {root} {furniture} {scan} '
                        '{scan_path} {view}, e.g. "preds/{scan}/{view}.json" (default gt)')
    p.add_argument('--object-views', choices=OBJECT_VIEWS, default='own',
                   help="the paper's options: top = only top-view clips; own = each view "
                        "gets its own view's objects where it has them (default); copy-top = "
                        "every view gets the top view's objects")
    p.add_argument('--labels', choices=LABEL_SETS, default='actions',
                   help='actions = the 33 release classes; verbs = the paper\'s "only verbs" '
                        'classes (12 verbs, NA kept unless --drop-na, "other" dropped)')
    p.add_argument('--drop-na', action='store_true', help='drop NA clips (and the NA class)')
    p.add_argument('--pose-subdir', default=rel.POSE_SUBDIR,
                   help='folder under <view>/predictions/pose2d/ (default keypoint_rcnn)')
    p.add_argument('--pose-scores', choices=rel.SCORE_MAPS, default=rel.SCORE_MAPS[0],
                   help='raw keypoint score -> [0, 1]: logistic (Keypoint R-CNN logits, '
                        'default) or clip (scores already in [0, 1])')
    p.add_argument('--persons', choices=PERSONS, default=PERSONS[0],
                   help="the person a clip holds: worker (the package's rule: the track at the "
                        "parts, as the node's default) or active (the official loader's person "
                        "nearest the image centre: the paper's protocol)")
    p.add_argument('--segments', help='segments json (default ROOT/gt_segments.json)')
    p.add_argument('--segment-end', choices=rel.SEGMENT_ENDS, default=rel.SEGMENT_ENDS[0],
                   help="how a segment's end is meant (default inclusive, as the release's "
                        'writer makes it)')
    p.add_argument('--train-file', default=rel.TRAIN_FILE, help='train split in indexing_files/')
    p.add_argument('--test-file', default=rel.TEST_FILE, help='test split in indexing_files/')
    p.add_argument('--bag', metavar='OUT.mcap', help='write one scan as a bag instead')
    p.add_argument('--scan', metavar='FURNITURE/SCAN', help='the scan of --bag')
    p.add_argument('--view', default=rel.TOP_VIEW, help='the view of --bag (default dev3)')
    p.add_argument('--bag-persons', choices=BAG_PERSONS, default='selected',
                   help='persons in the bag: the person --persons selects (default) or every '
                        'detection')
    p.add_argument('--fps', type=float, default=rel.FPS,
                   help=f"frame rate of the bag stamps (default {rel.FPS:g}, the release's)")
    p.add_argument('--no-progress', '--quiet', dest='quiet', action='store_true',
                   help='no progress bar (there is none either when stderr is no terminal)')
    renamed(p, '--objects', '--object-source', 'objects')
    return p


def format_stats(stats):
    """Return the end-of-run report: counts per reason, skipped first."""
    keys = sorted(stats, key=lambda k: (not k.startswith('skipped'), k))
    return '\n'.join(f'  {k}: {stats[k]}' for k in keys if k not in ('clips', 'frames'))


def main(argv=None):
    """Run ``import-ikea-asm``; exit 2 with one line on bad input, leaving nothing at --out."""
    args = build_parser().parse_args(argv)
    options = Options(
        views=tuple(args.views), objects=args.objects, object_views=args.object_views,
        labels=args.labels, drop_na=args.drop_na, pose_subdir=args.pose_subdir,
        pose_scores=args.pose_scores, segments=args.segments, segment_end=args.segment_end,
        persons=args.persons, train_file=args.train_file, test_file=args.test_file, fps=args.fps,
        progress=not args.quiet)
    from skobj_ros.bags.bagio import BagError
    try:
        if not args.out and not args.bag:
            raise ValueError('nothing to write: give --out OUT.pkl and/or --bag OUT.mcap')
        if args.bag and not args.scan:
            raise ValueError('--bag needs --scan <Furniture>/<scan>')
        if args.out:
            data, stats = build_dataset(args.root, options)
            write_annotations(args.out, data)
            counts = {k: len(v) for k, v in data['split'].items()}
            print(f'wrote {args.out}: {stats["clips"]} clips (train {counts["train"]}, test '
                  f'{counts["test"]}), {len(data["classes"])} classes, views '
                  f'{" ".join(options.views)}, objects {options.objects} / '
                  f'{options.object_views}')
            if format_stats(stats):
                print(format_stats(stats))
        if args.bag:
            frames, stats = export_bag(args.root, options, args.scan, args.view, args.bag,
                                       args.bag_persons)
            print(f'wrote {args.bag}: {args.scan} {args.view}, {frames} frames at '
                  f'{options.fps:g} fps ({frames / options.fps:.1f} s)')
            if format_stats(stats):
                print(format_stats(stats))
    except (rel.ReleaseError, BagError, ValueError) as exc:
        print(f'import-ikea-asm: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
