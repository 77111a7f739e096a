"""
What a training run computes: :class:`TrainConfig`, its presets and defaults, one check each.

Everything that decides a run's result is a field here and is stored with
every checkpoint (``provenance.config``) and every resumable state, so a
run can be repeated or continued from its files alone.  How many processes
train it (``torchrun``'s world size) and how many workers encode for it are
not fields: they change speed, not what is computed (the global batch, the
sample order and every augmentation are fixed by the configuration and the
seed, see :mod:`skobj_ros.training.data`).
"""

from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping, Optional

from skobj_ros import families
from skobj_ros.core.params import KEYPOINT_SCORE_RANGE, KEYPOINT_SCORE_THRESHOLD
from skobj_ros.core.persons import PERSON_SELECTIONS
from skobj_ros.encoding.sampling import END_DENSITY_RANGE
from skobj_ros.layout import MODALITIES, OBJECT_MODES
from skobj_ros.training.device import PRECISIONS

#: Input size and width per preset, of the default family (the other families' are in
#: :mod:`skobj_ros.families`, ``Family.train_presets``, with their per-family defaults).
PRESETS = families.get(families.DEFAULT).train_presets
OPTIMIZERS = ('adamw', 'sgd')
#: Max learning rate of the OneCycle schedule per optimizer (batch 8).
DEFAULT_LR = {'adamw': 1e-3, 'sgd': 0.05}
DEFAULT_WEIGHT_DECAY = {'adamw': 1e-2, 'sgd': 3e-4}
#: Frame rate of the training clips (``--temporal-crop`` seconds -> frames).
FPS = 25.0


class TrainError(ValueError):
    """A training run cannot start or resume as asked; ``str(e)`` is one line for users."""


@dataclass
class TrainConfig:
    """Everything that decides what a run computes (stored with every checkpoint)."""

    modality: str = 'both'
    object_mode: Optional[str] = None    # None: the family's (Family.train_defaults)
    clip_len: int = PRESETS['cpu']['clip_len']
    size: int = PRESETS['cpu']['size']
    base_channels: int = PRESETS['cpu']['base_channels']
    stage_blocks: Optional[tuple] = None  # None: the family's
    epochs: int = 12
    #: Clips per optimizer step and process: the global batch is this times the world size.
    batch_size: int = PRESETS['cpu']['batch_size']
    optimizer: str = 'adamw'
    lr: Optional[float] = None            # None: DEFAULT_LR[optimizer]
    weight_decay: Optional[float] = None  # None: DEFAULT_WEIGHT_DECAY[optimizer]
    warmup: float = 0.1
    grad_clip: float = 40.0
    label_smoothing: float = 0.0
    dropout: float = 0.5
    #: 'auto': bf16 only where the hardware computes it (CUDA, AMX / AVX512-BF16), else fp32.
    precision: str = 'auto'
    seed: int = 0
    temporal_crop: float = 0.0  # seconds; 0 = whole clips
    temporal_crop_prob: float = 0.5
    sigma: float = 0.6
    end_density: Optional[float] = None   # pc3d: None = 1, PYSKL's uniform frame sampling
    object_score_threshold: float = 0.1
    keypoint_score_threshold: float = KEYPOINT_SCORE_THRESHOLD  # joints below it are missing
    person_selection: Optional[str] = None  # None: the data set's record, else DEFAULT_SELECTION
    shift_augment: float = 0.0  # probability of each camera-pipeline shift (encoding/shifts.py)
    train_split: str = 'train'
    test_split: str = 'test'
    eval_batch_size: int = 16
    model: str = families.DEFAULT
    #: Several processes: BatchNorm statistics over the global batch (what one process
    #: computes); False = per process, PyTorch's default (no effect on one process).
    sync_batchnorm: bool = True

    def __post_init__(self) -> None:
        if self.model not in families.NAMES:
            raise TrainError(f'model={self.model!r}: must be one of {families.NAMES}')
        family = families.get(self.model)
        defaults = family.train_defaults
        if self.object_mode is None:
            self.object_mode = defaults['object_mode']
        if self.stage_blocks is None:
            self.stage_blocks = defaults['stage_blocks']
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
            ('dropout', 0 <= self.dropout < 1, 'in [0, 1)'),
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

    def to_dict(self) -> dict:
        """Return a JSON-ready dict."""
        d = asdict(self)
        d['stage_blocks'] = list(self.stage_blocks)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> 'TrainConfig':
        """Rebuild from :meth:`to_dict` output (unknown keys are an error)."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise TrainError(f'stored training config has unknown field {unknown[0]!r}')
        return cls(**d)


def config_from_args(values: Any) -> TrainConfig:
    """
    Return the TrainConfig of ``values.preset``, overridden by ``values``' non-None attributes.

    ``values`` is a parsed command line (any object with ``preset`` and
    TrainConfig's field names as attributes): the family's preset first, then
    every value given.
    """
    model = getattr(values, 'model', None) or families.DEFAULT
    merged = dict(families.get(model).train_presets[getattr(values, 'preset', 'cpu')])
    merged['model'] = model
    for f in fields(TrainConfig):
        given = getattr(values, f.name, None)
        if given is not None:
            merged[f.name] = given
    return TrainConfig(**merged)
