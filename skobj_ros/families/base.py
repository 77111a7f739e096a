"""What a model family is: the one object every family-specific rule is read from."""

from dataclasses import dataclass, field
from typing import Callable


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
    network: type
    #: ``build_network(meta, dropout)``: a freshly initialized network of ``meta``'s size.
    build_network: Callable
    #: Dimensions of one encoded window (4: ``[C, T, H, W]``, 3: ``[3, H, W]``).
    window_ndim: int

    # ------------------------------------------------------------------ checkpoint fields
    #: Metadata fields only this family uses; every other family must leave them None.
    settings: tuple
    #: Values of metadata fields left None (``base_channels``, ``stage_blocks``, ...).
    defaults: dict
    #: ``check_settings(meta, put)``: validate (and normalize with ``put``) this family's
    #: own settings; raises :class:`~skobj_ros.networks.metafields.CheckpointError`.
    check_settings: Callable
    #: ``in_channels(meta)``: the network's input channels that ``meta`` implies.
    in_channels: Callable
    #: ``input_shape(meta)``: shape of one encoded window.
    input_shape: Callable
    #: ``input_text(meta)``: the network input in words, for logs.
    input_text: Callable
    #: The metadata field ``--size`` sets (``heatmap_size`` / ``input_size``).
    size_field: str
    #: Values a random-weight (bring-up) checkpoint takes for settings that have no default.
    bringup: dict
    #: make-checkpoint flags only this family takes: metadata field -> message when another
    #: family is given one.
    cli_only: dict

    # ------------------------------------------------------------------ encoder
    #: ``encoder(meta, object_mode, object_score_threshold, train, rng)``: the one encoder.
    encoder: Callable
    #: Object modes the encoder offers, the default first.
    object_modes: tuple

    # ------------------------------------------------------------------ backends
    #: The eager reference backend class.
    eager: type
    #: Every engine offered for fp32 / bf16, name -> backend class.
    engines: dict
    #: Engines tried, in this order, when none is forced (``fp32`` / ``bf16`` and ``auto``).
    auto_engines: tuple
    #: Precisions ``auto`` tries, in order (bf16 only where the CPU has it natively).
    precisions: tuple = ('bf16', 'fp32')
    #: Whether the peer engines (ONNX Runtime, OpenVINO) can run behind the sparse stem
    #: kernel: the network's ``after_stem`` ONNX export (:mod:`skobj_ros.backends.peers`).
    sparse_stem_front: bool = False

    # ------------------------------------------------------------------ training
    #: ``train --preset`` values (input size, width, batch size).
    train_presets: dict = field(default_factory=dict)
    #: Training defaults of settings left None (``stage_blocks``, ``object_mode``); the
    #: precision is every family's ``auto`` (:mod:`skobj_ros.training.device`).
    train_defaults: dict = field(default_factory=dict)
    #: ``fit_input(train_clips)``: metadata fields fitted on the training split (may be {}).
    fit_input: Callable = None
    #: ``settings_of(config)``: this family's metadata settings from a training configuration.
    settings_of: Callable = None
    #: Why an object mode outside :attr:`object_modes` is refused, for the one-line error.
    object_mode_note: str = ''
