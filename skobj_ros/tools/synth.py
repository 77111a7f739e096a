"""``python -m skobj_ros synth``: generate a data set and print its counts."""

from pathlib import Path
import sys
import time

import numpy as np
from skobj_ros.datasets.annotations import save_annotations
from skobj_ros.datasets.synth.clips import generate_dataset
from skobj_ros.datasets.synth.common import FPS


# command line

def summarize(data):
    """Return a text table of clip counts per class and split."""
    by_dir = {a['frame_dir']: a['label'] for a in data['annotations']}
    classes = data['classes']
    counts = {name: np.bincount([by_dir[f] for f in dirs], minlength=len(classes))
              for name, dirs in data['split'].items()}
    width = max(len(c) for c in classes)
    names = list(counts)
    lines = [f'{"class":{width}s} ' + ' '.join(f'{n:>6s}' for n in names)]
    for k, c in enumerate(classes):
        lines.append(f'{c:{width}s} ' + ' '.join(f'{counts[n][k]:6d}' for n in names))
    lines.append(f'{"total":{width}s} ' + ' '.join(f'{counts[n].sum():6d}' for n in names))
    return '\n'.join(lines)


def main(argv=None):
    """Generate an annotation file: ``python -m skobj_ros synth --out data/synth.pkl``."""
    from skobj_ros.cli import command_parser
    parser = command_parser(
        'synth',
        description='Generate synthetic IKEA-ASM-like 2D assembly clips (skeletons + '
                    'object centers) as a PYSKL annotation pickle.')
    parser.add_argument('--out', default='data/synth.pkl', help='output pickle path')
    parser.add_argument('--train', type=int, default=1400, help='number of training clips')
    parser.add_argument('--test', type=int, default=600, help='number of test clips')
    parser.add_argument('--seed', type=int, default=0, help='master seed')
    parser.add_argument('--train-subjects', type=int, default=10,
                        help='distinct subjects in the training split')
    parser.add_argument('--test-subjects', type=int, default=5,
                        help='distinct subjects in the test split (disjoint from train)')
    parser.add_argument('--fps', type=int, default=FPS, help='frame rate')
    parser.add_argument('--bystander-prob', type=float,
                        help='probability of a bystander in a clip (default: the '
                             "randomization's, 0.07 for demo)")
    parser.add_argument('--randomization', choices=('demo', 'wide'), default='demo',
                        help="how widely clips vary: demo (the demo's) or wide (cameras all "
                             'around the bench, slower and faster workers, body sizes, '
                             'always-17 estimators, bystanders, walkers, co-workers)')
    parser.add_argument('--no-progress', '--quiet', dest='quiet', action='store_true',
                        help='no progress bar (there is none either when stderr is no terminal)')
    args = parser.parse_args(argv)
    from skobj_ros.progress import progress
    t0 = time.perf_counter()
    with progress(total=args.train + args.test, desc='synth', unit='clip',
                  quiet=args.quiet) as bar:
        data = generate_dataset(args.train, args.test, seed=args.seed,
                                n_subjects=(args.train_subjects, args.test_subjects),
                                fps=args.fps, bystander_prob=args.bystander_prob,
                                on_clip=bar.update, randomize=args.randomization)
    elapsed = time.perf_counter() - t0
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_annotations(out, data)
    print(summarize(data))
    print(f'wrote {out}: {len(data["annotations"])} clips in {elapsed:.1f} s (seed {args.seed})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
