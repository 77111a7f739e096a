"""
Train PC3D or the 2D-CNN: the loop, on one process or several (``torchrun``), CPU or CUDA.

The recipe follows PoseConv3D's (and the paper's): clips are encoded by the
package's one encoder in train mode (random frame sampling, PoseCompact,
random resized crop, horizontal flip with left/right joint swap), the
network is the package's PC3D (or the 2D-CNN, VA-CNN's skeleton image into a
ResNet-50; its coordinate range ``c_min``/``c_max`` is computed over the
training split and stored in the checkpoint), the loss cross-entropy, the
optimizer AdamW (the paper uses Adam) or SGD with momentum, under a OneCycle
schedule with a 10 % warmup as in the paper, gradients clipped at norm 40
as PYSKL does.  After every epoch the test split is scored with the node's
own deterministic pipeline (:mod:`skobj_ros.training.evaluate`), and the
best (by mAcc) and last checkpoints are written in the package's
safetensors format, with the command line, seed, data set hash, metrics,
configuration, wall time, world size and library versions in their
provenance.

Online the node classifies ``window_sec`` slices of a continuous stream, not
whole trimmed clips; ``temporal_crop`` trains on random slices of longer
clips so the model copes with that, while evaluation keeps the paper's
whole-clip protocol.

Scale: under ``torchrun`` every process trains its share of each global
batch inside DistributedDataParallel (:mod:`skobj_ros.training.distributed`)
and ``workers`` DataLoader processes encode beside the step
(:mod:`skobj_ros.training.data`); rank 0 writes the files.  BatchNorm
statistics are per process (PyTorch's default; SyncBatchNorm needs CUDA),
the only way a run of several processes differs from one process with the
same global batch.  Resuming continues exactly where an epoch ended
(:mod:`skobj_ros.training.state`), with any number of processes.
"""

import json
from pathlib import Path
import platform
import sys
import time
from typing import Any, Dict, Iterable, Mapping, Optional, Sequence, TextIO, Tuple

import numpy as np
from skobj_ros import families
from skobj_ros.datasets.annotations import class_names_of
from skobj_ros.layout import COCO17_JOINTS, IKEA_OBJECT_CLASSES
from skobj_ros.training import distributed
from skobj_ros.training.config import TrainConfig, TrainError
from skobj_ros.training.data import (EpochBatches, load_splits, make_loader, shard, torch_seed,
                                     TrainSet, unshard)
from skobj_ros.training.device import (autocast, memory_format, optional_threads,
                                       resolve_device, resolve_precision, run_line, to_input)
from skobj_ros.training.evaluate import file_sha256, predict
from skobj_ros.training.metrics import mean_class_accuracy, summarize
from skobj_ros.training.state import json_safe, read_state, restore_state, save_state


def make_meta(config: TrainConfig, class_names: Sequence[str], object_classes: Sequence[str],
              provenance: Dict[str, Any], fitted: Optional[Dict[str, Any]] = None) -> Any:
    """
    Return the checkpoint metadata of a model trained with ``config``.

    ``fitted`` holds the metadata fields the family fits on the training split
    (``Family.fit_input``: the 2D-CNN's coordinate range; none for PC3D).
    """
    from skobj_ros.networks.checkpoint import ModelMeta
    family = families.get(config.model)
    return ModelMeta(
        class_names=tuple(class_names), joint_names=COCO17_JOINTS,
        object_classes=tuple(object_classes), modality=config.modality,
        object_mode=config.object_mode, object_score_threshold=config.object_score_threshold,
        keypoint_score_threshold=config.keypoint_score_threshold,
        base_channels=config.base_channels, stage_blocks=config.stage_blocks,
        model_type=family.name, provenance=provenance,
        **family.settings_of(config), **(fitted or {}))


def train_step(model: Any, optimizer: Any, scheduler: Any, loss_fn: Any, inputs: Any,
               labels: Any, device: Any, config: TrainConfig) -> Tuple[Any, Any]:
    """
    Run one optimizer step on a batch; return ``(loss, logits)`` tensors.

    Shared by :func:`train` and :func:`benchmark`, so the benchmark times
    the step training really takes (mixed precision, gradient clipping).
    Under DDP the backward pass averages the gradients of every process.
    """
    import torch
    cuda = device.type == 'cuda'
    with autocast(device, config.precision):
        logits = model(to_input(inputs, device, non_blocking=cuda))
    labels = labels if torch.is_tensor(labels) else torch.from_numpy(np.asarray(labels))
    loss = loss_fn(logits.float(), labels.to(device, non_blocking=cuda))
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if config.grad_clip:
        torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
    optimizer.step()
    scheduler.step()
    return loss, logits.detach()


def make_optimizer(model: Any, config: TrainConfig, total_steps: int) -> Tuple[Any, Any]:
    """Return ``(optimizer, OneCycle scheduler)`` for a run of ``total_steps`` steps."""
    import torch
    if config.optimizer == 'adamw':
        opt = torch.optim.AdamW(model.parameters(), lr=config.lr,
                                weight_decay=config.weight_decay)
    else:
        opt = torch.optim.SGD(model.parameters(), lr=config.lr, momentum=0.9,
                              weight_decay=config.weight_decay)
    # OneCycle needs its warmup to end after step 0; very short runs stretch the warmup.
    total_steps = max(2, int(total_steps))
    pct = max(config.warmup, 1.5 / total_steps)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=config.lr, total_steps=total_steps,
                                                pct_start=pct)
    return opt, sched


def _versions() -> Dict[str, str]:
    import torch
    return {'torch': torch.__version__, 'numpy': np.__version__,
            'python': platform.python_version()}


class _Progress:
    """tqdm bar per epoch when available and wanted; silent otherwise."""

    def __init__(self, enabled: bool, stream: TextIO) -> None:
        self.enabled = enabled
        self.stream = stream
        self.bar: Any = None

    def start(self, total: int, desc: str) -> None:
        if not self.enabled:
            return
        try:
            from tqdm import tqdm
        except ImportError:  # tqdm is a dependency, but training must not need it
            self.enabled = False
            return
        tty = hasattr(self.stream, 'isatty') and self.stream.isatty()
        self.bar = tqdm(total=total, desc=desc, file=self.stream, leave=False,
                        mininterval=0.5 if tty else 30.0, dynamic_ncols=True)

    def update(self, **postfix: str) -> None:
        if self.bar is not None:
            self.bar.set_postfix(postfix, refresh=False)
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def fmt_minutes(seconds: float) -> str:
    """Return a duration as ``12 s`` or ``3.4 min``."""
    return f'{seconds / 60:.1f} min' if seconds >= 60 else f'{seconds:.0f} s'


def per_process_batch(config: TrainConfig, world: distributed.World) -> int:
    """Return each process's share of the global batch; refuse a world size that splits it."""
    if config.batch_size % world.world_size:
        raise TrainError(f'batch_size={config.batch_size} (the global batch) does not split '
                         f'over {world.world_size} processes')
    return config.batch_size // world.world_size


def settle_person_selection(config: TrainConfig, data: Mapping[str, Any]) -> None:
    """Set a ``person_selection`` of None to who the clips show: the data's record, else worker."""
    if config.person_selection is None:
        from skobj_ros.core.persons import DEFAULT_SELECTION
        config.person_selection = data.get('person_selection') or DEFAULT_SELECTION


def evaluate_split(model: Any, meta: Any, clips: Sequence[dict], device: Any,
                   config: TrainConfig, world: distributed.World) -> Dict[str, Any]:
    """
    Return :func:`summarize` of ``model`` on ``clips``, each rank scoring its share.

    The shares' predictions are gathered in the clips' order, so every rank
    returns the same summary (and takes the same best-epoch decision).
    """
    from skobj_ros.encoding import pipeline_for
    distributed.sync_buffers(world, model)
    net = distributed.unwrap(model)
    pipeline = pipeline_for(meta, person_selection=config.person_selection)
    probs = predict(net, shard(clips, world.rank, world.world_size), pipeline,
                    device, config.precision, config.eval_batch_size)
    preds = unshard([p.argmax(axis=1) for p in distributed.gather(world, probs)], len(clips))
    labels = np.array([int(c['label']) for c in clips], np.int64)
    return summarize(labels, np.asarray(preds, np.int64), meta.class_names)


def train(data_path: Any, out_dir: Any, config: Optional[TrainConfig] = None,
          resume: Any = None, argv: Optional[Sequence[str]] = None, overwrite: bool = False,
          progress: bool = True, stop_after: Optional[int] = None, threads: int = 2,
          device: str = 'auto', stream: Optional[TextIO] = None, init: Any = None,
          workers: int = 0) -> Dict[str, Any]:
    """
    Run (or resume) one training run; return its result dict.

    ``stop_after`` ends the session after that many epochs in total (the
    schedule still spans ``config.epochs``, so a later ``resume`` continues
    it).  ``workers`` DataLoader processes encode beside the step.  Under
    ``torchrun`` this is one rank of the run (see the module's docstring).
    The result holds ``best``/``last`` checkpoint paths, the best and last
    metrics, the epochs done, the history (the JSON-lines log rows) and the
    wall time.
    """
    import torch
    from skobj_ros.networks.checkpoint import build_model, load_checkpoint, save_checkpoint
    stream = stream or sys.stderr
    out_dir = Path(out_dir)
    state = tensors = None
    if resume is not None:
        state, tensors = read_state(resume)
        config = TrainConfig.from_dict(state['config'])
    config = config or TrainConfig()
    data, train_clips, test_clips = load_splits(data_path, config)
    settle_person_selection(config, data)
    data_sha = file_sha256(data_path)
    if state is not None and state['dataset']['sha256'] != data_sha:
        raise TrainError(f'cannot resume: {data_path} is not the data set the run started on '
                         f'(sha256 {data_sha[:12]} vs {state["dataset"]["sha256"][:12]})')
    last_path, best_path = out_dir / 'last.safetensors', out_dir / 'best.safetensors'
    log_path = out_dir / 'log.jsonl'
    if state is None and last_path.exists() and not overwrite:
        raise TrainError(f'{out_dir} already holds a run; --resume {last_path} continues it, '
                         '--overwrite starts over')

    dev = resolve_device(device)
    world, dev = distributed.init_world(dev)
    local_batch = per_process_batch(config, world)
    if world.is_main:
        out_dir.mkdir(parents=True, exist_ok=True)
        if state is None and log_path.exists():
            log_path.unlink()
    optional_threads(threads, dev)
    if world.is_main:
        print(run_line('train', dev, config.precision, world.world_size, workers), file=stream,
              flush=True)
    torch.manual_seed(config.seed)  # the initial weights: the same on every rank
    class_names = class_names_of(data)
    object_classes = tuple(data.get('object_classes') or IKEA_OBJECT_CLASSES)
    fitted = families.get(config.model).fit_input(train_clips)
    meta = make_meta(config, class_names, object_classes, {}, fitted)
    dataset = TrainSet(train_clips, config, meta)
    batches = EpochBatches(len(train_clips), local_batch, config.seed, world.rank,
                           world.world_size)
    loader = make_loader(dataset, batches, workers, pin_memory=dev.type == 'cuda')
    total_steps = config.epochs * batches.steps_per_epoch

    net = build_model(meta, dropout=config.dropout)
    init_head = None
    if state is not None:
        loaded, resumed_meta, _ = load_checkpoint(resume)
        net.load_state_dict(loaded.state_dict())
        # A resumed fine-tune is still one: where its weights came from stays in its provenance.
        init = resumed_meta.provenance.get('init')
        init_head = resumed_meta.provenance.get('init_head')
    elif init is not None:
        # Fine-tuning: a trained backbone (a new head for other classes), a fresh schedule.
        from skobj_ros.training.finetune import init_from
        init_head = init_from(net, meta, init, stream if world.is_main else None)
    net.to(dev).to(memory_format=memory_format(meta))
    model = distributed.wrap(net, world, dev, config.sync_batchnorm)
    optimizer, scheduler = make_optimizer(model, config, total_steps)
    loss_fn = torch.nn.CrossEntropyLoss(label_smoothing=config.label_smoothing)
    history, best, start_epoch, step, wall_before = [], None, 0, 0, 0.0
    if state is not None:
        restore_state(state, tensors, optimizer, scheduler)
        history, best = state['history'], state['best']
        start_epoch, step, wall_before = state['epoch'], state['step'], state['wall_time_s']

    import shlex
    command = 'python -m skobj_ros train' + ('' if argv is None else ' ' + shlex.join(argv))
    resumed = []
    if state is not None:
        resumed = state.get('resumed', []) + [command]
        command = state.get('command', command)
    dataset_info = {'path': str(data_path), 'sha256': data_sha,
                    'train_clips': len(train_clips), 'test_clips': len(test_clips),
                    'generator': json_safe(data.get('generator', {}).get('name')),
                    'generator_version': data.get('generator', {}).get('version'),
                    'generator_seed': data.get('generator', {}).get('seed'),
                    'generator_parameters': json_safe(
                        data.get('generator', {}).get('parameters')),
                    # Who the clips show: the node's person_selection 'auto' reads it back.
                    'person_selection': config.person_selection}

    def provenance(metrics: Dict[str, Any], epoch: int, wall: float) -> Dict[str, Any]:
        return {'command': command, 'seed': config.seed, 'dataset': dataset_info,
                'epochs': epoch, 'epochs_planned': config.epochs, 'steps': step,
                'metrics': metrics, 'config': config.to_dict(), 'wall_time_s': round(wall, 1),
                'device': str(dev), 'precision': resolve_precision(dev, config.precision),
                'threads': torch.get_num_threads(),
                'world_size': world.world_size, 'resumed': resumed,
                'init': None if init is None else str(init), 'init_head': init_head,
                **_versions()}

    bar = _Progress(progress and world.is_main, stream)
    end_epoch = config.epochs if stop_after is None else min(config.epochs, int(stop_after))
    t_session = time.perf_counter()
    steps_session = 0
    try:
        for epoch in range(start_epoch, end_epoch):
            model.train()
            torch.manual_seed(torch_seed(config.seed, epoch, world.rank))  # dropout masks
            batches.set_epoch(epoch)
            t_epoch = time.perf_counter()
            loss_sum, seen_labels, seen_preds = 0.0, [], []
            bar.start(batches.steps_per_epoch, f'epoch {epoch + 1}/{config.epochs}')
            for inputs, labels in loader:
                loss, logits = train_step(model, optimizer, scheduler, loss_fn, inputs, labels,
                                          dev, config)
                step += 1
                steps_session += 1
                loss_value = float(loss.detach())
                loss_sum += loss_value
                seen_labels.append(np.asarray(labels))
                seen_preds.append(logits.argmax(1).cpu().numpy())
                elapsed = time.perf_counter() - t_session
                rate = steps_session * config.batch_size / max(elapsed, 1e-9)
                eta = elapsed / steps_session * (end_epoch * batches.steps_per_epoch - step)
                bar.update(loss=f'{loss_value:.3f}', lr=f'{scheduler.get_last_lr()[0]:.2e}',
                           sps=f'{rate:.1f}', eta=fmt_minutes(eta))
            bar.close()
            train_time = time.perf_counter() - t_epoch
            loss_mean = distributed.mean(world, [loss_sum / batches.steps_per_epoch])[0]
            seen = distributed.gather(world, (np.concatenate(seen_labels),
                                              np.concatenate(seen_preds)))
            summary = evaluate_split(model, meta, test_clips, dev, config, world) \
                if test_clips else None
            wall = wall_before + time.perf_counter() - t_session
            row = {'epoch': epoch + 1, 'step': step, 'loss': float(loss_mean),
                   'lr': float(scheduler.get_last_lr()[0]),
                   # On the augmented training batches as they were trained (dropout on):
                   # cheap, and enough to see under- vs over-fitting beside the test mAcc.
                   'train_mAcc': mean_class_accuracy(np.concatenate([s[0] for s in seen]),
                                                     np.concatenate([s[1] for s in seen]),
                                                     len(class_names)),
                   'mAcc': summary['mAcc'] if summary else None,
                   'top1': summary['top1'] if summary else None,
                   'time': round(time.perf_counter() - t_epoch, 2),
                   'train_samples_per_s': round(batches.steps_per_epoch * config.batch_size
                                                / train_time, 2),
                   'wall_time_s': round(wall, 1), 'world_size': world.world_size}
            history.append(row)
            metrics = {k: row[k] for k in ('epoch', 'mAcc', 'top1', 'loss')}
            improved = summary is not None and (best is None or (summary['mAcc'] or 0) >
                                                (best['mAcc'] or 0))
            if improved or (summary is None and best is None):
                best = metrics
            if world.is_main:
                _write_epoch(out_dir, net, config, class_names, object_classes, fitted,
                             provenance(metrics, epoch + 1, wall), improved or summary is None,
                             optimizer, scheduler, row, {
                                 'epoch': epoch + 1, 'step': step, 'wall_time_s': wall,
                                 'history': history, 'best': best, 'config': config.to_dict(),
                                 'dataset': dataset_info, 'command': command,
                                 'resumed': resumed, 'world_size': world.world_size},
                             save_checkpoint)
                remaining = (end_epoch - epoch - 1) * (time.perf_counter() - t_epoch)
                print(_epoch_line(row, config.epochs, remaining), file=stream, flush=True)
            distributed.barrier(world)
    finally:
        bar.close()
        distributed.close(world)
    wall = wall_before + time.perf_counter() - t_session
    return {'best': str(best_path), 'last': str(last_path), 'log': str(log_path),
            'best_metrics': best, 'last_metrics': history[-1] if history else None,
            'epochs_done': len(history), 'history': history, 'wall_time_s': wall,
            'config': config.to_dict(), 'world_size': world.world_size}


def _write_epoch(out_dir: Path, net: Any, config: TrainConfig, class_names: Sequence[str],
                 object_classes: Sequence[str], fitted: Dict[str, Any],
                 provenance: Dict[str, Any], is_best: bool, optimizer: Any, scheduler: Any,
                 row: Dict[str, Any], state: Dict[str, Any], save_checkpoint: Any) -> None:
    """Write an epoch's files (rank 0): last (and best) checkpoint, the state, a log row."""
    meta = make_meta(config, class_names, object_classes, provenance, fitted)
    save_checkpoint(out_dir / 'last.safetensors', net, meta)
    if is_best:
        save_checkpoint(out_dir / 'best.safetensors', net, meta)
    save_state(out_dir / 'last.safetensors', optimizer, scheduler, state)
    with open(out_dir / 'log.jsonl', 'a') as f:
        f.write(json.dumps(row) + '\n')


def _epoch_line(row: Dict[str, Any], epochs: int, remaining_s: float) -> str:
    def pct(v: Optional[float]) -> str:
        return 'n/a' if v is None else f'{100 * v:.1f}%'
    return (f'epoch {row["epoch"]}/{epochs} loss {row["loss"]:.4f} lr {row["lr"]:.2e} '
            f'train mAcc {pct(row["train_mAcc"])} mAcc {pct(row["mAcc"])} '
            f'top1 {pct(row["top1"])} '
            f'{row["train_samples_per_s"]:.1f} samples/s, epoch {row["time"]:.0f} s, '
            f'eta {fmt_minutes(remaining_s)}')


def _first_batches(loader: Any, batches: EpochBatches, count: int) -> Iterable[Any]:
    """Yield ``count`` batches of ``loader``, epoch after epoch."""
    epoch = 0
    while True:
        batches.set_epoch(epoch)
        for batch in loader:
            yield batch
            count -= 1
            if count <= 0:
                return
        epoch += 1


def benchmark(data_path: Any, config: TrainConfig, steps: int = 5, threads: int = 2,
              device: str = 'auto', stream: Optional[TextIO] = None,
              workers: int = 0, quiet: bool = False) -> Dict[str, Any]:
    """
    Time ``steps`` training steps (after two warm-up steps); return samples/s figures.

    The steps run as :func:`train` runs them, through the DataLoader with
    ``workers`` encoding processes: ``samples_per_s`` is the wall-clock rate
    of the whole loop.  With ``workers`` 0 encoding is also timed apart from
    forward + backward + step, so the two costs can be weighed separately.
    Nothing is written.
    """
    import torch
    from skobj_ros.networks.checkpoint import build_model
    stream = stream or sys.stderr
    data, train_clips, _ = load_splits(data_path, config)
    settle_person_selection(config, data)
    dev = resolve_device(device)
    optional_threads(threads, dev)
    if not quiet:
        print(run_line('train --benchmark', dev, config.precision, 1, workers), file=stream,
              flush=True)
    torch.manual_seed(config.seed)
    object_classes = tuple(data.get('object_classes') or IKEA_OBJECT_CLASSES)
    meta = make_meta(config, class_names_of(data), object_classes, {},
                     families.get(config.model).fit_input(train_clips))
    dataset = TrainSet(train_clips, config, meta)
    batches = EpochBatches(len(train_clips), config.batch_size, config.seed)
    loader = make_loader(dataset, batches, workers, pin_memory=dev.type == 'cuda')
    model = build_model(meta, dropout=config.dropout).to(dev)
    model.to(memory_format=memory_format(meta)).train()
    optimizer, scheduler = make_optimizer(model, config, 1000)
    loss_fn = torch.nn.CrossEntropyLoss(label_smoothing=config.label_smoothing)
    warm = 2
    encode_s = step_s = 0.0
    samples = 0
    t_wait = time.perf_counter()
    t_start = None
    for i, (inputs, labels) in enumerate(_first_batches(loader, batches, steps + warm)):
        t1 = time.perf_counter()
        train_step(model, optimizer, scheduler, loss_fn, inputs, labels, dev, config)
        if dev.type == 'cuda':
            torch.cuda.synchronize()
        t2 = time.perf_counter()
        if i == warm - 1:
            t_start = t2
        elif i >= warm:
            encode_s += t1 - t_wait
            step_s += t2 - t1
            samples += len(labels)
        t_wait = t2
    total_s = time.perf_counter() - (t_start or time.perf_counter())
    result = {'model': config.model, 'clip_len': config.clip_len, 'size': config.size,
              'base_channels': config.base_channels,
              'precision': resolve_precision(dev, config.precision),
              'batch_size': config.batch_size, 'device': str(dev), 'workers': int(workers),
              'threads': torch.get_num_threads(), 'steps': steps,
              'wait_ms_per_sample': round(1e3 * encode_s / max(samples, 1), 2),
              'step_samples_per_s': round(samples / max(step_s, 1e-9), 2),
              'samples_per_s': round(samples / max(total_s, 1e-9), 2)}
    if not workers:
        result['encode_ms_per_sample'] = result['wait_ms_per_sample']
    result['train_epoch_s'] = round(len(train_clips) / max(result['samples_per_s'], 1e-9), 1)
    return result
