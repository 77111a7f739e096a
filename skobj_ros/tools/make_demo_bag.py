"""
``make-demo-bag``: the synthetic demo bag (skeletons, objects, ground truth).

The command line over :func:`skobj_ros.bags.demo_bag.make_demo_bag`.
"""

from pathlib import Path
import sys

from skobj_ros.bags.bagio import BagError
from skobj_ros.bags.demo_bag import make_demo_bag


def main(argv=None):
    """Run ``python -m skobj_ros make-demo-bag --out OUT.mcap``."""
    from skobj_ros.cli import aliased_argument, command_parser, positional_alias
    parser = command_parser(
        'make-demo-bag',
        description='Write a demo bag (MCAP) of the synthetic assembly stream: skeletons, '
                    'objects and a ground_truth label topic.')
    aliased_argument(parser, 'path', text='output: a file ending in .mcap, or a new folder')
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--view', choices=('top', 'front', 'side'),
                        help='write this camera of demo --num-cameras 3 (default: the '
                             "stream's own)")
    parser.add_argument('--speed', type=float,
                        help="the worker's pace (1 = the generator's middle; needs --view): a "
                             "scene of stream-report's sets, filmed by one camera of that kind")
    args = parser.parse_args(argv)
    args.out = positional_alias(parser, args, 'path')
    try:
        frames, used = make_demo_bag(args.out, seconds=args.seconds, seed=args.seed,
                                     view=args.view, speed=args.speed)
    except (BagError, ValueError) as exc:
        print(f'make-demo-bag: {exc}', file=sys.stderr)
        return 2
    size = sum(p.stat().st_size for p in Path(args.out).rglob('*')) if Path(args.out).is_dir() \
        else Path(args.out).stat().st_size
    print(f'wrote {args.out}: {frames} frames, {len(used)} labels, {size / 1e6:.2f} MB')
    return 0
