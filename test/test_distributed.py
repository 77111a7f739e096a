"""
Training that scales out: the same batches on any world size, DDP over gloo, workers, resume.

The equal-results test runs ``torchrun`` with two processes (gloo on this
CPU) against one process with the same global batch, on the same data and
seed, and asserts the same mAcc within 1 point and loss curves within
:data:`LOSS_ATOL` per epoch.  BatchNorm takes its statistics over the
global batch (the default), dropout is off (its masks are drawn per
process), so what is left is float rounding: the order of the reductions,
which also differs between one process on 1 and on 2 threads.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from skobj_ros.datasets import synth
from skobj_ros.training.config import TrainConfig
from skobj_ros.training.data import EpochBatches, make_loader, TrainSet
from skobj_ros.training.loop import make_meta
import torch

LABELS = ('pick up leg', 'flip table', 'spin leg')
#: Per-epoch |difference| allowed between the mean losses of 2 x 2 and 1 x 4 (measured: 0.001,
#: 0.009, 0.006 over the 3 epochs; one process on 1 against 2 threads: 0.0001, 0.004, 0.004).
LOSS_ATOL = 0.02


def test_every_world_size_trains_on_the_same_global_batches():
    one = EpochBatches(100, 16, seed=3)
    two = [EpochBatches(100, 8, seed=3, rank=r, world_size=2) for r in range(2)]
    assert one.steps_per_epoch == two[0].steps_per_epoch == two[1].steps_per_epoch == 6
    for epoch in range(3):
        for b in [one] + two:
            b.set_epoch(epoch)
        single = list(one)
        per_rank = [list(b) for b in two]
        for step, batch in enumerate(single):
            merged = sorted(per_rank[0][step] + per_rank[1][step])
            assert merged == sorted(batch), (epoch, step)
        flat = [i for batch in single for _, i in batch]
        assert len(set(flat)) == len(flat) == 96  # no clip twice in an epoch
        assert {e for batch in single for e, _ in batch} == {epoch}
    one.set_epoch(0)
    first = list(one)
    one.set_epoch(1)
    assert list(one) != first  # every epoch its own order


def _tiny_set(tmp_path, train_per_class=8, test_per_class=2):
    path = tmp_path / 'data.pkl'
    synth.save_annotations(path, synth.generate_dataset(train_per_class, test_per_class, seed=7,
                                                        labels=LABELS))
    return path


def test_a_sample_is_the_same_in_any_order_and_in_loader_workers(tmp_path):
    from skobj_ros.datasets.annotations import load_annotations, split_clips
    data = load_annotations(_tiny_set(tmp_path))
    clips = split_clips(data, 'train')
    config = TrainConfig(clip_len=8, size=24, base_channels=4, batch_size=4, seed=5,
                         temporal_crop=1.0)
    meta = make_meta(config, data['classes'], data['object_classes'], {})
    dataset = TrainSet(clips, config, meta)
    first, _ = dataset[(2, 3)]
    dataset[(2, 4)], dataset[(0, 3)]
    again, _ = dataset[(2, 3)]
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, dataset[(3, 3)][0])  # another epoch, another draw
    batches = EpochBatches(len(clips), 4, seed=5)
    batches.set_epoch(2)
    here = list(make_loader(dataset, batches, workers=0))
    elsewhere = list(make_loader(dataset, batches, workers=2))
    assert len(here) == len(elsewhere) == batches.steps_per_epoch
    for (x0, y0), (x1, y1) in zip(here, elsewhere):
        torch.testing.assert_close(x0, x1, rtol=0, atol=0)
        assert torch.equal(y0, y1)


def _train(args, out, processes=1, extra=()):
    env = dict(os.environ, GLOO_SOCKET_IFNAME='lo', OMP_NUM_THREADS='1')
    launcher = [sys.executable, '-m', 'skobj_ros']
    if processes > 1:
        launcher = [sys.executable, '-m', 'torch.distributed.run', '--standalone',
                    '--nproc-per-node', str(processes), '-m', 'skobj_ros']
    proc = subprocess.run(launcher + ['train', *args, '--out', str(out), *extra],
                          capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [json.loads(line) for line in (out / 'log.jsonl').read_text().splitlines()]
    return rows, proc


#: A standing COCO-17 body (normalized, y down): class 1 raises both arms over the head.
BODY = np.array([[0, -1.6], [-.05, -1.65], [.05, -1.65], [-.1, -1.62], [.1, -1.62], [-.2, -1.4],
                 [.2, -1.4], [-.25, -1.1], [.25, -1.1], [-.25, -.85], [.25, -.85], [-.15, -.9],
                 [.15, -.9], [-.15, -.45], [.15, -.45], [-.15, 0], [.15, 0]])


def _arms_set(path, train=64, test=32, frames=12):
    """Save a two-class set a few epochs learn completely: arms down / arms up, anywhere."""
    from skobj_ros.datasets.annotations import save_annotations
    rng = np.random.default_rng(0)
    clips = []
    for i in range(train + test):
        label = i % 2
        kp = np.repeat(BODY[None], frames, 0)
        if label:
            kp[:, 7:11] = [[-.3, -1.8], [.3, -1.8], [-.3, -2.1], [.3, -2.1]]
        kp = (kp + rng.normal(0, .02, kp.shape)) * rng.uniform(150, 300) + \
            [rng.uniform(400, 1500), rng.uniform(700, 1000)]
        clips.append({'frame_dir': f'clip{i}', 'label': label, 'img_shape': (1080, 1920),
                      'original_shape': (1080, 1920), 'total_frames': frames,
                      'keypoint': kp[None].astype(np.float32),
                      'keypoint_score': np.ones((1, frames, 17), np.float32)})
    save_annotations(path, {'split': {'train': [c['frame_dir'] for c in clips[:train]],
                                      'test': [c['frame_dir'] for c in clips[train:]]},
                            'annotations': clips, 'classes': ('arms down', 'arms up')})
    return path


@pytest.fixture(scope='module')
def equal_runs(tmp_path_factory):
    """One process x batch 4 straight; two x 2 for 2 epochs, resumed by one to the end."""
    tmp = tmp_path_factory.mktemp('ddp')
    data = _arms_set(tmp / 'arms.pkl')
    # Dropout off: its masks are drawn per process, the one difference left by design. fp32:
    # on a CPU with native bf16 auto trains in bf16, whose rounding differs with the batch split.
    common = ['--data', str(data), '--modality', 'skeleton', '--clip-len', '8', '--size', '24',
              '--base-channels', '4', '--epochs', '3', '--lr', '1e-2', '--dropout', '0',
              '--precision', 'fp32', '--seed', '0', '--threads', '1', '--no-progress']
    one, _ = _train(common + ['--batch-size', '4'], tmp / 'one')
    two, proc = _train(common + ['--batch-size', '2', '--stop-after', '2'], tmp / 'two',
                       processes=2)
    resumed, _ = _train(['--data', str(data), '--resume', str(tmp / 'two' / 'last.safetensors'),
                         '--threads', '1', '--no-progress'], tmp / 'two')
    return {'one': one, 'two': resumed, 'stderr': proc.stderr, 'dir': tmp / 'two'}


def test_two_processes_match_one_with_the_same_global_batch(equal_runs):
    one, two = equal_runs['one'], equal_runs['two']
    assert [r['step'] for r in one] == [r['step'] for r in two] == [16, 32, 48]
    assert [r['world_size'] for r in two] == [2, 2, 1]
    for a, b in zip(one, two):
        assert b['loss'] == pytest.approx(a['loss'], abs=LOSS_ATOL), (a, b)
        assert b['lr'] == pytest.approx(a['lr'], rel=1e-9)
    assert one[-1]['mAcc'] >= 0.9  # a model that learned: its mAcc means something
    assert abs(one[-1]['mAcc'] - two[-1]['mAcc']) <= 0.01, (one[-1], two[-1])


def test_rank_zero_alone_writes_and_logs(equal_runs):
    from skobj_ros.networks.checkpoint import load_checkpoint
    stderr = equal_runs['stderr']
    assert stderr.count('epoch 1/3 ') == 1  # one rank prints
    assert 'train: device cpu' in stderr and 'world size 2' in stderr
    _, meta, _ = load_checkpoint(equal_runs['dir'] / 'last.safetensors')
    assert meta.provenance['world_size'] == 1  # the resumed session's
    assert meta.provenance['config']['batch_size'] == 4  # the global batch, as stored
    assert len(meta.provenance['resumed']) == 1
    assert sorted(p.name for p in equal_runs['dir'].iterdir()) == [
        'best.safetensors', 'last.safetensors', 'last.state.json', 'last.state.safetensors',
        'log.jsonl']


@pytest.mark.skipif(not torch.cuda.is_available(),
                    reason='the CUDA path (bf16 autocast, pinned memory, NCCL) needs a GPU; '
                           'this machine has none')
def test_cuda_trains_with_autocast_and_pinned_batches(tmp_path):
    from skobj_ros.networks.checkpoint import load_checkpoint
    from skobj_ros.training.loop import train
    data = _tiny_set(tmp_path)
    result = train(data, tmp_path / 'run', TrainConfig(clip_len=8, size=24, base_channels=4,
                                                       epochs=1, batch_size=4),
                   progress=False, device='cuda', workers=1)
    _, meta, _ = load_checkpoint(result['last'])
    assert meta.provenance['device'].startswith('cuda')
    assert meta.provenance['precision'] == 'bf16'
