"""
Training data: the splits, one encoded sample per (epoch, clip), and the batches of each process.

What a run trains on must not depend on how it is run.  Every sample is
encoded by the package's one encoder (train mode) from a generator seeded by
``(seed, epoch, clip index)`` (:class:`TrainSet`), so the same clip gets the
same augmentation in the main process or a DataLoader worker, on one rank or
eight.  The order of an epoch is PyTorch's ``DistributedSampler`` (a
permutation seeded by ``seed + epoch``, dealt round-robin to the ranks), so
the clips of global step ``s`` are the same block of that permutation for
any world size: one process with batch 16 and two with batch 8 train on the
same 16 clips at every step (:class:`EpochBatches`).
"""

from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np
from skobj_ros.datasets.annotations import (check_modality, class_names_of, DataError,
                                            load_annotations, split_clips)
from skobj_ros.layout import COCO17_JOINTS
from skobj_ros.training.config import FPS, TrainConfig

Clip = Dict[str, Any]


def temporal_crop(clip: Clip, num_frames: int, rng: np.random.Generator) -> Clip:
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


def load_splits(data_path: Any, config: TrainConfig) -> Tuple[dict, List[Clip], List[Clip]]:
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


def sample_seed(seed: int, *keys: int) -> np.random.SeedSequence:
    """Return the seed sequence of ``(seed, *keys)``: one independent stream per key tuple."""
    return np.random.SeedSequence([int(seed), *(int(k) for k in keys)])


def torch_seed(seed: int, epoch: int, rank: int) -> int:
    """Return the torch seed of one epoch on one rank (dropout masks), from ``(seed, ...)``."""
    return int(sample_seed(seed, epoch, rank, 1).generate_state(1, np.uint64)[0] >> 1)


class TrainSet:
    """
    The training split as a map-style dataset of ``(epoch, clip index)`` keys.

    ``set[(epoch, i)]`` returns ``(encoded clip i, its label)``, augmented from
    a generator seeded by ``(seed, epoch, i)``: the encoder's transforms share
    one ``np.random.Generator`` (PYSKL's recipe: sampling, crop, flip), whose
    state is set from that seed before each sample, so a sample does not
    depend on what was encoded before it, in which process or in which order.
    """

    def __init__(self, clips: Sequence[Clip], config: TrainConfig, meta: Any) -> None:
        from skobj_ros.encoding import pipeline_for
        self.clips = list(clips)
        self.config = config
        self.rng = np.random.Generator(np.random.PCG64(0))
        self.pipeline = pipeline_for(meta, train=True, rng=self.rng, augment=config.shift_augment,
                                     person_selection=config.person_selection)
        self.crop_frames = int(round(config.temporal_crop * FPS))
        self.labels = np.array([int(c['label']) for c in clips], np.int64)

    def __len__(self) -> int:
        """Return the number of clips."""
        return len(self.clips)

    def __getitem__(self, key: Tuple[int, int]) -> Tuple[np.ndarray, np.int64]:
        """Return ``(input, label)`` of clip ``key[1]`` as augmented in epoch ``key[0]``."""
        epoch, index = int(key[0]), int(key[1])
        self.rng.bit_generator.state = np.random.PCG64(
            sample_seed(self.config.seed, epoch, index)).state
        clip = self.clips[index]
        if self.crop_frames and self.rng.random() < self.config.temporal_crop_prob:
            clip = temporal_crop(clip, self.crop_frames, self.rng)
        return self.pipeline(dict(clip))['imgs'], self.labels[index]


class EpochBatches:
    """
    The batches of ``(epoch, clip index)`` keys one rank trains on, epoch by epoch.

    A ``batch_sampler`` for ``torch.utils.data.DataLoader``: the indices come
    from ``DistributedSampler`` (shuffled by ``seed + epoch``), cut into
    ``batch_size`` per rank, and every rank stops after the same
    :attr:`steps_per_epoch` global steps, so no rank waits on a short last
    batch and no clip is trained twice in an epoch.  The last incomplete
    global batch is dropped (BatchNorm on a handful of clips is noise) unless
    the split is smaller than one global batch.
    """

    def __init__(self, num_clips: int, batch_size: int, seed: int, rank: int = 0,
                 world_size: int = 1) -> None:
        from torch.utils.data import DistributedSampler
        if num_clips < world_size:
            raise DataError(f'the train split has {num_clips} clips, fewer than the '
                            f'{world_size} processes')
        self.batch_size = min(int(batch_size), num_clips // world_size)
        self.world_size = int(world_size)
        self.steps_per_epoch = max(1, num_clips // (self.batch_size * self.world_size))
        self.epoch = 0
        self.sampler = DistributedSampler(range(num_clips), num_replicas=world_size, rank=rank,
                                          shuffle=True, seed=int(seed), drop_last=False)

    def set_epoch(self, epoch: int) -> None:
        """Make the next pass yield epoch ``epoch``'s batches."""
        self.epoch = int(epoch)
        self.sampler.set_epoch(self.epoch)

    def __len__(self) -> int:
        """Return the number of batches per epoch (the same on every rank)."""
        return self.steps_per_epoch

    def __iter__(self) -> Iterator[List[Tuple[int, int]]]:
        """Yield this rank's batches of the current epoch."""
        indices = list(self.sampler)[:self.steps_per_epoch * self.batch_size]
        for step in range(self.steps_per_epoch):
            chunk = indices[step * self.batch_size:(step + 1) * self.batch_size]
            yield [(self.epoch, i) for i in chunk]


def _worker_init(_: int) -> None:
    """Keep a loader worker to one thread: the training step owns the cores."""
    import cv2
    cv2.setNumThreads(1)


def make_loader(dataset: TrainSet, batches: EpochBatches, workers: int = 0,
                pin_memory: bool = False) -> Any:
    """
    Return the DataLoader of ``dataset`` over ``batches``.

    ``workers`` > 0 encodes in that many worker processes (kept for the whole
    run) beside the training step; 0 encodes in the training process, between
    steps.  The batches are the same either way.
    """
    from torch.utils.data import DataLoader
    return DataLoader(dataset, batch_sampler=batches, num_workers=int(workers),
                      pin_memory=pin_memory, persistent_workers=workers > 0,
                      worker_init_fn=_worker_init if workers > 0 else None,
                      prefetch_factor=2 if workers > 0 else None)


def shard(items: Sequence[Any], rank: int, world_size: int) -> List[Any]:
    """Return rank ``rank``'s share of ``items`` (every ``world_size``-th, from ``rank``)."""
    return list(items[rank::world_size])


def unshard(parts: Sequence[Sequence[Any]], total: Optional[int] = None) -> List[Any]:
    """Return the items :func:`shard` dealt into ``parts``, in their original order."""
    world_size = len(parts)
    total = sum(len(p) for p in parts) if total is None else total
    return [parts[i % world_size][i // world_size] for i in range(total)]
