"""
``bench``: how fast the recognizer runs here, against baselines of the same run.

The command line over :func:`skobj_ros.bench.runner.run_bench` (the
sections, their figures and the table): one table on stdout, ``--json``
adds a last line with one JSON object; progress goes to stderr.
"""

import json
import sys

from skobj_ros.bench.runner import run_bench, SECTIONS, table
from skobj_ros.cli import command_parser


def build_parser():
    """Return the argparse parser of ``python -m skobj_ros bench``."""
    parser = command_parser(
        'bench',
        description='Benchmark inference backends, the encoder, the online node and infer-bag '
                    'against baselines measured in the same run.')
    parser.add_argument('--json', action='store_true', help='end with one JSON line')
    parser.add_argument('--quick', action='store_true',
                        help='fewer windows, 15 s online, no torch.compile, bag with auto only')
    parser.add_argument('--model', help='checkpoint (default: bundled model, else random)')
    parser.add_argument('--threads', type=int, default=0, help='torch threads (0 = default)')
    parser.add_argument('--windows', type=int, help='windows for bf16/fp32 agreement')
    parser.add_argument('--online-seconds', type=float, help='online stream length')
    parser.add_argument('--skip', default='',
                        help='comma list of sections to skip: ' + ','.join(SECTIONS))
    parser.add_argument('--only', default='',
                        help='comma list of the only sections to run (the rest are skipped)')
    return parser


def main(argv=None):
    """Run the benchmark; print the table (and the JSON line); return 0."""
    args = build_parser().parse_args(argv)
    skip = {s.strip() for s in args.skip.split(',') if s.strip()}
    only = {s.strip() for s in args.only.split(',') if s.strip()}
    try:
        report = run_bench(args.model, args.threads, args.quick, args.windows,
                           args.online_seconds, skip, only)
    except ValueError as exc:  # an unknown section: before anything ran
        print(f'bench: {exc}', file=sys.stderr)
        return 2
    try:
        print(table(report))
    except Exception as exc:  # noqa: BLE001 - the figures (JSON line) must not be lost
        print(f'bench: the table failed ({type(exc).__name__}: {exc}); the JSON has every figure')
    print(f'(total {report["total_s"]} s; command: python -m skobj_ros bench '
          f'{" ".join(argv if argv is not None else sys.argv[1:])})')
    if args.json:
        print(json.dumps(report, sort_keys=True, default=str))
    return 0


if __name__ == '__main__':
    sys.exit(main())
