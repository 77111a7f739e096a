"""
The paper's 2D-CNN (``model_type`` ``cnn2d``): VA-CNN's skeleton image into a ResNet-50.

Input: one ``[3, H, W]`` image per window
(:func:`~skobj_ros.encoding.skeleton_image.build_skeleton_image_pipeline`),
whose coordinate range ``c_min`` / ``c_max`` is fitted on the training
split and stored in the checkpoint; network
:class:`~skobj_ros.networks.cnn2d.CNN2D`; engines: the fused oneDNN 2D plan
and the folded channels-last module (:mod:`skobj_ros.backends.cnn2d`).
"""

from typing import Any, Callable, Dict, List, Optional

import numpy as np
from skobj_ros.backends.cnn2d import ChannelsLastCNN2D, EagerCNN2D, OneDNNCNN2D
from skobj_ros.encoding.skeleton_image import build_skeleton_image_pipeline, coordinate_range
from skobj_ros.families.base import Clip, Encoder, Family, Meta
from skobj_ros.networks.cnn2d import CNN2D
from skobj_ros.networks.metafields import choice_field, fail, float_field, ints_field

#: Image channels of the 2D-CNN input (R = x, G = y, B = 0).
CHANNELS = 3
#: One object per class: the only object mode of the skeleton image.
OBJECT_MODES = ('most_relevant',)


def _build_network(meta: Meta, dropout: float = 0.5) -> CNN2D:
    return CNN2D(meta.num_classes, in_channels=meta.in_channels,
                 base_channels=meta.base_channels, stage_blocks=meta.stage_blocks)


def _check_settings(meta: Meta, put: Callable[[str, Any], None]) -> None:
    put('input_size', ints_field('input_size', meta.input_size, 2, 16, 4096))
    put('c_min', float_field('c_min', meta.c_min, -1e9, 1e9))
    put('c_max', float_field('c_max', meta.c_max, -1e9, 1e9))
    if not meta.c_max > meta.c_min:
        fail('c_max', meta.c_max, f'greater than c_min ({meta.c_min})')
    choice_field('object_mode', meta.object_mode, OBJECT_MODES)


def _encoder(meta: Meta, object_mode: str, object_score_threshold: float, train: bool,
             rng: Optional[np.random.Generator]) -> Encoder:
    return build_skeleton_image_pipeline(
        meta.c_min, meta.c_max, tuple(meta.input_size), modality=meta.modality,
        object_mode=object_mode, object_score_threshold=object_score_threshold,
        train=train, rng=rng, num_joints=len(meta.joint_names),
        num_object_classes=len(meta.object_classes))


def _fit_input(train_clips: List[Clip]) -> Dict[str, Any]:
    c_min, c_max = coordinate_range(train_clips)
    return {'c_min': c_min, 'c_max': c_max}


FAMILY: Family = Family(
    name='cnn2d', title='2D-CNN', paper_column=0,
    network=CNN2D, build_network=_build_network, window_ndim=3,
    settings=('c_min', 'c_max', 'input_size'),
    defaults={'input_size': (224, 224), 'base_channels': 64, 'stage_blocks': (3, 4, 6, 3),
              'object_mode': 'most_relevant'},
    check_settings=_check_settings,
    in_channels=lambda meta: CHANNELS,
    input_shape=lambda meta: (meta.in_channels, *meta.input_size),
    input_text=lambda meta: f'skeleton image {meta.input_size[0]}x{meta.input_size[1]}',
    # A bring-up model's coordinate range: a 1920-pixel-wide image.
    size_field='input_size', bringup={'c_min': 0.0, 'c_max': 1920.0},
    cli_only={'c_min': '--c-min / --c-max are cnn2d settings',
              'c_max': '--c-min / --c-max are cnn2d settings'},
    encoder=_encoder, object_modes=OBJECT_MODES,
    eager=EagerCNN2D,
    engines={'onednn': OneDNNCNN2D, 'channels_last': ChannelsLastCNN2D},
    auto_engines=('onednn', 'channels_last'),
    # ``cpu``: a quarter-width ResNet-50 on 112x112 images, batch 16 (~70 samples/s on one
    # core here); ``full``: ResNet-50 at 224x224, VA-CNN's network.
    train_presets={'cpu': {'size': 112, 'base_channels': 16, 'batch_size': 16},
                   'full': {'size': 224, 'base_channels': 64, 'batch_size': 32}},
    train_defaults={'stage_blocks': (3, 4, 6, 3),
                    'object_mode': 'most_relevant'},
    fit_input=_fit_input,
    settings_of=lambda config: {'input_size': (config.size, config.size)},
    object_mode_note='the 2D-CNN encodes one object per class, only '
                     "'most_relevant' exists",
)
