"""
The models' logits on fixed windows are those recorded before the commands moved (issue 34).

``data/golden_logits.json`` holds the logits of the bundled models and of two
seeded random checkpoints (``make_random_checkpoint``, one per family) on the
test clips of ``synth.generate_dataset(0, 2, seed=0)``, each encoded through
its checkpoint's own encoder, as main's code gave them before the layers
moved (commit 067603f).  A restructuring that changes what a window encodes
to, or what a network computes, fails here.  A bundled model that has been
retrained since (its sha256 differs) is skipped with a note; the random
checkpoints cover the code whatever the bundled weights are.
"""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from skobj_ros.datasets import synth
from skobj_ros.encoding import pipeline_for
from skobj_ros.networks.checkpoint import load_checkpoint, make_random_checkpoint
import torch

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = json.loads((Path(__file__).parent / 'data' / 'golden_logits.json').read_text())['models']
#: Float32 on the same code path: equal up to the summation order of the threads.
ATOL = 1e-4


@pytest.fixture(scope='module')
def clips():
    return synth.generate_dataset(0, 2, seed=0)['annotations']


def logits_of(path, clips):
    model, meta, _ = load_checkpoint(path)
    pipeline = pipeline_for(meta)
    rows = []
    with torch.no_grad():
        for clip in clips:
            window = torch.from_numpy(np.ascontiguousarray(pipeline(dict(clip))['imgs']))
            rows.append(model(window[None].float())[0].double().numpy())
    return np.stack(rows)


@pytest.mark.parametrize('name', ['pc3d_synth', 'cnn2d_synth'])
def test_bundled_models_give_the_recorded_logits(name, clips):
    path = ROOT / 'models' / f'{name}.safetensors'
    if hashlib.sha256(path.read_bytes()).hexdigest() != GOLDEN[name]['sha256']:
        pytest.skip(f'{name} was retrained since the logits were recorded')
    np.testing.assert_allclose(logits_of(path, clips), GOLDEN[name]['logits'], rtol=0, atol=ATOL)


@pytest.mark.parametrize('family', ['pc3d', 'cnn2d'])
def test_seeded_random_checkpoints_give_the_recorded_logits(family, clips, tmp_path):
    path = tmp_path / f'{family}.safetensors'
    make_random_checkpoint(path, seed=3, class_names=[f'c{i}' for i in range(5)],
                           model_type=family)
    np.testing.assert_allclose(logits_of(path, clips), GOLDEN[f'random_{family}']['logits'],
                               rtol=0, atol=ATOL)
