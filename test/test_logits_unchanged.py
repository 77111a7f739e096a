"""
The models' logits and a training run are those recorded before the commands moved (issue 34).

``data/golden_logits.json`` holds the logits of the bundled models and of two
seeded random checkpoints (``make_random_checkpoint``, one per family) on the
test clips of ``synth.generate_dataset(0, 2, seed=0)``, each encoded through
its checkpoint's own encoder, as main's code gave them before the layers
moved (commit 067603f); the bundled models' rows are re-recorded when they are
retrained (with their sha256).  A restructuring that changes what a window
encodes to, or what a network computes, fails here.  A bundled file that
differs from the recorded one fails too: retrain, then record its logits.  A two-epoch
training run on a tiny synthetic set gives the losses and scores recorded
from the same commit.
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
RECORDED = json.loads((Path(__file__).parent / 'data' / 'golden_logits.json').read_text())
GOLDEN = RECORDED['models']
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
    assert hashlib.sha256(path.read_bytes()).hexdigest() == GOLDEN[name]['sha256'], (
        f'{name} is not the file whose logits were recorded: record them again')
    np.testing.assert_allclose(logits_of(path, clips), GOLDEN[name]['logits'], rtol=0, atol=ATOL)


@pytest.mark.parametrize('family', ['pc3d', 'cnn2d'])
def test_seeded_random_checkpoints_give_the_recorded_logits(family, clips, tmp_path):
    path = tmp_path / f'{family}.safetensors'
    make_random_checkpoint(path, seed=3, class_names=[f'c{i}' for i in range(5)],
                           model_type=family)
    np.testing.assert_allclose(logits_of(path, clips), GOLDEN[f'random_{family}']['logits'],
                               rtol=0, atol=ATOL)


def test_a_training_run_gives_the_recorded_losses(tmp_path):
    from skobj_ros.training.config import TrainConfig
    from skobj_ros.training.loop import train
    torch.set_num_threads(1)
    data = tmp_path / 'tiny.pkl'
    labels = ('pick up leg', 'flip table', 'spin leg')
    synth.save_annotations(data, synth.generate_dataset(16, 6, seed=7, labels=labels))
    config = TrainConfig(clip_len=8, size=24, base_channels=4, epochs=2, batch_size=4, lr=5e-3,
                         precision='fp32', seed=0)
    result = train(data, tmp_path / 'run', config, progress=False, threads=1, device='cpu')
    got = [{k: e[k] for k in ('epoch', 'loss', 'mAcc', 'top1')} for e in result['history']]
    want = RECORDED['train']['history']
    assert [g['epoch'] for g in got] == [w['epoch'] for w in want]
    for g, w in zip(got, want):
        np.testing.assert_allclose([g['loss'], g['mAcc'], g['top1']],
                                   [w['loss'], w['mAcc'], w['top1']], rtol=1e-5, atol=1e-7)
