"""
Plot training runs' learning curves from their ``log.jsonl`` (train and test mAcc per epoch).

``python -m skobj_ros.tools.learning_curve OUT.png runs/a/log.jsonl [LABEL=runs/b/log.jsonl ...]``
draws, per run, the test-split mAcc (solid) and the mAcc on the augmented
training batches as trained (dashed, when the log has it) against the epoch,
plus any extra held-out points given as ``--point LABEL=EPOCH:MACC``.
"""

import argparse
import json
from pathlib import Path
import sys


def read_log(path):
    """Return the rows of a ``log.jsonl`` written by ``train``."""
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def plot(out, runs, points=(), title='PC3D learning curves'):
    """Write the PNG: ``runs`` = [(label, rows)], ``points`` = [(label, epoch, mAcc)]."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.5, 5.6), dpi=110)
    for i, (label, rows) in enumerate(runs):
        color = f'C{i}'
        epochs = [r['epoch'] for r in rows]
        ax.plot(epochs, [100 * (r.get('mAcc') or 0) for r in rows], '-o', color=color,
                label=f'{label}: test split')
        if any(r.get('train_mAcc') is not None for r in rows):
            ax.plot(epochs, [100 * (r.get('train_mAcc') or 0) for r in rows], '--', color=color,
                    label=f'{label}: train (augmented, as trained)')
    for label, epoch, macc in points:
        ax.plot([epoch], [100 * macc], '*', markersize=12, label=label)
    ax.set_xlabel('epoch')
    ax.set_ylabel('mAcc %')
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(fontsize=7, loc='upper center', bbox_to_anchor=(0.5, -0.14), ncol=2)
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches='tight')
    plt.close(fig)


def main(argv=None):
    """Run the command line."""
    parser = argparse.ArgumentParser(prog='python -m skobj_ros.tools.learning_curve',
                                     description='Plot train/test mAcc per epoch of runs.')
    parser.add_argument('out', help='PNG to write')
    parser.add_argument('logs', nargs='+', help='[LABEL=]path/to/log.jsonl')
    parser.add_argument('--point', action='append', default=[],
                        help='extra marker LABEL=EPOCH:MACC (MACC in [0, 1])')
    parser.add_argument('--title', default='PC3D learning curves')
    args = parser.parse_args(argv)
    runs = []
    for item in args.logs:
        label, _, path = item.rpartition('=')
        runs.append((label or Path(path).parent.name, read_log(path)))
    points = []
    for item in args.point:
        label, _, value = item.rpartition('=')
        epoch, _, macc = value.partition(':')
        points.append((label, float(epoch), float(macc)))
    plot(args.out, runs, points, args.title)
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
