"""
Train PC3D or the 2D-CNN on a PYSKL-layout annotation file, sized for a CPU.

``--model pc3d`` (the default) trains PoseConv3D's network on heatmaps;
``--model cnn2d`` trains the paper's 2D-CNN (VA-CNN's skeleton image and a
ResNet-50, see :mod:`skobj_ros.encoding.skeleton_image`) with the same loop,
optimizer and schedule; its coordinate range ``c_min``/``c_max`` is computed
over the training split's joints and stored in the checkpoint.

The recipe follows PoseConv3D's (and the paper's): clips are encoded by the
package's one encoder in train mode (random frame sampling, PoseCompact,
random resized crop, horizontal flip with left/right joint swap), the
network is the package's PC3D, the loss cross-entropy, the optimizer AdamW
(the paper uses Adam) or SGD with momentum, under a OneCycle schedule with a
10 % warmup as in the paper, gradients clipped at norm 40 as PYSKL does.
After every epoch the test split is scored with the node's own deterministic
pipeline (:mod:`skobj_ros.training.evaluate`), and the best (by mAcc) and last
checkpoints are written in the package's safetensors format, with the
command line, seed, data set hash, metrics, configuration, wall time and
library versions in their provenance.

Online the node classifies ``window_sec`` slices of a continuous stream, not
whole trimmed clips; ``--temporal-crop SEC`` trains on random SEC-second
slices of longer clips (with probability 0.5) so the model copes with that,
while evaluation keeps the paper's whole-clip protocol.

Resuming continues exactly where an epoch ended: next to ``last.safetensors``
the optimizer and scheduler state go to ``last.state.safetensors`` (tensors,
including the torch RNG state) and ``last.state.json`` (scalars, the
numpy generator state, the configuration and the history) -- no pickle.
A resumed run computes what the uninterrupted run would have.

Presets: ``cpu`` (the default, chosen by measurement on the 2-core CPU, see
README "Training") and ``full`` (the paper's SlowOnly-R50 at 48 frames of
56x56, for a GPU; CUDA is used when available).
"""

from dataclasses import asdict, dataclass, fields
import json
import math
import os
from pathlib import Path
import platform
import shlex
import sys
import time

import numpy as np
from skobj_ros import families
from skobj_ros.core.params import KEYPOINT_SCORE_RANGE, KEYPOINT_SCORE_THRESHOLD
from skobj_ros.core.persons import DEFAULT_SELECTION, PERSON_SELECTIONS
from skobj_ros.datasets.annotations import (check_modality, class_names_of, DataError,
                                            load_annotations, split_clips)
from skobj_ros.encoding.pipeline import END_DENSITY_RANGE
from skobj_ros.layout import COCO17_JOINTS, IKEA_OBJECT_CLASSES, MODALITIES, OBJECT_MODES
from skobj_ros.training.evaluate import (autocast, evaluate_model, file_sha256, memory_format,
                                         PRECISIONS, resolve_device, to_input)
from skobj_ros.training.metrics import mean_class_accuracy

#: Input size and width per preset, of the default family (the other families' are in
#: :mod:`skobj_ros.families`, ``Family.train_presets``, with their per-family defaults).
PRESETS = families.get(families.DEFAULT).train_presets
OPTIMIZERS = ('adamw', 'sgd')
#: Max learning rate of the OneCycle schedule per optimizer (batch 8).
DEFAULT_LR = {'adamw': 1e-3, 'sgd': 0.05}
DEFAULT_WEIGHT_DECAY = {'adamw': 1e-2, 'sgd': 3e-4}
FPS = 25.0
STATE_VERSION = 1


class TrainError(ValueError):
    """A training run cannot start or resume as asked; ``str(e)`` is one line for users."""


@dataclass
class TrainConfig:
    """Everything that decides what a run computes (stored with every checkpoint)."""

    modality: str = 'both'
    object_mode: str = None    # None: the family's (Family.train_defaults)
    clip_len: int = PRESETS['cpu']['clip_len']
    size: int = PRESETS['cpu']['size']
    base_channels: int = PRESETS['cpu']['base_channels']
    stage_blocks: tuple = None  # None: the family's
    epochs: int = 12
    batch_size: int = PRESETS['cpu']['batch_size']
    optimizer: str = 'adamw'
    lr: float = None            # None: DEFAULT_LR[optimizer]
    weight_decay: float = None  # None: DEFAULT_WEIGHT_DECAY[optimizer]
    warmup: float = 0.1
    grad_clip: float = 40.0
    label_smoothing: float = 0.0
    dropout: float = 0.5
    precision: str = None       # None: the family's
    seed: int = 0
    temporal_crop: float = 0.0  # seconds; 0 = whole clips
    temporal_crop_prob: float = 0.5
    sigma: float = 0.6
    end_density: float = None   # pc3d: None = 1, PYSKL's uniform frame sampling
    object_score_threshold: float = 0.1
    keypoint_score_threshold: float = KEYPOINT_SCORE_THRESHOLD  # joints below it are missing
    person_selection: str = None  # None: the data set's record, else DEFAULT_SELECTION
    shift_augment: float = 0.0    # probability of each camera-pipeline shift (encoding/shifts.py)
    train_split: str = 'train'
    test_split: str = 'test'
    eval_batch_size: int = 16
    model: str = families.DEFAULT

    def __post_init__(self):
        if self.model not in families.NAMES:
            raise TrainError(f'model={self.model!r}: must be one of {families.NAMES}')
        family = families.get(self.model)
        defaults = family.train_defaults
        if self.object_mode is None:
            self.object_mode = defaults['object_mode']
        if self.stage_blocks is None:
            self.stage_blocks = defaults['stage_blocks']
        if self.precision is None:
            self.precision = defaults['precision']
        self.stage_blocks = tuple(int(b) for b in self.stage_blocks)
        if self.lr is None:
            self.lr = DEFAULT_LR.get(self.optimizer)
        if self.weight_decay is None:
            self.weight_decay = DEFAULT_WEIGHT_DECAY.get(self.optimizer)
        checks = (
            ('modality', self.modality in MODALITIES, f'one of {MODALITIES}'),
            ('object_mode', self.object_mode in OBJECT_MODES, f'one of {OBJECT_MODES}'),
            ('optimizer', self.optimizer in OPTIMIZERS, f'one of {OPTIMIZERS}'),
            ('precision', self.precision in PRECISIONS, f'one of {PRECISIONS}'),
            ('clip_len', 1 <= self.clip_len <= 1024, 'in [1, 1024]'),
            ('size', 8 <= self.size <= 1024, 'in [8, 1024]'),
            ('base_channels', 1 <= self.base_channels <= 1024, 'in [1, 1024]'),
            ('epochs', self.epochs >= 1, 'at least 1'),
            ('batch_size', self.batch_size >= 1, 'at least 1'),
            ('lr', self.lr is not None and self.lr > 0, 'positive'),
            ('weight_decay', self.weight_decay is not None and self.weight_decay >= 0,
             'non-negative'),
            ('warmup', 0 < self.warmup < 1, 'in (0, 1)'),
            ('label_smoothing', 0 <= self.label_smoothing < 1, 'in [0, 1)'),
            ('temporal_crop', self.temporal_crop >= 0, 'non-negative'),
            ('temporal_crop_prob', 0 <= self.temporal_crop_prob <= 1, 'in [0, 1]'),
            ('keypoint_score_threshold', KEYPOINT_SCORE_RANGE[0] <= self.keypoint_score_threshold
             <= KEYPOINT_SCORE_RANGE[1], 'in [{:g}, {:g}]'.format(*KEYPOINT_SCORE_RANGE)),
            ('person_selection', self.person_selection in (None,) + PERSON_SELECTIONS,
             f'one of {PERSON_SELECTIONS}'),
            ('shift_augment', 0 <= self.shift_augment <= 1, 'in [0, 1]'),
        )
        for name, ok, why in checks:
            if not ok:
                raise TrainError(f'{name}={getattr(self, name)!r}: must be {why}')
        if self.object_mode not in family.object_modes:
            raise TrainError(f'object_mode={self.object_mode!r}: {family.object_mode_note}')
        if self.end_density is not None:
            if 'end_density' not in family.settings:
                raise TrainError(f'end_density={self.end_density!r}: a pc3d setting (the '
                                 f'{family.title} takes whole windows)')
            low, high = END_DENSITY_RANGE
            if not low <= self.end_density <= high:
                raise TrainError(f'end_density={self.end_density!r}: must be in '
                                 f'[{low:g}, {high:g}]')

    def to_dict(self):
        """Return a JSON-ready dict."""
        d = asdict(self)
        d['stage_blocks'] = list(self.stage_blocks)
        return d

    @classmethod
    def from_dict(cls, d):
        """Rebuild from :meth:`to_dict` output (unknown keys are an error)."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise TrainError(f'stored training config has unknown field {unknown[0]!r}')
        return cls(**d)


# --------------------------------------------------------------------------- data

def temporal_crop(clip, num_frames, rng):
    """
    Return a random ``num_frames``-frame slice of ``clip`` (unchanged if not longer).

    Skeleton arrays are sliced on axis 1, object arrays on axis 0; the input
    arrays are not written.
    """
    total = int(clip['total_frames'])
    if num_frames < 1 or total <= num_frames:
        return clip
    start = int(rng.integers(0, total - num_frames + 1))
    out = dict(clip)
    for key in ('keypoint', 'keypoint_score'):
        if key in out:
            out[key] = np.asarray(out[key])[:, start:start + num_frames]
    for key in ('object_xy', 'object_score', 'object_class'):
        if key in out:
            out[key] = np.asarray(out[key])[start:start + num_frames]
    out['total_frames'] = num_frames
    return out


class TrainBatches:
    """
    Draw shuffled, augmented training batches from one seeded generator.

    The permutation, the temporal crops and every augmentation of the
    encoder share ``rng``, so saving its state at an epoch's end is enough
    to replay the rest of the run.  The last incomplete batch of an epoch is
    dropped (BatchNorm on a handful of clips is noise) unless the split is
    smaller than one batch.
    """

    def __init__(self, clips, config, rng, meta):
        from skobj_ros.encoding import pipeline_for
        self.clips = clips
        self.config = config
        self.rng = rng
        self.pipeline = pipeline_for(meta, train=True, rng=rng, augment=config.shift_augment,
                                     person_selection=config.person_selection)
        self.crop_frames = int(round(config.temporal_crop * FPS))
        self.labels = np.array([int(c['label']) for c in clips], np.int64)

    @property
    def steps_per_epoch(self):
        """Return the number of optimizer steps in one epoch."""
        return max(1, len(self.clips) // self.config.batch_size)

    def encode(self, index):
        """Return one augmented input of clip ``index`` (2D-CNN: ``[3, H, W]``)."""
        clip = self.clips[index]
        if self.crop_frames and self.rng.random() < self.config.temporal_crop_prob:
            clip = temporal_crop(clip, self.crop_frames, self.rng)
        return self.pipeline(dict(clip))['imgs']

    def epoch(self):
        """Yield ``(inputs [N, ...], labels [N])`` numpy batches for one epoch."""
        order = self.rng.permutation(len(self.clips))
        size = min(self.config.batch_size, len(self.clips))
        for step in range(self.steps_per_epoch):
            idx = order[step * size:(step + 1) * size]
            yield np.stack([self.encode(i) for i in idx]), self.labels[idx]


def load_splits(data_path, config):
    """Return ``(data, train clips, test clips)`` after checking they fit ``config``."""
    data = load_annotations(data_path)
    train_clips = split_clips(data, config.train_split)
    test_clips = split_clips(data, config.test_split)
    if not train_clips:
        raise DataError(f'split {config.train_split!r} is empty')
    check_modality(train_clips + test_clips, config.modality)
    num_classes = len(class_names_of(data))
    for c in train_clips + test_clips:
        if not 0 <= int(c['label']) < num_classes:
            raise DataError(f'clip {c["frame_dir"]!r} has label {c["label"]} outside the '
                            f'{num_classes} classes')
        if np.shape(c['keypoint'])[2] != len(COCO17_JOINTS):
            raise DataError(f'clip {c["frame_dir"]!r} has {np.shape(c["keypoint"])[2]} joints; '
                            f'COCO-17 ({len(COCO17_JOINTS)}) is required')
    return data, train_clips, test_clips


# --------------------------------------------------------------------------- model + optimizer

def make_meta(config, class_names, object_classes, provenance, fitted=None):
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


def train_step(model, optimizer, scheduler, loss_fn, inputs, labels, device, config):
    """
    Run one optimizer step on a numpy batch; return ``(loss, logits)`` tensors.

    Shared by :func:`train` and :func:`benchmark`, so the benchmark times
    the step training really takes (mixed precision, gradient clipping).
    """
    import torch
    with autocast(device, config.precision):
        logits = model(to_input(inputs, device))
    loss = loss_fn(logits.float(), torch.from_numpy(labels).to(device))
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if config.grad_clip:
        torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
    optimizer.step()
    scheduler.step()
    return loss, logits.detach()


def make_optimizer(model, config, total_steps):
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


def _json_safe(value):
    if isinstance(value, tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    return value


def save_state(path_stem, optimizer, scheduler, rng, extra):
    """
    Write the resumable state: ``<stem>.state.safetensors`` + ``<stem>.state.json``.

    Optimizer tensors are flattened to ``optimizer.<param index>.<name>``;
    everything else (param groups, scheduler, numpy generator, ``extra``) is
    JSON.  Both files are written to temporaries and renamed, tensors first,
    so a crash leaves the previous pair or a consistent new one referencing it.
    """
    import safetensors.torch
    import torch
    opt_state = optimizer.state_dict()
    tensors = {'rng.torch': torch.get_rng_state()}
    scalars = {}
    for index, entry in opt_state['state'].items():
        for name, value in entry.items():
            if torch.is_tensor(value):
                tensors[f'optimizer.{index}.{name}'] = value.detach().cpu().contiguous()
            else:
                scalars[f'{index}.{name}'] = value
    state = {
        'version': STATE_VERSION,
        'optimizer_param_groups': _json_safe(opt_state['param_groups']),
        'optimizer_scalars': _json_safe(scalars),
        'scheduler': _json_safe(scheduler.state_dict()),
        'numpy_rng': _json_safe(rng.bit_generator.state),
        **extra,
    }
    stem = Path(path_stem)
    tensor_path = stem.with_name(stem.name + '.state.safetensors')
    json_path = stem.with_name(stem.name + '.state.json')
    tmp = tensor_path.with_name(tensor_path.name + '.tmp')
    safetensors.torch.save_file(tensors, str(tmp))
    os.replace(tmp, tensor_path)
    tmp = json_path.with_name(json_path.name + '.tmp')
    tmp.write_text(json.dumps(state, indent=1))
    os.replace(tmp, json_path)


def state_paths(checkpoint_path):
    """Return the (tensor, json) state files that belong to a checkpoint."""
    stem = Path(checkpoint_path).with_suffix('')
    return (stem.with_name(stem.name + '.state.safetensors'),
            stem.with_name(stem.name + '.state.json'))


def read_state(checkpoint_path):
    """Return ``(state dict, tensors)`` saved beside ``checkpoint_path``."""
    import safetensors.torch
    tensor_path, json_path = state_paths(checkpoint_path)
    for p in (tensor_path, json_path):
        if not p.is_file():
            raise TrainError(f'cannot resume from {checkpoint_path}: {p} is missing (only '
                             'checkpoints written by `train` as last.safetensors can resume)')
    state = json.loads(json_path.read_text())
    if state.get('version') != STATE_VERSION:
        raise TrainError(f'{json_path}: training state version {state.get("version")!r}, '
                         f'this skobj_ros reads {STATE_VERSION}')
    return state, safetensors.torch.load_file(str(tensor_path))


def restore_state(state, tensors, optimizer, scheduler, rng):
    """Load what :func:`save_state` wrote into fresh optimizer, scheduler and generator."""
    import torch
    per_param = {}
    for key, value in tensors.items():
        if key.startswith('optimizer.'):
            _, index, name = key.split('.', 2)
            per_param.setdefault(int(index), {})[name] = value
    for key, value in state['optimizer_scalars'].items():
        index, name = key.split('.', 1)
        per_param.setdefault(int(index), {})[name] = value
    groups = state['optimizer_param_groups']
    for group in groups:
        if 'betas' in group:
            group['betas'] = tuple(group['betas'])
    optimizer.load_state_dict({'state': per_param, 'param_groups': groups})
    scheduler.load_state_dict(state['scheduler'])
    rng.bit_generator.state = state['numpy_rng']
    torch.set_rng_state(tensors['rng.torch'])


# --------------------------------------------------------------------------- training

def _versions():
    import torch
    return {'torch': torch.__version__, 'numpy': np.__version__,
            'python': platform.python_version()}


class _Progress:
    """tqdm bar per epoch when available and wanted; silent otherwise."""

    def __init__(self, enabled, stream):
        self.enabled = enabled
        self.stream = stream
        self.bar = None

    def start(self, total, desc):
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

    def update(self, **postfix):
        if self.bar is not None:
            self.bar.set_postfix(postfix, refresh=False)
            self.bar.update(1)

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _fmt_minutes(seconds):
    return f'{seconds / 60:.1f} min' if seconds >= 60 else f'{seconds:.0f} s'


def train(data_path, out_dir, config=None, resume=None, argv=None, overwrite=False,
          progress=True, stop_after=None, threads=2, device='auto', stream=None, init=None):
    """
    Run (or resume) one training run; return its result dict.

    ``stop_after`` ends the session after that many epochs in total (the
    schedule still spans ``config.epochs``, so a later ``resume`` continues
    it).  The result holds ``best``/``last`` checkpoint paths, the best and
    last metrics, the epochs done, the history (the JSON-lines log rows) and
    the wall time.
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
    if config.person_selection is None:  # who the clips show: the data's record, else the worker
        config.person_selection = data.get('person_selection') or DEFAULT_SELECTION
    data_sha = file_sha256(data_path)
    if state is not None and state['dataset']['sha256'] != data_sha:
        raise TrainError(f'cannot resume: {data_path} is not the data set the run started on '
                         f'(sha256 {data_sha[:12]} vs {state["dataset"]["sha256"][:12]})')
    last_path, best_path = out_dir / 'last.safetensors', out_dir / 'best.safetensors'
    log_path = out_dir / 'log.jsonl'
    if state is None and last_path.exists() and not overwrite:
        raise TrainError(f'{out_dir} already holds a run; --resume {last_path} continues it, '
                         '--overwrite starts over')
    out_dir.mkdir(parents=True, exist_ok=True)
    if state is None and log_path.exists():
        log_path.unlink()

    dev = resolve_device(device)
    if dev.type == 'cpu':
        torch.set_num_threads(max(1, int(threads)))
    torch.manual_seed(config.seed)
    rng = np.random.Generator(np.random.PCG64(config.seed))
    class_names = class_names_of(data)
    object_classes = tuple(data.get('object_classes') or IKEA_OBJECT_CLASSES)
    fitted = families.get(config.model).fit_input(train_clips)
    meta = make_meta(config, class_names, object_classes, {}, fitted)
    batches = TrainBatches(train_clips, config, rng, meta)
    total_steps = config.epochs * batches.steps_per_epoch

    model = build_model(meta, dropout=config.dropout)
    init_head = None
    if state is not None:
        loaded, _, _ = load_checkpoint(resume)
        model.load_state_dict(loaded.state_dict())
    elif init is not None:
        # Fine-tuning: a trained backbone (a new head for other classes), a fresh schedule.
        from skobj_ros.training.finetune import init_from
        init_head = init_from(model, meta, init, stream)
    model.to(dev).to(memory_format=memory_format(meta))
    optimizer, scheduler = make_optimizer(model, config, total_steps)
    loss_fn = torch.nn.CrossEntropyLoss(label_smoothing=config.label_smoothing)
    history, best, start_epoch, step, wall_before = [], None, 0, 0, 0.0
    if state is not None:
        restore_state(state, tensors, optimizer, scheduler, rng)
        history, best = state['history'], state['best']
        start_epoch, step, wall_before = state['epoch'], state['step'], state['wall_time_s']

    command = 'python -m skobj_ros train' + ('' if argv is None else ' ' + shlex.join(argv))
    resumed = []
    if state is not None:
        resumed = state.get('resumed', []) + [command]
        command = state.get('command', command)
    dataset_info = {'path': str(data_path), 'sha256': data_sha,
                    'train_clips': len(train_clips), 'test_clips': len(test_clips),
                    'generator': _json_safe(data.get('generator', {}).get('name')),
                    'generator_version': data.get('generator', {}).get('version'),
                    'generator_seed': data.get('generator', {}).get('seed'),
                    'generator_parameters': _json_safe(
                        data.get('generator', {}).get('parameters')),
                    # Who the clips show: the node's person_selection 'auto' reads it back.
                    'person_selection': config.person_selection}

    def provenance(metrics, epoch, wall):
        return {'command': command, 'seed': config.seed, 'dataset': dataset_info,
                'epochs': epoch, 'epochs_planned': config.epochs, 'steps': step,
                'metrics': metrics, 'config': config.to_dict(), 'wall_time_s': round(wall, 1),
                'device': str(dev), 'threads': torch.get_num_threads(), 'resumed': resumed,
                'init': None if init is None else str(init), 'init_head': init_head,
                **_versions()}

    bar = _Progress(progress, stream)
    end_epoch = config.epochs if stop_after is None else min(config.epochs, int(stop_after))
    t_session = time.perf_counter()
    steps_session = 0
    for epoch in range(start_epoch, end_epoch):
        model.train()
        t_epoch = time.perf_counter()
        losses, seen_labels, seen_preds = [], [], []
        bar.start(batches.steps_per_epoch, f'epoch {epoch + 1}/{config.epochs}')
        for inputs, labels in batches.epoch():
            loss, logits = train_step(model, optimizer, scheduler, loss_fn, inputs, labels, dev,
                                      config)
            step += 1
            steps_session += 1
            losses.append(float(loss.detach()))
            seen_labels.append(labels)
            seen_preds.append(logits.detach().argmax(1).cpu().numpy())
            elapsed = time.perf_counter() - t_session
            rate = steps_session * len(labels) / max(elapsed, 1e-9)
            eta = elapsed / steps_session * (end_epoch * batches.steps_per_epoch - step)
            bar.update(loss=f'{losses[-1]:.3f}', lr=f'{scheduler.get_last_lr()[0]:.2e}',
                       sps=f'{rate:.1f}', eta=_fmt_minutes(eta))
        bar.close()
        train_time = time.perf_counter() - t_epoch
        summary = evaluate_model(model, meta, test_clips, dev, config.precision,
                                 config.eval_batch_size,
                                 person_selection=config.person_selection) if test_clips else None
        model.train()
        wall = wall_before + time.perf_counter() - t_session
        row = {'epoch': epoch + 1, 'step': step, 'loss': float(np.mean(losses)),
               'lr': float(scheduler.get_last_lr()[0]),
               # On the augmented training batches as they were trained (dropout on):
               # cheap, and enough to see under- vs over-fitting beside the test mAcc.
               'train_mAcc': mean_class_accuracy(np.concatenate(seen_labels),
                                                 np.concatenate(seen_preds),
                                                 len(class_names)),
               'mAcc': summary['mAcc'] if summary else None,
               'top1': summary['top1'] if summary else None,
               'time': round(time.perf_counter() - t_epoch, 2),
               'train_samples_per_s': round(len(losses) * config.batch_size / train_time, 2),
               'wall_time_s': round(wall, 1)}
        history.append(row)
        metrics = {k: row[k] for k in ('epoch', 'mAcc', 'top1', 'loss')}
        save_checkpoint(last_path, model, make_meta(
            config, class_names, object_classes, provenance(metrics, epoch + 1, wall), fitted))
        improved = summary is not None and (best is None or (summary['mAcc'] or 0) >
                                            (best['mAcc'] or 0))
        if improved or (summary is None and best is None):
            best = metrics
        if improved or summary is None:
            save_checkpoint(best_path, model, make_meta(
                config, class_names, object_classes, provenance(metrics, epoch + 1, wall),
                fitted))
        save_state(out_dir / 'last', optimizer, scheduler, rng, {
            'epoch': epoch + 1, 'step': step, 'wall_time_s': wall, 'history': history,
            'best': best, 'config': config.to_dict(), 'dataset': dataset_info,
            'command': command, 'resumed': resumed})
        with open(log_path, 'a') as f:
            f.write(json.dumps(row) + '\n')

        def pct(v):
            return 'n/a' if v is None else f'{100 * v:.1f}%'
        remaining = (end_epoch - epoch - 1) * (time.perf_counter() - t_epoch)
        print(f'epoch {epoch + 1}/{config.epochs} loss {row["loss"]:.4f} lr {row["lr"]:.2e} '
              f'train mAcc {pct(row["train_mAcc"])} mAcc {pct(row["mAcc"])} '
              f'top1 {pct(row["top1"])} '
              f'{row["train_samples_per_s"]:.1f} samples/s, epoch {row["time"]:.0f} s, '
              f'eta {_fmt_minutes(remaining)}', file=stream, flush=True)
    wall = wall_before + time.perf_counter() - t_session
    return {'best': str(best_path), 'last': str(last_path), 'log': str(log_path),
            'best_metrics': best, 'last_metrics': history[-1] if history else None,
            'epochs_done': len(history), 'history': history, 'wall_time_s': wall,
            'config': config.to_dict()}


def benchmark(data_path, config, steps=5, threads=2, device='auto', stream=None):
    """
    Time ``steps`` training steps (after one warm-up step); return samples/s figures.

    Encoding is timed apart from forward+backward+step, so the two costs can
    be weighed separately; nothing is written.
    """
    import torch
    from skobj_ros.networks.checkpoint import build_model
    stream = stream or sys.stderr
    data, train_clips, _ = load_splits(data_path, config)
    dev = resolve_device(device)
    if dev.type == 'cpu':
        torch.set_num_threads(max(1, int(threads)))
    torch.manual_seed(config.seed)
    rng = np.random.Generator(np.random.PCG64(config.seed))
    object_classes = tuple(data.get('object_classes') or IKEA_OBJECT_CLASSES)
    meta = make_meta(config, class_names_of(data), object_classes, {},
                     families.get(config.model).fit_input(train_clips))
    batches = TrainBatches(train_clips, config, rng, meta)
    model = build_model(meta, dropout=config.dropout).to(dev)
    model.to(memory_format=memory_format(meta)).train()
    optimizer, scheduler = make_optimizer(model, config, 1000)
    loss_fn = torch.nn.CrossEntropyLoss(label_smoothing=config.label_smoothing)
    encode_s = step_s = 0.0
    samples = 0
    epoch = batches.epoch()
    for i in range(steps + 1):
        t0 = time.perf_counter()
        try:
            inputs, labels = next(epoch)
        except StopIteration:
            epoch = batches.epoch()
            inputs, labels = next(epoch)
        t1 = time.perf_counter()
        train_step(model, optimizer, scheduler, loss_fn, inputs, labels, dev, config)
        if dev.type == 'cuda':
            torch.cuda.synchronize()
        t2 = time.perf_counter()
        if i:
            encode_s += t1 - t0
            step_s += t2 - t1
            samples += len(labels)
    result = {'model': config.model, 'clip_len': config.clip_len, 'size': config.size,
              'base_channels': config.base_channels, 'precision': config.precision,
              'batch_size': config.batch_size, 'device': str(dev),
              'threads': torch.get_num_threads(), 'steps': steps,
              'encode_ms_per_sample': round(1e3 * encode_s / samples, 2),
              'step_samples_per_s': round(samples / step_s, 2),
              'samples_per_s': round(samples / (step_s + encode_s), 2)}
    per_epoch = len(train_clips) / result['samples_per_s']
    result['train_epoch_s'] = round(per_epoch, 1)
    print(json.dumps(result), file=sys.stdout, flush=True)
    return result


# --------------------------------------------------------------------------- CLI

def _parser():
    from skobj_ros.cli import command_parser
    p = command_parser(
        'train',
        description='Train a model (PC3D or 2D-CNN, --model) on a PYSKL annotation pickle '
                    '(synthetic or converted real data) with PYSKL augmentation, AdamW/SGD + '
                    'OneCycle, evaluation on the test split every epoch, best/last safetensors '
                    'checkpoints, a JSON-lines log and exact resume.')
    p.add_argument('--data', required=True, help='annotation pickle (trusted files only)')
    p.add_argument('--out', required=False, help='run directory (checkpoints, log.jsonl)')
    p.add_argument('--model', choices=families.NAMES, default=families.DEFAULT,
                   help='pc3d (PoseConv3D heatmaps, default) or cnn2d (VA-CNN skeleton image + '
                        "ResNet-50, the paper's 2D-CNN)")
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
    p.add_argument('--batch-size', type=int)
    p.add_argument('--optimizer', choices=OPTIMIZERS)
    p.add_argument('--lr', type=float, help='OneCycle max learning rate '
                                            f'(default {DEFAULT_LR})')
    p.add_argument('--weight-decay', type=float)
    p.add_argument('--precision', choices=PRECISIONS,
                   help='bf16 autocast (default; 2-2.5x faster on this CPU) or fp32')
    p.add_argument('--end-density', type=float, metavar='GAMMA',
                   help="pc3d: sample the window's frames denser toward its end (frame at "
                        "fraction u -> 1 - (1 - u)^GAMMA; default 1 = uniform, PYSKL's)")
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
    p.add_argument('--threads', type=int, default=2, help='torch CPU threads (default 2)')
    p.add_argument('--device', default='auto', help="'auto' (CUDA if available), 'cpu', 'cuda'")
    p.add_argument('--init', metavar='CHECKPOINT',
                   help='fine-tune: start from these weights (same network, input and width; '
                        'other classes get a new head, the backbone is kept) with a fresh '
                        'optimizer and schedule')
    p.add_argument('--resume', metavar='LAST', help='continue the run of this last.safetensors '
                                                    '(its stored settings win)')
    p.add_argument('--stop-after', type=int, metavar='EPOCHS',
                   help='end this session after EPOCHS epochs in total (resume later)')
    p.add_argument('--overwrite', action='store_true', help='replace a run already in --out')
    p.add_argument('--no-progress', action='store_true', help='no tqdm bar')
    p.add_argument('--benchmark', type=int, metavar='STEPS',
                   help='only time STEPS training steps and print samples/s (writes nothing)')
    return p


def config_from_args(args):
    """Return the TrainConfig of parsed arguments: preset values, then explicit flags."""
    model = getattr(args, 'model', None) or families.DEFAULT
    values = dict(families.get(model).train_presets[args.preset])
    values['model'] = model
    for f in fields(TrainConfig):
        given = getattr(args, f.name, None)
        if given is not None:
            values[f.name] = given
    return TrainConfig(**values)


def main(argv=None):
    """Run ``python -m skobj_ros train``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    try:
        if args.benchmark:
            benchmark(args.data, config_from_args(args), args.benchmark, args.threads,
                      args.device)
            return 0
        if not args.out and not args.resume:
            raise TrainError('--out is required (or --resume)')
        out = args.out or str(Path(args.resume).parent)
        config = None if args.resume else config_from_args(args)
        if args.resume:
            print(f'resuming {args.resume}: the stored settings of the run are used',
                  file=sys.stderr)
        result = train(args.data, out, config, resume=args.resume, argv=argv,
                       overwrite=args.overwrite, progress=not args.no_progress,
                       stop_after=args.stop_after, threads=args.threads, device=args.device,
                       init=args.init)
    except (DataError, TrainError) as exc:
        print(f'train: {exc}', file=sys.stderr)
        return 2
    best = result['best_metrics'] or {}

    def pct(v):
        return 'n/a' if v is None or not math.isfinite(v) else f'{100 * v:.1f}%'
    print(f'done: {result["epochs_done"]} epochs in {_fmt_minutes(result["wall_time_s"])}; '
          f'best epoch {best.get("epoch")} mAcc {pct(best.get("mAcc"))} top1 '
          f'{pct(best.get("top1"))} -> {result["best"]}; last -> {result["last"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
