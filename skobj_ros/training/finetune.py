"""
``train --init``: start from a trained checkpoint, also one that knows other classes.

A team starts from the bundled PC3D or 2D-CNN instead of from scratch. The
network must be the same (family, input channels, width, depth, object
classes): its backbone is what carries over; the input size may differ (both
networks end in global pooling). When the action classes differ, the backbone
is kept and the classifier head (the network's last linear layer) is made
new for the run's classes; a class whose name the checkpoint also has keeps
its row of the old head, so fine-tuning onto a subset or a superset of the
old classes loses nothing it learned. Either way the log says which.
"""

import numpy as np
from skobj_ros.training.config import TrainError

#: Checkpoint settings that fix the backbone: they must agree for --init.
BACKBONE_FIELDS = ('model_type', 'object_classes', 'joint_names', 'modality', 'clip_len',
                   'base_channels', 'stage_blocks')
#: Input sizes that may differ: both networks end in global pooling, so their weights fit any
#: size, and fine-tuning at a new one is how a network moves to it (FixRes).
SIZE_FIELDS = ('heatmap_size', 'input_size')


def head_name(model):
    """Return the module name of the classifier head: the network's last linear layer."""
    import torch
    names = [name for name, m in model.named_modules() if isinstance(m, torch.nn.Linear)]
    if not names:
        raise ValueError(f'{type(model).__name__} has no linear classifier head')
    return names[-1]


def _same(a, b):
    return tuple(np.ravel(a)) == tuple(np.ravel(b)) if a is not None and b is not None \
        else a is b


def _size(value):
    return 'x'.join(str(int(v)) for v in np.ravel(value)) if value is not None else 'none'


def init_from(model, meta, path, stream=None):
    """
    Load the weights of checkpoint ``path`` into ``model`` (built from ``meta``).

    Returns None when the classes are the same (every weight is taken), else
    a short description of the new head for the provenance. Raises
    TrainError when the backbones differ.
    """
    import torch
    from skobj_ros.networks.checkpoint import load_checkpoint
    loaded, theirs, _ = load_checkpoint(str(path))
    for key in BACKBONE_FIELDS:
        if not _same(getattr(theirs, key), getattr(meta, key)):
            raise TrainError(f'--init {path}: its {key} {getattr(theirs, key)!r} differs from '
                             f"this run's {getattr(meta, key)!r} (the backbone must be the same)")
    resized = [f'{key} {_size(getattr(theirs, key))} -> {_size(getattr(meta, key))}'
               for key in SIZE_FIELDS if not _same(getattr(theirs, key), getattr(meta, key))]
    if resized and stream is not None:
        print(f"--init {path}: fine-tuning at a new input size ({', '.join(resized)})",
              file=stream, flush=True)
    state = loaded.state_dict()
    if tuple(theirs.class_names) == tuple(meta.class_names):
        model.load_state_dict(state)
        return None
    head = head_name(model)
    prefix = head + '.'
    backbone = {k: v for k, v in state.items() if not k.startswith(prefix)}
    missing, unexpected = model.load_state_dict(backbone, strict=False)
    if unexpected or any(not k.startswith(prefix) for k in missing):
        raise TrainError(f'--init {path}: weights outside the head do not fit ({missing[:1]}'
                         f'{unexpected[:1]})')
    old = {name: i for i, name in enumerate(theirs.class_names)}
    shared = [(i, old[name]) for i, name in enumerate(meta.class_names) if name in old]
    layer = dict(model.named_modules())[head]
    with torch.no_grad():
        for new_row, old_row in shared:
            layer.weight[new_row] = state[prefix + 'weight'][old_row]
            layer.bias[new_row] = state[prefix + 'bias'][old_row]
    note = (f'new classifier head for {len(meta.class_names)} classes (the checkpoint has '
            f'{len(theirs.class_names)}; {len(shared)} shared by name kept their rows)')
    if stream is not None:
        print(f'--init {path}: backbone kept, {note}', file=stream, flush=True)
    return note
