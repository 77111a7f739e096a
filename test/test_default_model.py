"""The bundled default model loads, matches the generator's classes and beats chance widely."""

import numpy as np
import pytest
from skobj_ros.datasets import synth
from skobj_ros.networks.checkpoint import load_checkpoint
from skobj_ros.paths import default_model_path
from skobj_ros.training.evaluate import evaluate_model
import torch

MODEL = default_model_path()
pytestmark = pytest.mark.skipif(
    MODEL is None, reason='models/pc3d_synth.safetensors is absent (train it: '
                          'docs/training.md)')

#: A seed no training set of the README uses, so subjects and clips are unseen.
HELD_OUT_SEED = 987


def test_default_model_describes_the_synthetic_task():
    _, meta, _ = load_checkpoint(MODEL)
    assert meta.class_names == synth.ACTIONS
    assert (meta.modality, meta.object_mode) == ('both', 'all')
    assert meta.provenance['dataset']['sha256']
    assert MODEL.stat().st_size < 10 * 1024 * 1024


def test_default_model_beats_chance_by_a_wide_margin():
    torch.set_num_threads(1)
    model, meta, _ = load_checkpoint(MODEL)
    clips = synth.generate_dataset(0, 2 * len(synth.ACTIONS), seed=HELD_OUT_SEED)['annotations']
    summary = evaluate_model(model, meta, clips, torch.device('cpu'), 'auto')
    chance = 1.0 / len(synth.ACTIONS)
    assert summary['classes_present'] == len(synth.ACTIONS)
    # 94-96 % on 450-clip held-out sets (docs/training.md); 30 clips here
    assert summary['top1'] >= 0.7 > 10 * chance, summary['top1']
    assert np.isfinite(summary['mAcc'])
