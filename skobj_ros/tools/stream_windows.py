"""
``stream-windows``: windows cut from synthetic continuous streams, added to a data set.

The command line over
:func:`skobj_ros.datasets.stream_windows.add_stream_windows`.
"""

from pathlib import Path
import sys

import numpy as np
from skobj_ros.cli import command_parser
from skobj_ros.datasets.annotations import load_annotations, save_annotations
from skobj_ros.datasets.stream_windows import add_stream_windows, LABELS


def main(argv=None):
    """Append stream windows to an annotation pickle's training split."""
    parser = command_parser(
        'stream-windows',
        description='Append windows cut from synthetic continuous streams (labelled by their '
                    'majority or their last frame) to a split of a synth annotation pickle.')
    parser.add_argument('--data', required=True, help='input pickle (written by synth)')
    parser.add_argument('--out', required=True, help='output pickle')
    parser.add_argument('--windows', type=int, required=True, help='windows to add')
    parser.add_argument('--seed', type=int, required=True, help='stream seed base')
    parser.add_argument('--window-sec', type=float, default=2.0)
    parser.add_argument('--label', choices=LABELS, default='majority',
                        help='window label: its majority (default) or the action at its end')
    parser.add_argument('--randomization', choices=('demo', 'wide'), default='demo',
                        help="the streams' randomization: demo (the demo's) or wide (worker, "
                             'camera all around the bench, estimator styles widened)')
    parser.add_argument('--per-stream', type=int, default=16,
                        help='windows cut from each stream (fewer: more streams, more scenes)')
    parser.add_argument('--split', default='train',
                        help='split the windows join (test: a stream validation set for '
                             'evaluate)')
    args = parser.parse_args(argv)
    data = add_stream_windows(load_annotations(args.data), args.windows, args.seed,
                              args.window_sec, args.split, args.label, args.randomization,
                              args.per_stream)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    save_annotations(args.out, data)
    labels = [a['label'] for a in data['annotations'][-args.windows:]]
    counts = np.bincount(labels, minlength=len(data['classes']))
    print(' '.join(f'{c}:{n}' for c, n in zip(data['classes'], counts)))
    print(f'wrote {args.out}: {args.windows} stream windows added to {args.split}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
