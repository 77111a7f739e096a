"""
Checkpoints: safetensors weights plus the metadata needed to use them.

A checkpoint is one ``.safetensors`` file.  Its tensors are the network's
state dict (PC3D or the 2D-CNN, named by ``model_type``); its header
metadata holds, under ``skobj_ros``, the JSON of a :class:`ModelMeta`
(model type, class names, input encoding, network size, provenance).
Everything a node needs to encode heatmaps the way the network was trained is
therefore in the file, and a file can be checked against what a caller expects
before any weight is used.

Pickle-based formats (``torch.save`` ``.pt``/``.pth``, ``.pkl``, ``.ckpt``)
can run code when loaded, so they are refused by name and by content; nothing
here calls ``torch.load`` or ``pickle``.
"""

from dataclasses import asdict, dataclass, field, fields
import hashlib
import json
import math
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple, Union

import safetensors.torch
from skobj_ros import families
from skobj_ros.core.params import KEYPOINT_SCORE_RANGE, KEYPOINT_SCORE_THRESHOLD
from skobj_ros.errors import one_line
from skobj_ros.layout import COCO17_JOINTS, IKEA_OBJECT_CLASSES, MODALITIES
from skobj_ros.networks.checkfile import (MAX_HEADER_BYTES,  # noqa: F401
                                          parse_header as _parse_header, PICKLE_SUFFIXES,
                                          read_file as _read_file, SUFFIX, write_atomic)
from skobj_ros.networks.metafields import (CheckpointError, choice_field, fail, float_field,
                                           int_field, ints_field, is_int, names_field)
import torch
from torch import nn

#: Version of the metadata layout; bumped when a field changes meaning.  Schema 2 added
#: the model type and the 2D-CNN's encoding settings; schema-1 files are PC3D.
SCHEMA_VERSION = 4
#: The model families (:mod:`skobj_ros.families`): PoseConv3D's SlowOnly (heatmaps) and
#: VA-CNN's ResNet-50, the two classifiers of the paper.
MODEL_TYPES = families.NAMES
#: Fields schema 2 added, with the value a schema-1 file (written before the 2D-CNN
#: existed, so a PC3D one) implies.
_SCHEMA_2_FIELDS = {'model_type': families.pc3d.FAMILY.name, 'c_min': None, 'c_max': None,
                    'input_size': None}
#: Fields schema 3 added (the frame sampling), with the value a schema-2 file means: None, the
#: family's default (pc3d: end_density 1, uniform sampling as before).
_SCHEMA_3_FIELDS = {'end_density': None}
#: Fields schema 4 added (the keypoint score floor), with the value a schema-3 file means:
#: every joint with a score above 0 counted, as before the floor existed.
_SCHEMA_4_FIELDS = {'keypoint_score_threshold': 0.0}
#: Header-metadata key holding the ModelMeta JSON.
METADATA_KEY = 'skobj_ros'


def _check_schema(value: Any) -> None:
    if not is_int(value) or value < 1:
        fail('schema', value, 'a positive integer')
    if value > SCHEMA_VERSION:
        raise CheckpointError(
            f'metadata schema {value} is newer than this skobj_ros reads '
            f'({SCHEMA_VERSION}); update skobj_ros')


@dataclass(frozen=True)
class ModelMeta:
    """
    What a checkpoint was trained on and how its input must be encoded.

    Constructing one validates every field (raising :class:`CheckpointError`),
    so an invalid description can neither be saved nor loaded.  Sequences are
    stored as tuples.  ``model_type`` picks the network and its encoder:

    * ``pc3d``: heatmap volumes (``clip_len``, ``heatmap_size``, ``sigma``,
      ``end_density``: how the window's frames are sampled);
      ``in_channels`` = joints and/or object classes.
    * ``cnn2d``: VA-CNN skeleton images (``c_min``, ``c_max``: the training
      set's joint coordinate range; ``input_size``: the network's image),
      ``in_channels`` = 3, ``object_mode`` ``most_relevant`` only.

    Settings of the other model type must be None; settings left None get
    the model type's defaults (``base_channels`` 32 / 64, ``stage_blocks``
    (4, 6, 3) / (3, 4, 6, 3), ...).  ``in_channels`` is derived and, when
    given, must agree.
    """

    class_names: Sequence[str]
    joint_names: Sequence[str] = COCO17_JOINTS
    object_classes: Sequence[str] = IKEA_OBJECT_CLASSES
    modality: str = 'both'
    clip_len: Optional[int] = None
    heatmap_size: Optional[Sequence[int]] = None
    sigma: Optional[float] = None
    end_density: Optional[float] = None
    object_mode: Optional[str] = None
    object_score_threshold: float = 0.1
    keypoint_score_threshold: float = KEYPOINT_SCORE_THRESHOLD
    base_channels: Optional[int] = None
    stage_blocks: Optional[Sequence[int]] = None
    in_channels: Optional[int] = None
    provenance: Dict[str, Any] = field(default_factory=dict)
    schema: int = SCHEMA_VERSION
    model_type: str = families.DEFAULT
    c_min: Optional[float] = None
    c_max: Optional[float] = None
    input_size: Optional[Sequence[int]] = None

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        _check_schema(self.schema)
        family = families.get(choice_field('model_type', self.model_type, MODEL_TYPES))
        for name in families.foreign_settings(family.name):
            if getattr(self, name) is not None:
                fail(name, getattr(self, name), f'None for model_type {family.name!r} (a '
                     f'setting of the other model type)')
        for name, value in family.defaults.items():
            if getattr(self, name) is None:
                put(name, value)
        put('class_names', names_field('class_names', self.class_names, False))
        put('modality', choice_field('modality', self.modality, MODALITIES))
        put('joint_names', names_field('joint_names', self.joint_names,
                                       self.modality == 'objects'))
        put('object_classes', names_field('object_classes', self.object_classes,
                                          self.modality == 'skeleton'))
        family.check_settings(self, put)
        put('object_score_threshold', float_field(
            'object_score_threshold', self.object_score_threshold, 0.0, 1.0))
        put('keypoint_score_threshold', float_field(
            'keypoint_score_threshold', self.keypoint_score_threshold, *KEYPOINT_SCORE_RANGE))
        int_field('base_channels', self.base_channels, 1, 1024)
        blocks = len(family.defaults['stage_blocks'])
        put('stage_blocks', ints_field('stage_blocks', self.stage_blocks, blocks, 1, 64))
        derived = family.in_channels(self)
        if self.in_channels is None:
            put('in_channels', derived)
        elif not is_int(self.in_channels) or self.in_channels != derived:
            fail('in_channels', self.in_channels,
                 f'{derived} ({self.modality!r} with {len(self.joint_names)} joints and '
                 f'{len(self.object_classes)} object classes)')
        if not isinstance(self.provenance, dict):
            fail('provenance', self.provenance, 'a JSON object')
        try:
            # A JSON round trip normalizes tuples to lists, so a loaded meta equals the saved one.
            put('provenance', json.loads(json.dumps(self.provenance)))
        except (TypeError, ValueError) as e:
            raise CheckpointError(f"metadata field 'provenance' is not JSON-serializable: {e}")

    @property
    def family(self) -> families.Family:
        """Return the :class:`~skobj_ros.families.Family` this checkpoint belongs to."""
        return families.get(self.model_type)

    @property
    def num_classes(self) -> int:
        """Return the number of action classes the network predicts."""
        return len(self.class_names)

    @property
    def input_text(self) -> str:
        """Return the network input in words, for logs (``clip 48x56x56`` / ``image 224x224``)."""
        return self.family.input_text(self)

    @property
    def input_shape(self) -> Tuple[int, ...]:
        """Return the shape of one encoded window, ``[C, T, H, W]`` or ``[3, H, W]``."""
        return self.family.input_shape(self)

    def to_dict(self) -> Dict[str, Any]:
        """Return a JSON-ready dict (lists, not tuples) of every field."""
        d = asdict(self)
        for key, value in d.items():
            if isinstance(value, tuple):
                d[key] = list(value)
        return d

    @classmethod
    def from_dict(cls, d: Any) -> 'ModelMeta':
        """Build from :meth:`to_dict` output; every field must be present and valid."""
        if not isinstance(d, dict):
            raise CheckpointError(f'metadata must be a JSON object, got {type(d).__name__}')
        names = [f.name for f in fields(cls)]
        if 'schema' in d:
            _check_schema(d['schema'])  # a newer schema explains unknown fields better
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise CheckpointError(f'metadata has unknown field {unknown[0]!r}')
        if d.get('schema') == 1:  # written before the 2D-CNN existed: a PC3D checkpoint
            d = {**_SCHEMA_2_FIELDS, **d, 'schema': 2}
        if d.get('schema') == 2:  # written before end_density existed: uniform sampling
            d = {**_SCHEMA_3_FIELDS, **d, 'schema': 3}
        if d.get('schema') == 3:  # written before the keypoint floor existed: no floor
            d = {**_SCHEMA_4_FIELDS, **d, 'schema': SCHEMA_VERSION}
        missing = [n for n in names if n not in d]
        if missing:
            raise CheckpointError(f'metadata field {missing[0]!r} is missing')
        return cls(**d)


def build_model(meta: ModelMeta, dropout: float = 0.5) -> nn.Module:
    """Return a freshly initialized network (PC3D or 2D-CNN) of the size ``meta`` describes."""
    return meta.family.build_network(meta, dropout)


def _tensor_spec(meta: ModelMeta) -> Dict[str, Tuple[Tuple[int, ...], torch.dtype]]:
    """Names, shapes and dtypes of the state dict ``meta`` implies (no memory allocated)."""
    with torch.device('meta'):
        model = build_model(meta)
    return {k: (tuple(v.shape), v.dtype) for k, v in model.state_dict().items()}


def _size_text(meta: ModelMeta) -> str:
    return (f'{meta.model_type}, {meta.num_classes} classes, {meta.in_channels} input channels, '
            f'base_channels {meta.base_channels}, stage_blocks {list(meta.stage_blocks or ())}')


def _check_tensors(tensors: Mapping[str, torch.Tensor], meta: ModelMeta, where: str) -> None:
    """Raise on the first tensor that the network built from ``meta`` would not accept."""
    spec = _tensor_spec(meta)
    for name, (shape, dtype) in spec.items():
        if name not in tensors:
            raise CheckpointError(f'{where}: tensor {name!r} is missing ({_size_text(meta)})')
        tensor = tensors[name]
        if tuple(tensor.shape) != shape:
            raise CheckpointError(
                f'{where}: tensor {name!r} has shape {list(tensor.shape)} but the metadata '
                f'({_size_text(meta)}) needs {list(shape)}')
        if tensor.dtype != dtype:
            raise CheckpointError(
                f'{where}: tensor {name!r} has dtype {tensor.dtype} but {dtype} is needed')
    extra = [name for name in tensors if name not in spec]
    if extra:
        raise CheckpointError(f'{where}: unexpected tensor {extra[0]!r} ({_size_text(meta)})')


def checkpoint_id(path: Union[str, Path], data: bytes) -> str:
    """Return ``<stem>-<first 12 hex of sha256>``: short, stable and content-bound."""
    return f'{Path(path).stem}-{hashlib.sha256(data).hexdigest()[:12]}'


def save_checkpoint(path: Union[str, Path], model: nn.Module, meta: ModelMeta) -> str:
    """
    Write ``model``'s weights and ``meta`` atomically; return the checkpoint id.

    The state dict is checked against the network ``meta`` describes first, so
    a file whose metadata lies about its tensors is never written.  Tensors are
    stored as contiguous CPU copies (float32 for floating-point ones), whatever
    the model's device, dtype or memory format.
    """
    path = Path(path)
    if path.suffix != SUFFIX:
        raise CheckpointError(f'checkpoint path must end in {SUFFIX}: {path}')
    if not isinstance(meta, ModelMeta):
        raise CheckpointError(f'meta must be a ModelMeta, got {type(meta).__name__}')
    tensors: Dict[str, torch.Tensor] = {}
    for name, value in model.state_dict().items():
        value = value.detach().to('cpu')
        if value.is_floating_point():
            value = value.to(torch.float32)
        tensors[name] = value.contiguous()
    _check_tensors(tensors, meta, f'refusing to save {path}')
    # One key only: safetensors writes header metadata from a hash map, so several keys
    # would come out in a random order and the same weights would get different ids.
    header = {METADATA_KEY: json.dumps(meta.to_dict(), sort_keys=True)}
    data = safetensors.torch.save(tensors, metadata=header)
    write_atomic(path, data)
    return checkpoint_id(path, data)


def _meta_from_header(path: Union[str, Path], header: Dict[str, Any]) -> ModelMeta:
    metadata = header.get('__metadata__')
    if not isinstance(metadata, dict) or METADATA_KEY not in metadata:
        raise CheckpointError(
            f'{path} has no {METADATA_KEY!r} metadata; it is not a skobj_ros checkpoint')
    try:
        raw = json.loads(metadata[METADATA_KEY])
    except (TypeError, ValueError) as e:
        raise CheckpointError(f'{path}: checkpoint metadata is corrupt (invalid JSON: {e})')
    try:
        return ModelMeta.from_dict(raw)
    except CheckpointError as e:
        raise CheckpointError(f'{path}: {e}') from None


def _same(actual: Any, expected: Any) -> bool:
    if isinstance(actual, tuple):
        return isinstance(expected, (list, tuple)) and tuple(expected) == actual
    if isinstance(actual, float):
        return (isinstance(expected, (int, float)) and not isinstance(expected, bool)
                and math.isclose(actual, expected, rel_tol=1e-9, abs_tol=1e-12))
    return type(actual) is type(expected) and actual == expected


def check_expectations(meta: ModelMeta, expect: Optional[Mapping[str, Any]],
                       where: str = 'checkpoint') -> None:
    """
    Raise if ``meta`` contradicts any value in ``expect`` (``None`` values are skipped).

    Keys are ModelMeta field names plus ``num_classes``; unknown keys are a
    caller bug and raise too, rather than silently checking nothing.
    """
    if not expect:
        return
    allowed = {f.name for f in fields(ModelMeta)} | {'num_classes'}
    for key, expected in expect.items():
        if key not in allowed:
            raise CheckpointError(f'cannot check unknown checkpoint field {key!r}')
        if expected is None:
            continue
        actual = getattr(meta, key)
        if not _same(actual, expected):
            shown = list(actual) if isinstance(actual, tuple) else actual
            wanted = list(expected) if isinstance(expected, tuple) else expected
            raise CheckpointError(
                f'{where}: {key} is {shown!r} in the checkpoint but {wanted!r} is required',
                field=key)


def read_checkpoint_meta(path: Union[str, Path]) -> Tuple[ModelMeta, str]:
    """Return ``(meta, checkpoint_id)`` without loading any weights."""
    data = _read_file(path)
    meta = _meta_from_header(path, _parse_header(path, data))
    return meta, checkpoint_id(path, data)


def load_checkpoint(path: Union[str, Path], expect: Optional[Mapping[str, Any]] = None
                    ) -> Tuple[nn.Module, ModelMeta, str]:
    """
    Load a checkpoint; return ``(model, meta, checkpoint_id)``, the model in eval mode.

    ``expect`` holds values the caller relies on (``{'clip_len': 48,
    'num_classes': 33, ...}``); a contradiction raises before any weight is
    read.  The file is read once, so the id, the checks and the weights all
    describe the same bytes.
    """
    data = _read_file(path)
    meta = _meta_from_header(path, _parse_header(path, data))
    check_expectations(meta, expect, str(path))
    try:
        tensors = safetensors.torch.load(data)
    except Exception as e:  # safetensors raises its own error types; users get one line.
        raise CheckpointError(f'{path}: unreadable safetensors data ({one_line(e)})') from None
    _check_tensors(tensors, meta, str(path))
    model = build_model(meta)
    try:
        model.load_state_dict(tensors, strict=True)
    except RuntimeError as e:
        raise CheckpointError(f'{path}: weights do not fit the network ({e})') from None
    model.eval()
    return model, meta, checkpoint_id(path, data)


def _roles(model: nn.Module) -> Dict[str, str]:
    """Map state-dict prefixes to 'bn', 'bn_last' (a residual branch's last BN) or 'fc'."""
    roles = {}
    for name, module in model.named_modules():
        if isinstance(module, nn.modules.batchnorm._BatchNorm):
            last = name.endswith(('conv3.bn', 'bn3'))
            roles[name + '.'] = 'bn_last' if last else 'bn'
        elif isinstance(module, nn.Linear):
            roles[name + '.'] = 'fc'
    return roles


def _fill_random(model: nn.Module, generator: torch.Generator) -> None:
    """
    Overwrite every tensor with seeded values resembling a trained network.

    Unlike the training init (zeroed residual BN, tiny classifier) every branch
    contributes and logits spread over a few units, so bring-up and tests
    exercise the whole network.  Works for PC3D and the 2D-CNN alike (roles
    come from the module types, not from names).
    """
    roles = _roles(model)
    with torch.no_grad():
        for name, tensor in model.state_dict().items():
            shape = tensor.shape
            prefix, _, leaf = name.rpartition('.')
            role = roles.get(prefix + '.')
            if leaf == 'num_batches_tracked':
                tensor.zero_()
                continue
            if tensor.dim() in (4, 5):
                fan_out = shape[0] * math.prod(shape[2:])
                value = torch.randn(shape, generator=generator) * math.sqrt(2.0 / fan_out)
            elif role == 'bn_last' and leaf == 'weight':
                value = torch.rand(shape, generator=generator) * 0.3
            elif role == 'bn' and leaf == 'weight':
                value = 0.5 + 0.5 * torch.rand(shape, generator=generator)
            elif leaf == 'running_var':
                value = 0.5 + torch.rand(shape, generator=generator)
            elif role in ('bn', 'bn_last') and leaf in ('bias', 'running_mean'):
                value = 0.1 * torch.randn(shape, generator=generator)
            elif role == 'fc' and leaf == 'weight':
                value = torch.randn(shape, generator=generator) / math.sqrt(shape[1])
            else:
                value = 0.01 * torch.randn(shape, generator=generator)
            tensor.copy_(value)


def make_random_checkpoint(path: Union[str, Path], seed: int = 0,
                           class_names: Optional[Sequence[str]] = None,
                           clip_len: Optional[int] = None,
                           heatmap_size: Optional[Sequence[int]] = None,
                           modality: str = 'both', object_mode: Optional[str] = None,
                           base_channels: Optional[int] = None,
                           stage_blocks: Optional[Sequence[int]] = None,
                           joint_names: Sequence[str] = COCO17_JOINTS,
                           object_classes: Sequence[str] = IKEA_OBJECT_CLASSES,
                           sigma: Optional[float] = None, object_score_threshold: float = 0.1,
                           model_type: str = families.DEFAULT, c_min: Optional[float] = None,
                           c_max: Optional[float] = None,
                           input_size: Optional[Sequence[int]] = None
                           ) -> Tuple[ModelMeta, str]:
    """
    Write an untrained checkpoint with seeded weights; return ``(meta, checkpoint_id)``.

    For tests and bring-up without a trained model.  The file has no timestamp,
    so the same arguments give a byte-identical file (and the same id).
    ``class_names`` defaults to 33 placeholders, IKEA ASM's number of actions.
    Settings left None take the model type's defaults (:class:`ModelMeta`); a
    family's bring-up values fill settings without a default (a 2D-CNN's
    coordinate range: a 1920-pixel-wide image, (0, 1920)).
    """
    if class_names is None:
        class_names = [f'class_{i:02d}' for i in range(33)]
    bringup = families.get(model_type).bringup  # e.g. the 2D-CNN's coordinate range
    c_min = bringup.get('c_min') if c_min is None else c_min
    c_max = bringup.get('c_max') if c_max is None else c_max
    meta = ModelMeta(
        class_names=class_names, joint_names=joint_names, object_classes=object_classes,
        modality=modality, clip_len=clip_len, heatmap_size=heatmap_size, sigma=sigma,
        object_mode=object_mode, object_score_threshold=object_score_threshold,
        base_channels=base_channels, stage_blocks=stage_blocks, model_type=model_type,
        c_min=c_min, c_max=c_max, input_size=input_size,
        provenance={'command': 'make_random_checkpoint', 'seed': int(seed), 'dataset': None,
                    'epochs': 0, 'note': 'random weights, untrained'})
    model = build_model(meta)
    _fill_random(model, torch.Generator().manual_seed(int(seed)))
    return meta, save_checkpoint(path, model, meta)
