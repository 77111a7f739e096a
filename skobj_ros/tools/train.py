"""
``python -m skobj_ros train``: the command line of :mod:`skobj_ros.training.loop`.

One process: ``python -m skobj_ros train --data D --out R``.  Several
(gloo on the CPU, NCCL with one GPU each): ``torchrun --nproc-per-node N
-m skobj_ros train --data D --out R``; ``--batch-size`` is then each
process's share, the global batch N times it (scale ``--lr`` with it, the
linear rule), and only rank 0 prints and writes.
"""

import json
import math
from pathlib import Path
import sys
import time
from typing import Any, List, Optional, Sequence

from skobj_ros import families
from skobj_ros.core.params import KEYPOINT_SCORE_THRESHOLD
from skobj_ros.core.persons import DEFAULT_SELECTION, PERSON_SELECTIONS
from skobj_ros.layout import MODALITIES, OBJECT_MODES


def _parser():  # noqa: ANN202 - argparse's parser
    from skobj_ros.cli import command_parser, family_as_model
    from skobj_ros.training.config import DEFAULT_LR, OPTIMIZERS, PRESETS
    from skobj_ros.training.device import PRECISIONS
    p = command_parser(
        'train',
        description='Train a model (PC3D or 2D-CNN, --family) on a PYSKL annotation pickle '
                    '(synthetic or converted real data) with PYSKL augmentation, AdamW/SGD + '
                    'OneCycle, evaluation on the test split every epoch, best/last safetensors '
                    'checkpoints, a JSON-lines log and exact resume. Several processes: '
                    'torchrun --nproc-per-node N -m skobj_ros train ... (DDP; gloo on CPU, '
                    'NCCL on CUDA).')
    p.add_argument('--data', required=True, help='annotation pickle (trusted files only)')
    p.add_argument('--out', required=False, help='run directory (checkpoints, log.jsonl)')
    p.add_argument('--family', dest='model', choices=families.NAMES, default=families.DEFAULT,
                   help='pc3d (PoseConv3D heatmaps, default) or cnn2d (VA-CNN skeleton image + '
                        "ResNet-50, the paper's 2D-CNN)")
    family_as_model(p, 'model', families.NAMES)
    p.add_argument('--preset', choices=sorted(PRESETS), default='cpu',
                   help='input size and width: pc3d cpu = T16 24x24 base 16 batch 16 (the '
                        'default model: ~50 samples/s on 2 cores), full = the paper T48 56x56 '
                        'base 32 (GPU); cnn2d cpu = 112x112 base 16, full = ResNet-50 at '
                        '224x224')
    p.add_argument('--modality', choices=MODALITIES)
    p.add_argument('--object-mode', choices=OBJECT_MODES)
    p.add_argument('--clip-len', type=int, help='frames per clip (preset)')
    p.add_argument('--size', type=int, help='heatmap (pc3d) or input image (cnn2d) height = '
                                            'width (preset)')
    p.add_argument('--base-channels', type=int,
                   help='network width (preset; 32 = paper PC3D, 64 = ResNet-50)')
    p.add_argument('--epochs', type=int)
    p.add_argument('--batch-size', type=int,
                   help='clips per step and process (preset); under torchrun the global batch '
                        'is this times the processes')
    p.add_argument('--optimizer', choices=OPTIMIZERS)
    p.add_argument('--lr', type=float, help='OneCycle max learning rate '
                                            f'(default {DEFAULT_LR})')
    p.add_argument('--weight-decay', type=float)
    p.add_argument('--precision', choices=PRECISIONS,
                   help='auto (default): bf16 autocast where the hardware computes bf16 (CUDA, '
                        'AMX or AVX512-BF16 CPUs), else fp32; bf16 on other CPUs is emulated '
                        'and 20-35x slower than fp32. The first log line says which runs')
    p.add_argument('--end-density', type=float, metavar='GAMMA',
                   help="pc3d: sample the window's frames denser toward its end (frame at "
                        "fraction u -> 1 - (1 - u)^GAMMA; default 1 = uniform, PYSKL's)")
    p.add_argument('--dropout', type=float, metavar='P',
                   help='dropout before the classifier (default 0.5)')
    p.add_argument('--no-sync-batchnorm', dest='sync_batchnorm', action='store_false',
                   default=None,
                   help="several processes: BatchNorm statistics per process (PyTorch's "
                        'default) instead of over the global batch (what one process computes)')
    p.add_argument('--label-smoothing', type=float, metavar='EPS',
                   help='cross-entropy label smoothing (default 0 = off)')
    p.add_argument('--seed', type=int)
    p.add_argument('--temporal-crop', type=float, metavar='SEC',
                   help='train on random SEC-second slices of longer clips (prob. 0.5)')
    p.add_argument('--persons', dest='person_selection', choices=PERSON_SELECTIONS,
                   help="the persons a clip's encoding keeps (default: what the data set "
                        f'records, else {DEFAULT_SELECTION}); recorded in the checkpoint for '
                        "the node's person_selection auto")
    p.add_argument('--keypoint-score-threshold', type=float, metavar='S',
                   help='joints scored below S are missing (default '
                        f"{KEYPOINT_SCORE_THRESHOLD:g}, the node's parameter's)")
    p.add_argument('--shift-augment', type=float, metavar='P',
                   help='train-time camera-pipeline shifts: each shift of perturb drawn with '
                        'probability P per training clip at a random strength (default 0 = off)')
    p.add_argument('--train-split')
    p.add_argument('--test-split')
    p.add_argument('--threads', type=int, default=2,
                   help='torch CPU threads per process (default 2)')
    p.add_argument('--workers', type=int, default=0,
                   help='DataLoader processes encoding beside the training step (0: encode in '
                        'the training process); the batches are the same either way')
    p.add_argument('--device', default='auto', help="'auto' (CUDA if available), 'cpu', 'cuda'")
    p.add_argument('--init', metavar='CHECKPOINT',
                   help='fine-tune: start from these weights (same network, input and width; '
                        'other classes get a new head, the backbone is kept) with a fresh '
                        'optimizer and schedule')
    p.add_argument('--resume', metavar='LAST', help='continue the run of this last.safetensors '
                                                    '(its stored settings win; any number of '
                                                    'processes that splits its global batch)')
    p.add_argument('--stop-after', type=int, metavar='EPOCHS',
                   help='end this session after EPOCHS epochs in total (resume later)')
    p.add_argument('--overwrite', action='store_true', help='replace a run already in --out')
    p.add_argument('--no-progress', action='store_true', help='no tqdm bar')
    p.add_argument('--benchmark', type=int, metavar='STEPS',
                   help='only time STEPS training steps and print samples/s (writes nothing)')
    return p


def _world_size() -> int:
    import os
    return max(1, int(os.environ.get('WORLD_SIZE', '1') or 1))


def _is_main() -> bool:
    import os
    return int(os.environ.get('RANK', '0') or 0) == 0


def interrupted_line(out_dir: Any, since: float = 0.0) -> str:
    """
    Return what a run stopped by Ctrl-C kept in ``out_dir``: its checkpoints, or nothing.

    Checkpoints are written (atomically) at the end of each epoch, so the
    epoch in progress is lost and every finished one is kept; files older
    than ``since`` (``time.time()`` at the start) are not this session's.
    """
    from skobj_ros.networks.checkpoint import CheckpointError, read_checkpoint_meta
    out_dir = Path(out_dir)
    last, best = out_dir / 'last.safetensors', out_dir / 'best.safetensors'
    try:
        if last.stat().st_mtime < since:
            raise FileNotFoundError(last)
        prov = read_checkpoint_meta(last)[0].provenance
        kept = read_checkpoint_meta(best)[0].provenance['metrics']
    except (CheckpointError, OSError, KeyError, ValueError):
        return (f'interrupted before an epoch ended: nothing new written in {out_dir} '
                '(checkpoints are written at the end of each epoch)')
    macc = kept.get('mAcc')
    when = (f'in epoch {prov["epochs"] + 1} of {prov["epochs_planned"]}'
            if prov['epochs'] < prov['epochs_planned'] else 'after its last epoch')
    return (f'interrupted {when}: kept {last} '
            f'(epoch {prov["epochs"]}; --resume {last} continues the run) and {best} (epoch '
            f'{kept.get("epoch")}' + (f', mAcc {100 * macc:.1f} %' if macc is not None else '')
            + ')')


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``python -m skobj_ros train``; Ctrl-C says what the run kept and exits 130."""
    from skobj_ros.datasets.annotations import DataError
    from skobj_ros.training.config import config_from_args, TrainError
    from skobj_ros.training.loop import benchmark, fmt_minutes, train
    argv: List[str] = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    out = args.out or (str(Path(args.resume).parent) if args.resume else None)
    started = time.time()
    try:
        if args.benchmark:
            print(json.dumps(benchmark(args.data, config_from_args(args), args.benchmark,
                                       args.threads, args.device, workers=args.workers)),
                  flush=True)
            return 0
        if not args.out and not args.resume:
            raise TrainError('--out is required (or --resume)')
        config = None
        if not args.resume:
            config = config_from_args(args)
            if _world_size() > 1:  # the flag is per process; the configuration holds the run's
                from dataclasses import replace
                config = replace(config, batch_size=config.batch_size * _world_size())
        elif _is_main():
            print(f'resuming {args.resume}: the stored settings of the run are used',
                  file=sys.stderr)
        result = train(args.data, out, config, resume=args.resume, argv=argv,
                       overwrite=args.overwrite, progress=not args.no_progress,
                       stop_after=args.stop_after, threads=args.threads, device=args.device,
                       init=args.init, workers=args.workers)
    except (DataError, TrainError) as exc:
        print(f'train: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if _is_main():
            print(f'\ntrain: {interrupted_line(out, started) if out else "interrupted"}',
                  file=sys.stderr)
        return 130
    if not _is_main():
        return 0
    best = result['best_metrics'] or {}

    def pct(v: Optional[float]) -> str:
        return 'n/a' if v is None or not math.isfinite(v) else f'{100 * v:.1f}%'
    print(f'done: {result["epochs_done"]} epochs in {fmt_minutes(result["wall_time_s"])}; '
          f'best epoch {best.get("epoch")} mAcc {pct(best.get("mAcc"))} top1 '
          f'{pct(best.get("top1"))} -> {result["best"]}; last -> {result["last"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
