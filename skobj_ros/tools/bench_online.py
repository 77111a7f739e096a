"""
The online benchmark's process: the recognizer over DDS in this process, one JSON line.

:func:`skobj_ros.bench.online.run_fresh` starts it (``python -m
skobj_ros.tools.bench_online MODEL``), so each run starts cold.
"""

import argparse
import json
import sys

from skobj_ros.bench.online import run_online


def main(argv=None):
    """Run the online benchmark in this process; print its figures as one JSON line."""
    parser = argparse.ArgumentParser(prog='python -m skobj_ros.tools.bench_online')
    parser.add_argument('model')
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--threads', type=int, default=0)
    parser.add_argument('--cameras', default='', help='comma list of camera namespaces')
    parser.add_argument('--stride', type=float, default=0.2)
    parser.add_argument('--no-retain', action='store_true',
                        help='leave malloc as it is (the recognizer main retains freed memory)')
    args = parser.parse_args(argv)
    if not args.no_retain:
        from skobj_ros.backends import retain_freed_memory
        retain_freed_memory()  # as the recognizer's main does
    figures = run_online(args.model, seconds=args.seconds, num_threads=args.threads,
                         log=lambda text: print(text, file=sys.stderr, flush=True),
                         cameras=[c for c in args.cameras.split(',') if c], stride=args.stride)
    print(json.dumps(figures))
    return 0


if __name__ == '__main__':
    sys.exit(main())
