"""
``perturb``: a copy of a bag as a real camera pipeline would have delivered it.

The command line over :func:`skobj_ros.bags.perturb.perturb_bag` and the
shifts of :mod:`skobj_ros.encoding.shifts`.
"""

import argparse
import sys

from skobj_ros.bags.bagio import BagError, open_bag
from skobj_ros.bags.perturb import perturb_bag


def _formatter():
    from skobj_ros.cli import HelpFormatter

    class Formatter(HelpFormatter, argparse.RawDescriptionHelpFormatter):
        """The package's help (defaults shown) with the one-line-per-shift list kept as written."""

    return Formatter


def main(argv=None):
    """Run ``python -m skobj_ros perturb BAG --shift NAME[:VALUE] ... --out OUT``."""
    from skobj_ros.cli import command_parser
    from skobj_ros.encoding.shifts import help_lines, parse_shift
    parser = command_parser(
        'perturb', formatter_class=_formatter(),
        description='Write a copy of a bag as a real camera pipeline would have delivered it:\n'
                    'pose noise, missed or low-score joints, bystanders, co-workers, missed or\n'
                    'false objects, another frame rate or camera. The ground truth and the\n'
                    'other topics are copied untouched.',
        epilog='shifts (NAME[:VALUE], applied in the order given):\n'
               + '\n'.join('  ' + line for line in help_lines()))
    parser.add_argument('bag', metavar='BAG', help='a bag with skeletons (objects optional)')
    parser.add_argument('--shift', action='append', required=True, metavar='NAME[:VALUE]',
                        help='a shift (repeatable; see the list below)')
    parser.add_argument('--out', required=True, help='output: a .mcap file or a new folder')
    parser.add_argument('--seed', type=int, default=0, help='seed of every random draw')
    parser.add_argument('--skeletons', help='skeleton topic (default: the one ending in '
                                            '"skeletons")')
    parser.add_argument('--objects', help='object topic (default: the one ending in "objects")')
    parser.add_argument('--image-width', type=int, default=1920,
                        help='the camera image the bag was recorded at')
    parser.add_argument('--image-height', type=int, default=1080)
    args = parser.parse_args(argv)
    try:
        shifts = [parse_shift(spec) for spec in args.shift]
        if not (0 < args.image_width <= 100000 and 0 < args.image_height <= 100000):
            raise ValueError('--image-width / --image-height must be in [1, 100000]')
        with open_bag(args.bag) as bag:
            roles = bag.pick_roles(args.skeletons, args.objects)
        frames, rejected, left_out = perturb_bag(
            args.bag, args.out, shifts, args.seed, roles, (args.image_width, args.image_height))
    except (BagError, ValueError) as exc:
        print(f'perturb: {exc}', file=sys.stderr)
        return 2
    needs = {k: v for s in shifts for k, v in s.params().items()}
    print(f'wrote {args.out}: {frames} skeleton frames, shifts '
          f'{" ".join(s.spec for s in shifts)} (seed {args.seed})')
    if rejected:
        print(f'  {rejected} messages the node would reject were left out')
    if left_out:
        print(f'  not copied (not a ROS 2 Jazzy layout): {", ".join(left_out)}')
    if needs:
        print('  run the recognizer with ' + ' '.join(f'-p {k}:={v}' for k, v in needs.items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
