"""What a model family is: the one object every family-specific rule is read from."""

from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Tuple, Type

import numpy as np
from skobj_ros.backends.base import Backend
from torch import nn

#: A checkpoint's :class:`~skobj_ros.networks.checkpoint.ModelMeta` (or a training
#: configuration): family modules import neither, because both import the families.
Meta = Any
#: A clip dict (``keypoint``, ``keypoint_score``, objects, ``img_shape``, ...).
Clip = Dict[str, Any]
#: An encoder: a clip dict in, the clip with the network input ``imgs`` out.
Encoder = Callable[[Clip], Clip]


@dataclass(frozen=True, eq=False)
class Family:
    """
    One classifier of the paper with everything that differs between them.

    The rest of the package never asks "which family is this?": it looks the
    family up (:func:`skobj_ros.families.get`, ``of_meta``, ``of_network``)
    and reads or calls what it needs here.  Callables take the checkpoint's
    :class:`~skobj_ros.networks.checkpoint.ModelMeta` (or a training
    configuration) so this module needs neither.
    """

    #: ``model_type`` in checkpoints, ``--model`` on the command line.
    name: str
    #: The family in tables and messages (``PC3D``, ``2D-CNN``).
    title: str
    #: Column order in the paper's tables (the 2D-CNN comes first there).
    paper_column: int

    # ------------------------------------------------------------------ network
    #: The network's class: :func:`~skobj_ros.families.of_network` recognizes a model by it.
    network: Type[nn.Module]
    #: ``build_network(meta, dropout)``: a freshly initialized network of ``meta``'s size.
    build_network: Callable[[Meta, float], nn.Module]
    #: Dimensions of one encoded window (4: ``[C, T, H, W]``, 3: ``[3, H, W]``).
    window_ndim: int

    # ------------------------------------------------------------------ checkpoint fields
    #: Metadata fields only this family uses; every other family must leave them None.
    settings: Tuple[str, ...]
    #: Values of metadata fields left None (``base_channels``, ``stage_blocks``, ...).
    defaults: Dict[str, Any]
    #: ``check_settings(meta, put)``: validate (and normalize with ``put``) this family's
    #: own settings; raises :class:`~skobj_ros.networks.metafields.CheckpointError`.
    check_settings: Callable[[Meta, Callable[[str, Any], None]], None]
    #: ``in_channels(meta)``: the network's input channels that ``meta`` implies.
    in_channels: Callable[[Meta], int]
    #: ``input_shape(meta)``: shape of one encoded window.
    input_shape: Callable[[Meta], Tuple[int, ...]]
    #: ``input_text(meta)``: the network input in words, for logs.
    input_text: Callable[[Meta], str]
    #: The metadata field ``--size`` sets (``heatmap_size`` / ``input_size``).
    size_field: str
    #: Values a random-weight (bring-up) checkpoint takes for settings that have no default.
    bringup: Dict[str, Any]
    #: make-checkpoint flags only this family takes: metadata field -> message when another
    #: family is given one.
    cli_only: Dict[str, str]

    # ------------------------------------------------------------------ encoder
    #: ``encoder(meta, object_mode, object_score_threshold, train, rng)``: the one encoder.
    encoder: Callable[[Meta, str, float, bool, Optional[np.random.Generator]], Encoder]
    #: Object modes the encoder offers, the default first.
    object_modes: Tuple[str, ...]

    # ------------------------------------------------------------------ backends
    #: The eager reference backend class.
    eager: Type[Backend]
    #: Every engine offered for fp32 / bf16, name -> backend class (``cls(model, dtype,
    #: input_shape=...)``).
    engines: Dict[str, Callable[..., Backend]]
    #: Engines tried, in this order, when none is forced (``fp32`` / ``bf16`` and ``auto``).
    auto_engines: Tuple[str, ...]
    #: Precisions ``auto`` tries, in order (bf16 only where the CPU has it natively).
    precisions: Tuple[str, ...] = ('bf16', 'fp32')
    #: Whether the peer engines (ONNX Runtime, OpenVINO) can run behind the sparse stem
    #: kernel: the network's ``after_stem`` ONNX export (:mod:`skobj_ros.backends.peers`).
    sparse_stem_front: bool = False

    # ------------------------------------------------------------------ training
    #: ``train --preset`` values (input size, width, batch size).
    train_presets: Dict[str, Dict[str, Any]] = field(default_factory=dict)
    #: Training defaults of settings left None (``stage_blocks``, ``object_mode``); the
    #: precision is every family's ``auto`` (:mod:`skobj_ros.training.device`).
    train_defaults: Dict[str, Any] = field(default_factory=dict)
    #: ``fit_input(train_clips)``: metadata fields fitted on the training split (may be {}).
    fit_input: Optional[Callable[[List[Clip]], Dict[str, Any]]] = None
    #: ``settings_of(config)``: this family's metadata settings from a training configuration.
    settings_of: Optional[Callable[[Meta], Dict[str, Any]]] = None
    #: Why an object mode outside :attr:`object_modes` is refused, for the one-line error.
    object_mode_note: str = ''
