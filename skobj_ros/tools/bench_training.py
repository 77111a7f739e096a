"""
The bench's ``training`` section in a fresh Python process; prints one JSON line.

A process of its own because the DataLoader's workers are forked: forked
from the bench, which has loaded OpenVINO and ONNX Runtime (their thread
pools) in the sections before, they can start holding a lock no thread
will release and wait forever.  A fresh interpreter forks them as
``train --workers N`` does.
"""

import argparse
import json
import sys
from typing import Optional, Sequence


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run :func:`~skobj_ros.bench.training.bench_training`; print its figures as JSON."""
    parser = argparse.ArgumentParser(prog='python -m skobj_ros.tools.bench_training')
    parser.add_argument('--threads', type=int, default=2)
    parser.add_argument('--quick', action='store_true')
    args = parser.parse_args(argv)
    from skobj_ros.bench.training import bench_training
    figures = bench_training(quick=args.quick, threads=args.threads,
                             log=lambda line: print(line, file=sys.stderr, flush=True))
    print(json.dumps(figures))
    return 0


if __name__ == '__main__':
    sys.exit(main())
