"""
Training on several processes with PyTorch's own DDP, started by ``torchrun``.

``torchrun --nproc-per-node N -m skobj_ros train ...`` sets ``RANK``,
``WORLD_SIZE``, ``LOCAL_RANK`` and the rendezvous address for every
process; :func:`init_world` reads them and joins the process group (gloo on
the CPU, NCCL on CUDA, one GPU per process by ``LOCAL_RANK``).  Without
them a run is one process and nothing here touches ``torch.distributed``.
Rank 0 alone writes checkpoints, the log and the provenance; every rank
trains its share of each global batch and evaluates its share of the test
split, and the results are gathered so that all ranks take the same
decisions (best epoch, early end).

BatchNorm: by default (``TrainConfig.sync_batchnorm``) its training
statistics are taken over the global batch, as one process would take them
-- PyTorch's SyncBatchNorm on CUDA, :class:`GlobalBatchNorm` on the CPU
(SyncBatchNorm refuses CPU tensors) -- so N processes x batch B compute
what one process with batch N x B computes, to float rounding and the
dropout masks (drawn per process).  Per-process statistics (PyTorch's
default, ``--no-sync-batchnorm``) make small per-process batches drift:
measured on a 96-clip set, 2 x 8 against 1 x 16 ended 16.7 points of mAcc
apart.
"""

from dataclasses import dataclass
import os
from typing import Any, List, Optional, Tuple

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class World:
    """Which process this is among how many (``rank`` 0 of 1 without torchrun)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: Optional[str] = None

    @property
    def is_main(self) -> bool:
        """Return whether this process writes the run's files (rank 0)."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        """Return whether a process group is in use (world size above 1)."""
        return self.backend is not None


def launched_by_torchrun() -> bool:
    """Return whether the environment names a process group (``torchrun`` sets WORLD_SIZE)."""
    return int(os.environ.get('WORLD_SIZE', '1') or 1) > 1


def init_world(device: Any) -> Tuple[World, Any]:
    """
    Join torchrun's process group if there is one; return ``(world, device)``.

    On CUDA each process takes the GPU of its ``LOCAL_RANK``.  A CUDA
    ``device`` with fewer GPUs than local processes is refused with one line.
    """
    if not launched_by_torchrun():
        return World(), device
    rank, world_size = int(os.environ['RANK']), int(os.environ['WORLD_SIZE'])
    local_rank = int(os.environ.get('LOCAL_RANK', rank))
    if device.type == 'cuda':
        if local_rank >= torch.cuda.device_count():
            raise RuntimeError(f'LOCAL_RANK {local_rank}: only {torch.cuda.device_count()} '
                               'CUDA devices (one per process)')
        device = torch.device('cuda', local_rank)
        torch.cuda.set_device(device)
        backend = 'nccl'
    else:
        backend = 'gloo'
    if not dist.is_initialized():
        dist.init_process_group(backend)
    return World(rank, world_size, local_rank, backend), device


class _SumOverRanks(torch.autograd.Function):
    """All-reduce (sum) whose gradient is the all-reduced gradient: d(sum_r x_r) / d x_r = 1."""

    @staticmethod
    def forward(ctx: Any, x: Any) -> Any:  # noqa: D102 - autograd's
        out = x.clone()
        dist.all_reduce(out)
        return out

    @staticmethod
    def backward(ctx: Any, grad: Any) -> Any:  # noqa: D102 - autograd's
        out = grad.clone()
        dist.all_reduce(out)
        return out


class GlobalBatchNorm(torch.nn.BatchNorm3d):
    """
    BatchNorm whose training statistics span every process's share of the batch (gloo, CPU).

    The per-channel sums, sums of squares and counts of the local batch are
    summed over the ranks by a differentiable all-reduce, so the
    normalization and its gradient are those of the global batch (every
    rank's loss depends on every rank's inputs through them, so the
    gradient of the sums is summed over the ranks too); running statistics
    are updated with the global mean and unbiased variance, as one
    process's BatchNorm would.  Parameters and buffers are BatchNorm's, so
    state dicts load either way.  In eval mode it is plain BatchNorm.
    """

    def _check_input_dim(self, x: Any) -> None:
        """Take any ``[N, C, ...]`` input: one class stands in for BatchNorm2d and 3d."""
        if x.dim() < 2:
            raise ValueError(f'expected at least 2D input (got {x.dim()}D input)')

    def forward(self, x: Any) -> Any:
        """Normalize ``x`` by the global batch's statistics (training) or the running ones."""
        if not self.training:
            return super().forward(x)
        channels = x.shape[1]
        dims = [0] + list(range(2, x.dim()))
        count = torch.full((1,), x.numel() / channels, dtype=x.dtype, device=x.device)
        stats = _SumOverRanks.apply(torch.cat([x.sum(dims), (x * x).sum(dims), count]))
        n = stats[-1]
        mean = stats[:channels] / n
        var = (stats[channels:2 * channels] / n - mean * mean).clamp_min(0)
        if self.track_running_stats:
            with torch.no_grad():
                self.num_batches_tracked += 1
                momentum = self.momentum if self.momentum is not None else \
                    1.0 / float(self.num_batches_tracked)
                self.running_mean.mul_(1 - momentum).add_(momentum * mean.detach())
                unbiased = var.detach() * (n / (n - 1)).clamp_min(1)
                self.running_var.mul_(1 - momentum).add_(momentum * unbiased)
        shape = [1, channels] + [1] * (x.dim() - 2)
        y = (x - mean.view(shape)) * torch.rsqrt(var + self.eps).view(shape)
        if self.affine:
            y = y * self.weight.view(shape) + self.bias.view(shape)
        return y


def global_batchnorm(model: Any, device: Any) -> Any:
    """Return ``model`` with every BatchNorm taking its statistics over all processes."""
    if device.type == 'cuda':
        return torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
    norms = (torch.nn.BatchNorm1d, torch.nn.BatchNorm2d, torch.nn.BatchNorm3d)
    for name, child in list(model.named_children()):
        if isinstance(child, norms) and not isinstance(child, GlobalBatchNorm):
            new = GlobalBatchNorm(child.num_features, child.eps, child.momentum, child.affine,
                                  child.track_running_stats)
            new.load_state_dict(child.state_dict())
            new.train(child.training)
            setattr(model, name, new.to(device))
        else:
            global_batchnorm(child, device)
    return model


def wrap(model: Any, world: World, device: Any, sync_batchnorm: bool = True) -> Any:
    """
    Return ``model`` inside DistributedDataParallel when several processes train it.

    ``sync_batchnorm`` first makes its BatchNorm statistics global
    (:func:`global_batchnorm`); the modules keep their names, so the saved
    state dict is the same.
    """
    if not world.distributed:
        return model
    if sync_batchnorm:
        model = global_batchnorm(model, device)
    from torch.nn.parallel import DistributedDataParallel
    ids = [device.index] if device.type == 'cuda' else None
    # Gradients as views of the reducer's buckets: no copy, and the channels-last parameters'
    # strides are the buckets' (a contiguous gradient would draw DDP's stride warning).
    return DistributedDataParallel(model, device_ids=ids, gradient_as_bucket_view=True)


def unwrap(model: Any) -> Any:
    """Return the network inside a DDP wrapper (the one whose weights are saved)."""
    return getattr(model, 'module', model)


def mean(world: World, values: List[float]) -> List[float]:
    """Return the mean over ranks of each of ``values`` (the values themselves on one rank)."""
    if not world.distributed:
        return list(values)
    t = torch.tensor(values, dtype=torch.float64)
    dist.all_reduce(t)
    return (t / world.world_size).tolist()


def gather(world: World, obj: Any) -> List[Any]:
    """Return every rank's ``obj``, in rank order, on every rank."""
    if not world.distributed:
        return [obj]
    out: List[Any] = [None] * world.world_size
    dist.all_gather_object(out, obj)
    return out


def sync_buffers(world: World, model: Any) -> None:
    """
    Give every rank rank 0's buffers (BatchNorm's running statistics) before an evaluation.

    DDP broadcasts them at the start of each training forward, so after the
    last step each rank holds its own last update; the saved (rank 0's) are
    the ones every rank must score with.
    """
    if world.distributed:
        for buffer in unwrap(model).buffers():
            dist.broadcast(buffer, 0)


def barrier(world: World) -> None:
    """Wait for every rank (nothing on one process)."""
    if world.distributed:
        dist.barrier()


def close(world: World) -> None:
    """Leave the process group."""
    if world.distributed:
        if dist.is_initialized():
            dist.destroy_process_group()
