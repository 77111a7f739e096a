"""
A run's resumable state beside ``last.safetensors``: optimizer and schedule, no pickle.

``last.state.safetensors`` holds the optimizer's tensors, ``last.state.json``
its scalars, the scheduler, the epoch and step reached, the history, the
configuration and the data set's hash.  No random generator is stored: the
sample order, every augmentation and every dropout mask of an epoch are
drawn from generators seeded by ``(seed, epoch, ...)`` (see
:mod:`skobj_ros.training.data`), so a run resumed at an epoch's end computes
what the uninterrupted run computes, with any number of processes.
"""

import json
import os
from pathlib import Path
from typing import Any, Dict, Mapping, Tuple

from skobj_ros.training.config import TrainError

#: Version 2: generators derived from (seed, epoch), none stored (1 stored numpy's and torch's).
STATE_VERSION = 2


def json_safe(value: Any) -> Any:
    """Return ``value`` with tuples as lists and keys as strings, for JSON."""
    if isinstance(value, (tuple, list)):
        return [json_safe(v) for v in value]
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    return value


def state_paths(checkpoint_path: Any) -> Tuple[Path, Path]:
    """Return the (tensor, json) state files that belong to a checkpoint."""
    stem = Path(checkpoint_path).with_suffix('')
    return (stem.with_name(stem.name + '.state.safetensors'),
            stem.with_name(stem.name + '.state.json'))


def save_state(checkpoint_path: Any, optimizer: Any, scheduler: Any,
               extra: Mapping[str, Any]) -> None:
    """
    Write the resumable state of the run whose last checkpoint is ``checkpoint_path``.

    Optimizer tensors are flattened to ``optimizer.<param index>.<name>``;
    everything else (param groups, scheduler, ``extra``) is JSON.  Both files
    are written to temporaries and renamed, tensors first, so a crash leaves
    the previous pair or a consistent new one referencing it.
    """
    import safetensors.torch
    import torch
    opt_state = optimizer.state_dict()
    tensors = {}
    scalars = {}
    for index, entry in opt_state['state'].items():
        for name, value in entry.items():
            if torch.is_tensor(value):
                tensors[f'optimizer.{index}.{name}'] = value.detach().cpu().contiguous()
            else:
                scalars[f'{index}.{name}'] = value
    state = {
        'version': STATE_VERSION,
        'optimizer_param_groups': json_safe(opt_state['param_groups']),
        'optimizer_scalars': json_safe(scalars),
        'scheduler': json_safe(scheduler.state_dict()),
        **extra,
    }
    tensor_path, json_path = state_paths(checkpoint_path)
    tmp = tensor_path.with_name(tensor_path.name + '.tmp')
    safetensors.torch.save_file(tensors, str(tmp))
    os.replace(tmp, tensor_path)
    tmp = json_path.with_name(json_path.name + '.tmp')
    tmp.write_text(json.dumps(state, indent=1))
    os.replace(tmp, json_path)


def read_state(checkpoint_path: Any) -> Tuple[Dict[str, Any], Dict[str, Any]]:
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
                         f'this skobj_ros reads {STATE_VERSION} (a run started by an older '
                         'version cannot be resumed; --init from its checkpoint starts anew)')
    return state, safetensors.torch.load_file(str(tensor_path))


def restore_state(state: Mapping[str, Any], tensors: Mapping[str, Any], optimizer: Any,
                  scheduler: Any) -> None:
    """Load what :func:`save_state` wrote into a fresh optimizer and scheduler."""
    per_param: Dict[int, Dict[str, Any]] = {}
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
