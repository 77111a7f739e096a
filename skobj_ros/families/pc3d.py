"""
PoseConv3D's SlowOnly on heatmap volumes (``model_type`` ``pc3d``): the default family.

Input: ``[C, T, H, W]`` heatmaps of joints and/or object classes
(:func:`~skobj_ros.encoding.pipeline.build_pipeline`, PYSKL's recipe); network
:class:`~skobj_ros.networks.pc3d.PC3D`; engines: the fused oneDNN plan (with
the sparse stem), folded channels-last PyTorch, and ``torch.compile`` on request.
"""

from typing import Any, Callable, Optional

import numpy as np
from skobj_ros.backends.base import EagerBackend
from skobj_ros.backends.engines import ChannelsLastBackend, CompiledBackend
from skobj_ros.backends.onednn import OneDNNBackend
from skobj_ros.encoding.pipeline import build_pipeline
from skobj_ros.encoding.sampling import END_DENSITY_RANGE
from skobj_ros.families.base import Encoder, Family, Meta
from skobj_ros.layout import num_channels, OBJECT_MODES
from skobj_ros.networks.metafields import choice_field, float_field, int_field, ints_field
from skobj_ros.networks.pc3d import PC3D


def _build_network(meta: Meta, dropout: float = 0.5) -> PC3D:
    return PC3D(meta.in_channels, meta.num_classes, base_channels=meta.base_channels,
                stage_blocks=meta.stage_blocks, dropout=dropout)


def _check_settings(meta: Meta, put: Callable[[str, Any], None]) -> None:
    int_field('clip_len', meta.clip_len, 1, 1024)
    put('heatmap_size', ints_field('heatmap_size', meta.heatmap_size, 2, 8, 1024))
    put('sigma', float_field('sigma', meta.sigma, 0.0, 100.0, low_open=True))
    put('end_density', float_field('end_density', meta.end_density, *END_DENSITY_RANGE))
    choice_field('object_mode', meta.object_mode, OBJECT_MODES)


def _encoder(meta: Meta, object_mode: str, object_score_threshold: float, train: bool,
             rng: Optional[np.random.Generator]) -> Encoder:
    return build_pipeline(
        clip_len=meta.clip_len, heatmap_size=tuple(meta.heatmap_size), modality=meta.modality,
        object_mode=object_mode, object_score_threshold=object_score_threshold,
        sigma=meta.sigma, train=train, rng=rng, num_joints=len(meta.joint_names),
        num_object_classes=len(meta.object_classes), end_density=meta.end_density)


FAMILY: Family = Family(
    name='pc3d', title='PC3D', paper_column=1,
    network=PC3D, build_network=_build_network, window_ndim=4,
    settings=('clip_len', 'heatmap_size', 'sigma', 'end_density'),
    # end_density 1: files written before it existed sample as PYSKL does
    defaults={'clip_len': 48, 'heatmap_size': (56, 56), 'sigma': 0.6, 'end_density': 1.0,
              'base_channels': 32, 'stage_blocks': (4, 6, 3), 'object_mode': 'all'},
    check_settings=_check_settings,
    in_channels=lambda meta: num_channels(meta.modality, len(meta.joint_names),
                                          len(meta.object_classes)),
    input_shape=lambda meta: (meta.in_channels, meta.clip_len, *meta.heatmap_size),
    input_text=lambda meta: f'clip {meta.clip_len}x{meta.heatmap_size[0]}x'
                            f'{meta.heatmap_size[1]}',
    size_field='heatmap_size', bringup={},
    cli_only={'clip_len': '--clip-len is a pc3d setting (the 2D-CNN takes whole windows)'},
    encoder=_encoder, object_modes=OBJECT_MODES,
    eager=EagerBackend,
    engines={'onednn': OneDNNBackend, 'channels_last': ChannelsLastBackend,
             'compile': CompiledBackend},
    auto_engines=('onednn', 'channels_last'),
    sparse_stem_front=True,
    # ``cpu`` is the default model's: on a 2-core CPU more clips and epochs at 16x24x24 beat
    # fewer at 32x48x48 (10x the cost per sample; docs on training); ``full`` is the paper's
    # network and input.
    train_presets={'cpu': {'clip_len': 16, 'size': 24, 'base_channels': 16, 'batch_size': 16},
                   'full': {'clip_len': 48, 'size': 56, 'base_channels': 32}},
    # No precision here: every family trains at TrainConfig's 'auto' (bf16 only where native).
    train_defaults={'stage_blocks': (4, 6, 3), 'object_mode': 'all'},
    fit_input=lambda train_clips: {},
    settings_of=lambda config: {'clip_len': config.clip_len,
                                'heatmap_size': (config.size, config.size),
                                'sigma': config.sigma, 'end_density': config.end_density},
)
