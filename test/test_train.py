"""A tiny training run: loss goes down, checkpoints load, resume continues the schedule exactly."""

import argparse
import json
import re

import numpy as np
import pytest
from skobj_ros.datasets import synth
from skobj_ros.datasets.annotations import DataError
from skobj_ros.networks.checkpoint import load_checkpoint
from skobj_ros.training.config import config_from_args, PRESETS, TrainConfig, TrainError
from skobj_ros.training.data import temporal_crop
from skobj_ros.training.evaluate import file_sha256
from skobj_ros.training.loop import train
from skobj_ros.training.state import read_state
import torch

#: Three classes of different motion and object, so a few steps can learn something.
LABELS = ('pick up leg', 'flip table', 'spin leg')


def tiny_config(**changes):
    values = {'clip_len': 8, 'size': 24, 'base_channels': 4, 'epochs': 4, 'batch_size': 4,
              'lr': 5e-3, 'precision': 'fp32', 'seed': 0}
    values.update(changes)
    return TrainConfig(**values)


@pytest.fixture(scope='module')
def tiny_data(tmp_path_factory):
    torch.set_num_threads(1)
    path = tmp_path_factory.mktemp('train') / 'tiny.pkl'
    synth.save_annotations(path, synth.generate_dataset(16, 6, seed=7, labels=LABELS))
    return path


@pytest.fixture(scope='module')
def tiny_run(tiny_data, tmp_path_factory):
    out = tmp_path_factory.mktemp('run')
    result = train(tiny_data, out, tiny_config(), argv=['--data', str(tiny_data)],
                   progress=False, threads=1, device='cpu')
    return out, result


def test_tiny_run_lowers_the_loss(tiny_run):
    _, result = tiny_run
    losses = [row['loss'] for row in result['history']]
    assert len(losses) == 4
    assert losses[-1] < losses[0] - 0.05, losses


def test_tiny_run_writes_loadable_checkpoints_with_provenance(tiny_run, tiny_data):
    out, result = tiny_run
    for name in ('best', 'last'):
        model, meta, _ = load_checkpoint(out / f'{name}.safetensors')
        assert meta.class_names == synth.ACTIONS
        assert (meta.modality, meta.object_mode) == ('both', 'all')
        assert (meta.clip_len, meta.heatmap_size, meta.base_channels) == (8, (24, 24), 4)
        prov = meta.provenance
        assert prov['seed'] == 0 and prov['epochs_planned'] == 4
        assert prov['dataset']['sha256'] == file_sha256(tiny_data)
        assert prov['dataset']['train_clips'] == 16
        assert prov['command'] == f'python -m skobj_ros train --data {tiny_data}'
        assert prov['torch'] == torch.__version__
        assert prov['config']['lr'] == 5e-3 and prov['wall_time_s'] > 0
        assert set(prov['metrics']) == {'epoch', 'mAcc', 'top1', 'loss'}
        with torch.no_grad():
            assert model(torch.zeros(1, 24, 8, 24, 24)).shape == (1, len(synth.ACTIONS))
    _, last, _ = load_checkpoint(out / 'last.safetensors')
    assert last.provenance['epochs'] == 4 and last.provenance['steps'] == 16
    best = max(result['history'], key=lambda r: r['mAcc'])
    _, best_meta, _ = load_checkpoint(out / 'best.safetensors')
    assert best_meta.provenance['metrics']['mAcc'] == best['mAcc']


def test_log_is_json_lines_one_per_epoch(tiny_run):
    out, _ = tiny_run
    rows = [json.loads(line) for line in (out / 'log.jsonl').read_text().splitlines()]
    assert [r['epoch'] for r in rows] == [1, 2, 3, 4]
    assert [r['step'] for r in rows] == [4, 8, 12, 16]
    for r in rows:
        assert {'loss', 'lr', 'mAcc', 'top1', 'time'} <= set(r)
        assert 0 <= r['mAcc'] <= 1 and 0 <= r['top1'] <= 1


def test_resume_continues_the_schedule_exactly(tiny_data, tiny_run, tmp_path):
    straight_dir, straight = tiny_run
    first = train(tiny_data, tmp_path, tiny_config(), stop_after=2, progress=False, threads=1,
                  device='cpu')
    assert first['epochs_done'] == 2
    state, _ = read_state(tmp_path / 'last.safetensors')
    assert state['step'] == 8 and state['scheduler']['last_epoch'] == 8
    assert state['scheduler']['total_steps'] == 16
    resumed = train(tiny_data, tmp_path, resume=tmp_path / 'last.safetensors',
                    progress=False, threads=1, device='cpu')
    assert [r['step'] for r in resumed['history']] == [4, 8, 12, 16]
    assert resumed['history'][-1]['lr'] == straight['history'][-1]['lr']
    assert [r['loss'] for r in resumed['history']] == \
        pytest.approx([r['loss'] for r in straight['history']], rel=1e-5)
    a, _, _ = load_checkpoint(straight_dir / 'last.safetensors')
    b, meta, _ = load_checkpoint(tmp_path / 'last.safetensors')
    for (name, x), y in zip(a.state_dict().items(), b.state_dict().values()):
        torch.testing.assert_close(x, y, rtol=1e-4, atol=1e-6, msg=name)
    assert len((tmp_path / 'log.jsonl').read_text().splitlines()) == 4
    assert meta.provenance['resumed']


def test_resume_refuses_another_data_set(tiny_run, tmp_path):
    out, _ = tiny_run
    other = tmp_path / 'other.pkl'
    synth.save_annotations(other, synth.generate_dataset(16, 6, seed=8, labels=LABELS))
    with pytest.raises(TrainError, match='not the data set'):
        train(other, out, resume=out / 'last.safetensors', progress=False, threads=1)


def test_an_existing_run_is_not_overwritten_silently(tiny_run, tiny_data):
    out, _ = tiny_run
    with pytest.raises(TrainError, match='--resume'):
        train(tiny_data, out, tiny_config(), progress=False, threads=1)


def test_object_modalities_need_object_fields(tmp_path):
    data = synth.generate_dataset(4, 2, seed=1)
    for clip in data['annotations']:
        for key in ('object_xy', 'object_score', 'object_class'):
            del clip[key]
    path = tmp_path / 'skeleton_only.pkl'
    synth.save_annotations(path, data)
    with pytest.raises(DataError, match='object fields'):
        train(path, tmp_path / 'run', tiny_config(modality='both'), progress=False)


def test_temporal_crop_slices_every_per_frame_array():
    clip = synth.generate_clip(0, np.random.default_rng(0))
    total = clip['total_frames']
    rng = np.random.default_rng(3)
    out = temporal_crop(clip, 10, rng)
    start = int(np.random.default_rng(3).integers(0, total - 10 + 1))
    assert out['total_frames'] == 10
    assert out['keypoint'].shape[1] == out['keypoint_score'].shape[1] == 10
    assert out['object_xy'].shape[0] == out['object_class'].shape[0] == 10
    np.testing.assert_array_equal(out['keypoint'], clip['keypoint'][:, start:start + 10])
    np.testing.assert_array_equal(out['object_score'], clip['object_score'][start:start + 10])
    assert temporal_crop(clip, total + 5, rng) is clip


def test_presets_and_explicit_flags():
    args = argparse.Namespace(preset='full', epochs=3, size=None, lr=None, optimizer='sgd')
    config = config_from_args(args)
    assert (config.clip_len, config.size, config.base_channels) == (48, 56, 32)
    assert config.epochs == 3 and config.optimizer == 'sgd' and config.lr == 0.05
    args = argparse.Namespace(preset='cpu', size=40)
    assert config_from_args(args).size == 40
    assert config_from_args(argparse.Namespace(preset='cpu')).clip_len == \
        PRESETS['cpu']['clip_len']
    with pytest.raises(TrainError, match='modality'):
        TrainConfig(modality='audio')
    assert config_from_args(argparse.Namespace(preset='cpu', end_density=1.5)).end_density == 1.5
    with pytest.raises(TrainError, match='end_density.*pc3d setting'):
        TrainConfig(model='cnn2d', end_density=1.5)
    with pytest.raises(TrainError, match=r'end_density=9.0: must be in \[1, 8\]'):
        TrainConfig(end_density=9.0)


def test_init_fine_tunes_from_a_checkpoint_and_checks_it_fits(tiny_run, tiny_data, tmp_path,
                                                              capsys):
    import sys
    out, _ = tiny_run
    start, _, _ = load_checkpoint(out / 'last.safetensors')
    # a learning rate too small to move the weights: the run starts where the checkpoint ends
    result = train(tiny_data, tmp_path / 'ft', tiny_config(epochs=1, lr=1e-12),
                   progress=False, threads=1, device='cpu', init=out / 'last.safetensors')
    tuned, meta, _ = load_checkpoint(result['last'])
    assert meta.provenance['init'] == str(out / 'last.safetensors')
    for (name, a), b in zip(start.state_dict().items(), tuned.state_dict().values()):
        if 'running' not in name and 'num_batches' not in name:  # BatchNorm stats do move
            assert torch.allclose(a, b, atol=1e-6), name
    assert result['history'][0]['train_mAcc'] is not None
    # another heatmap size keeps every weight: the network ends in global pooling
    resized = train(tiny_data, tmp_path / 'resized', tiny_config(epochs=1, lr=1e-12, size=16),
                    progress=False, threads=1, device='cpu', init=out / 'last.safetensors',
                    stream=sys.stdout)
    assert 'fine-tuning at a new input size (heatmap_size 24x24 -> 16x16)' in \
        capsys.readouterr().out
    small, small_meta, _ = load_checkpoint(resized['last'])
    assert tuple(small_meta.heatmap_size) == (16, 16)
    assert torch.allclose(small.state_dict()['cls_head.fc_cls.weight'],
                          start.state_dict()['cls_head.fc_cls.weight'], atol=1e-6)
    with pytest.raises(TrainError, match='base_channels'):  # another width does not fit
        train(tiny_data, tmp_path / 'bad', tiny_config(base_channels=8), progress=False,
              threads=1, device='cpu', init=out / 'last.safetensors')


def test_init_with_other_classes_keeps_the_backbone_and_makes_a_new_head(tiny_run, tiny_data,
                                                                         tmp_path, capsys):
    import sys
    from skobj_ros.datasets.annotations import load_annotations, save_annotations
    out, _ = tiny_run
    start, old_meta, _ = load_checkpoint(out / 'last.safetensors')
    data = load_annotations(tiny_data)
    names = list(old_meta.class_names)
    # The user's classes: 'flip table' kept by name, the rest merged into 'handling'.
    classes = ('handling', 'flip table')
    for clip in data['annotations']:
        clip['label'] = int(names[clip['label']] == 'flip table')
    data['classes'] = classes
    own = tmp_path / 'own.pkl'
    save_annotations(own, data)
    result = train(own, tmp_path / 'ft', tiny_config(epochs=2, lr=1e-12), progress=False,
                   threads=1, device='cpu', init=out / 'last.safetensors', stream=sys.stdout,
                   stop_after=1)
    assert 'backbone kept, new classifier head for 2 classes (the checkpoint has ' \
        f'{len(names)}; 1 shared by name kept their rows)' in capsys.readouterr().out
    tuned, meta, _ = load_checkpoint(result['last'])
    assert meta.class_names == classes
    assert meta.provenance['init_head'].startswith('new classifier head for 2 classes')
    old, new = start.state_dict(), tuned.state_dict()
    for name, value in new.items():
        if name.startswith('cls_head.') or 'running' in name or 'num_batches' in name:
            continue
        assert torch.allclose(old[name], value, atol=1e-6), name
    flip = names.index('flip table')
    head = 'cls_head.fc_cls.weight'
    assert torch.allclose(new[head][1], old[head][flip], atol=1e-6)
    assert new[head].shape[0] == 2
    # resumed, the run is still a fine-tune of that checkpoint, and says so
    resumed = train(own, tmp_path / 'ft', resume=result['last'], progress=False, threads=1,
                    device='cpu')
    again = load_checkpoint(resumed['last'])[1].provenance
    assert again['epochs'] == 2 and again['init'] == str(out / 'last.safetensors')
    assert again['init_head'] == meta.provenance['init_head']


def test_no_default_precision_resolves_to_emulated_bf16(monkeypatch):
    """On a CPU without native bf16 every default trains and scores in fp32."""
    from skobj_ros import families
    from skobj_ros.backends import cpu
    from skobj_ros.tools.train import _parser
    from skobj_ros.training.device import precision_text, resolve_device, resolve_precision
    real = cpu.cpu_features()
    monkeypatch.setattr(cpu, 'cpu_features', lambda: dict(real, native_bf16=False))
    device = resolve_device('cpu')
    for name in families.NAMES:
        assert TrainConfig(model=name).precision == 'auto'
        args = _parser().parse_args(['--data', 'd.pkl', '--model', name])
        assert resolve_precision(device, config_from_args(args).precision) == 'fp32', name
    assert precision_text(device, 'auto') == 'fp32 (auto: no native bf16 on this cpu)'
    assert 'EMULATED' in precision_text(device, 'bf16')
    monkeypatch.setattr(cpu, 'cpu_features', lambda: dict(real, native_bf16=True))
    assert resolve_precision(device, 'auto') == 'bf16'


def test_a_run_first_says_device_precision_and_threads(tiny_data, tmp_path):
    import io
    stream = io.StringIO()
    train(tiny_data, tmp_path, tiny_config(epochs=1, precision='auto'), progress=False,
          threads=1, device='cpu', stream=stream)
    first = stream.getvalue().splitlines()[0]
    assert re.match(r'train: device cpu, precision (fp32|bf16) \(auto: [^)]*\), 1 threads, '
                    r'world size 1, 0 loader workers$', first), first


def test_ctrl_c_says_what_the_run_kept_and_exits_130(tiny_data, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time
    out = tmp_path / 'run'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'skobj_ros', 'train', '--data', str(tiny_data), '--out', str(out),
         '--clip-len', '8', '--size', '24', '--base-channels', '4', '--epochs', '500',
         '--batch-size', '4', '--precision', 'fp32', '--threads', '1', '--no-progress'],
        env=dict(os.environ), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        log = out / 'log.jsonl'
        while not (log.exists() and log.read_text().count('\n') >= 1):
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.1)  # polling the log file for the first finished epoch
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    last, best = out / 'last.safetensors', out / 'best.safetensors'
    done = load_checkpoint(last)[1].provenance['epochs']
    assert done >= 1
    line = err.strip().splitlines()[-1]
    assert line.startswith(f'train: interrupted in epoch {done + 1} of 500: kept {last} (epoch '
                           f'{done}; --resume {last} continues the run) and {best} (epoch '), err
    # Before any epoch ended (or only older files there): nothing is claimed.
    from skobj_ros.tools.train import interrupted_line
    assert interrupted_line(tmp_path / 'empty') == (
        f'interrupted before an epoch ended: nothing new written in {tmp_path / "empty"} '
        '(checkpoints are written at the end of each epoch)')
    assert interrupted_line(out, since=time.time() + 60).startswith('interrupted before')


def test_shift_augment_person_rule_and_floor_are_trained_and_recorded(tiny_data, tmp_path):
    config = tiny_config(epochs=1, shift_augment=0.5, keypoint_score_threshold=0.25)
    runs = [train(tiny_data, tmp_path / f'run{i}', config, progress=False, threads=1,
                  device='cpu') for i in range(2)]
    # seeded: the shifts draw from the run's one generator, so a run is reproducible
    assert runs[0]['history'][0]['loss'] == runs[1]['history'][0]['loss']
    _, meta, _ = load_checkpoint(tmp_path / 'run0' / 'last.safetensors')
    assert meta.keypoint_score_threshold == 0.25
    assert meta.provenance['dataset']['person_selection'] == 'worker'  # synth records none
    assert meta.provenance['config']['shift_augment'] == 0.5
    plain = train(tiny_data, tmp_path / 'plain', tiny_config(epochs=1), progress=False,
                  threads=1, device='cpu')
    assert plain['history'][0]['loss'] != runs[0]['history'][0]['loss']
    with pytest.raises(TrainError, match='shift_augment'):
        tiny_config(shift_augment=1.5)
    with pytest.raises(TrainError, match='person_selection'):
        tiny_config(person_selection='everyone')
