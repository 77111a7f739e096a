"""The shipped 2D-CNN model loads as a 2D-CNN, fits its size budget and beats chance widely."""

import numpy as np
import pytest
from skobj_ros.datasets import synth
from skobj_ros.networks.checkpoint import load_checkpoint
from skobj_ros.paths import find_share_file
from skobj_ros.training.evaluate import evaluate_model
import torch

MODEL = find_share_file('models/cnn2d_synth.safetensors')
pytestmark = pytest.mark.skipif(
    MODEL is None, reason='models/cnn2d_synth.safetensors is absent (docs/cnn2d.md)')

#: A seed no training set of the README uses, so subjects and clips are unseen.
HELD_OUT_SEED = 988


def test_shipped_cnn2d_describes_the_synthetic_task():
    _, meta, _ = load_checkpoint(MODEL)
    assert meta.model_type == 'cnn2d' and meta.class_names == synth.ACTIONS
    assert (meta.modality, meta.object_mode) == ('both', 'most_relevant')
    assert meta.c_max > meta.c_min and meta.provenance['dataset']['sha256']
    assert MODEL.stat().st_size <= 15 * 1024 * 1024


def test_shipped_cnn2d_beats_chance_by_a_wide_margin():
    torch.set_num_threads(1)
    model, meta, _ = load_checkpoint(MODEL)
    clips = synth.generate_dataset(0, 2 * len(synth.ACTIONS), seed=HELD_OUT_SEED)['annotations']
    summary = evaluate_model(model, meta, clips, torch.device('cpu'), 'fp32')
    chance = 1.0 / len(synth.ACTIONS)
    assert summary['classes_present'] == len(synth.ACTIONS)
    assert summary['top1'] > 5 * chance, summary['top1']
    assert np.isfinite(summary['mAcc'])
