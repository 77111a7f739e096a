"""The 2D-CNN: ResNet-50 layout, checkpoints (round trip, refusals, old files) and training."""

import json

import numpy as np
import pytest
import safetensors.torch
from skobj_ros.datasets import synth
from skobj_ros.datasets.annotations import load_annotations, split_clips
from skobj_ros.encoding import pipeline_for
from skobj_ros.networks.checkpoint import (build_model, CheckpointError, load_checkpoint,
                                           make_random_checkpoint, METADATA_KEY, ModelMeta,
                                           read_checkpoint_meta, save_checkpoint)
from skobj_ros.networks.cnn2d import CNN2D
from skobj_ros.tools.make_checkpoint import main as make_checkpoint_main
from skobj_ros.training.config import TrainConfig, TrainError
from skobj_ros.training.evaluate import evaluate_model
from skobj_ros.training.loop import train
import torch

torch.set_num_threads(1)

SMALL = {'model_type': 'cnn2d', 'input_size': (32, 32), 'base_channels': 4,
         'stage_blocks': (1, 1, 1, 1)}
LABELS = ('pick up leg', 'flip table', 'spin leg')


def test_full_width_is_resnet50():
    with torch.device('meta'):
        net = CNN2D(1000)
    # torchvision's resnet50 has 25,557,032 parameters; the layout is the same.
    assert sum(p.numel() for p in net.parameters()) == 25_557_032
    assert [len(getattr(net, n)) for n in net.res_layers] == [3, 4, 6, 3]
    names = set(net.state_dict())
    assert {'conv1.weight', 'bn1.running_var', 'layer2.0.downsample.0.weight',
            'layer4.2.bn3.weight', 'fc.bias'} <= names
    assert net.conv1.kernel_size == (7, 7) and net.conv1.stride == (2, 2)
    assert net.layer3[0].conv2.stride == (2, 2)   # stride on the 3x3 (v1.5)
    small = CNN2D(5, base_channels=4).eval()
    # base 4: the last stage has 4 * 2**3 planes, expanded 4x.
    assert small.features(torch.zeros(1, 3, 224, 224)).shape == (1, 128, 7, 7)
    assert small(torch.zeros(2, 3, 112, 96)).shape == (2, 5)


def test_meta_fills_cnn2d_defaults_and_refuses_mixed_settings():
    meta = ModelMeta(class_names=['a', 'b'], model_type='cnn2d', c_min=0.0, c_max=1919.0)
    assert meta.in_channels == 3 and meta.input_size == (224, 224)
    assert meta.base_channels == 64 and meta.stage_blocks == (3, 4, 6, 3)
    assert meta.object_mode == 'most_relevant'
    assert meta.clip_len is None and meta.heatmap_size is None and meta.sigma is None
    assert ModelMeta.from_dict(json.loads(json.dumps(meta.to_dict()))) == meta
    pc3d = ModelMeta(class_names=['a'])
    assert (pc3d.model_type, pc3d.clip_len, pc3d.base_channels) == ('pc3d', 48, 32)
    bad = [({'clip_len': 48}, 'clip_len'), ({'c_min': 5.0, 'c_max': 5.0}, 'c_max'),
           ({'object_mode': 'all'}, 'object_mode'), ({'stage_blocks': (3, 4, 6)}, 'stage_blocks'),
           ({'in_channels': 24}, 'in_channels'), ({'c_min': None}, 'c_min'),
           ({'model_type': 'vit'}, 'model_type')]
    for change, word in bad:
        fields = {'class_names': ['a'], 'model_type': 'cnn2d', 'c_min': 0.0, 'c_max': 1.0,
                  **change}
        with pytest.raises(CheckpointError, match=word):
            ModelMeta(**fields)
    with pytest.raises(CheckpointError, match='c_min'):
        ModelMeta(class_names=['a'], c_min=0.0)  # a 2D-CNN setting on a PC3D model


def test_round_trip_gives_identical_outputs(tmp_path):
    path = tmp_path / 'c.safetensors'
    meta, cid = make_random_checkpoint(path, seed=2, class_names=list('abcd'), **SMALL)
    model, loaded, cid2 = load_checkpoint(path)
    assert loaded == meta and cid2 == cid and isinstance(model, CNN2D)
    assert (loaded.c_min, loaded.c_max) == (0.0, 1920.0)
    x = torch.randn(2, 3, 32, 32)
    fresh = build_model(meta)
    fresh.load_state_dict(model.state_dict())
    fresh.eval()
    torch.testing.assert_close(model(x), fresh(x), rtol=0, atol=0)
    probs = torch.softmax(model(x), 1)
    assert (probs[0] - probs[1]).abs().max() > 1e-3  # random weights tell inputs apart
    again = tmp_path / 'again.safetensors'
    assert save_checkpoint(again, model, loaded).split('-')[1] == cid.split('-')[1]


def test_mismatched_metadata_is_refused(tmp_path):
    cnn = tmp_path / 'cnn.safetensors'
    make_random_checkpoint(cnn, class_names=list('abc'), **SMALL)
    pc3d = tmp_path / 'pc3d.safetensors'
    make_random_checkpoint(pc3d, class_names=list('abc'), clip_len=8, heatmap_size=(32, 32),
                           base_channels=4, stage_blocks=(1, 1, 1))
    # 2D-CNN weights under PC3D metadata (and the other way round) do not load.
    for weights, meta_of in ((cnn, pc3d), (pc3d, cnn)):
        tensors = safetensors.torch.load_file(str(weights))
        with safetensors.safe_open(str(meta_of), framework='pt') as f:
            header = f.metadata()
        path = tmp_path / f'mixed_{weights.stem}.safetensors'
        safetensors.torch.save_file(tensors, str(path), metadata=header)
        with pytest.raises(CheckpointError, match='tensor'):
            load_checkpoint(path)
    # A caller expecting the other model type is refused before any weight is read.
    with pytest.raises(CheckpointError, match="model_type is 'cnn2d'"):
        load_checkpoint(cnn, expect={'model_type': 'pc3d'})
    # Metadata mixing the two models' settings is refused with the field named.
    tensors = safetensors.torch.load_file(str(cnn))
    with safetensors.safe_open(str(cnn), framework='pt') as f:
        raw = json.loads(f.metadata()[METADATA_KEY])
    for change, word in (({'clip_len': 48}, 'clip_len'), ({'c_max': -1.0}, 'c_max'),
                         ({'object_mode': 'all'}, 'object_mode')):
        path = tmp_path / 'bad.safetensors'
        safetensors.torch.save_file(tensors, str(path),
                                    metadata={METADATA_KEY: json.dumps({**raw, **change})})
        with pytest.raises(CheckpointError, match=word):
            load_checkpoint(path)


def test_files_written_before_the_model_type_load_as_pc3d(tmp_path):
    path = tmp_path / 'new.safetensors'
    make_random_checkpoint(path, class_names=list('ab'), clip_len=8, heatmap_size=(32, 32),
                           base_channels=4, stage_blocks=(1, 1, 1))
    tensors = safetensors.torch.load_file(str(path))
    with safetensors.safe_open(str(path), framework='pt') as f:
        raw = json.loads(f.metadata()[METADATA_KEY])
    for key in ('model_type', 'c_min', 'c_max', 'input_size'):
        del raw[key]
    raw['schema'] = 1
    old = tmp_path / 'old.safetensors'
    safetensors.torch.save_file(tensors, str(old), metadata={METADATA_KEY: json.dumps(raw)})
    meta, _ = read_checkpoint_meta(old)
    assert meta.model_type == 'pc3d' and meta.clip_len == 8
    assert load_checkpoint(old)[1].heatmap_size == (32, 32)


def test_make_checkpoint_command_writes_a_cnn2d(tmp_path, capsys):
    path = tmp_path / 'r.safetensors'
    assert make_checkpoint_main(['--out', str(path), '--family', 'cnn2d', '--base-channels',
                                 '4', '--size', '64', '--num-classes', '5']) == 0
    assert 'cnn2d' in capsys.readouterr().out
    meta, _ = read_checkpoint_meta(path)
    assert (meta.model_type, meta.input_size, meta.num_classes) == ('cnn2d', (64, 64), 5)
    assert make_checkpoint_main(['--out', str(path), '--family', 'cnn2d', '--clip-len', '8']) == 2
    assert 'pc3d setting' in capsys.readouterr().err


@pytest.fixture(scope='module')
def tiny_data(tmp_path_factory):
    path = tmp_path_factory.mktemp('train2d') / 'tiny.pkl'
    synth.save_annotations(path, synth.generate_dataset(16, 6, seed=7, labels=LABELS))
    return path


@pytest.fixture(scope='module')
def tiny_run(tiny_data, tmp_path_factory):
    out = tmp_path_factory.mktemp('run2d')
    config = TrainConfig(model='cnn2d', size=32, base_channels=4, stage_blocks=(1, 1, 1, 1),
                         epochs=4, batch_size=4, lr=5e-3, seed=0)
    result = train(tiny_data, out, config, argv=['--model', 'cnn2d'], progress=False,
                   threads=1, device='cpu')
    return out, result


def test_short_training_run_lowers_the_loss(tiny_run):
    _, result = tiny_run
    losses = [row['loss'] for row in result['history']]
    assert len(losses) == 4 and result['config']['precision'] == 'auto'
    assert losses[-1] < losses[0] - 0.05, losses


def test_trained_checkpoint_stores_the_training_sets_range(tiny_run, tiny_data):
    out, _ = tiny_run
    model, meta, _ = load_checkpoint(out / 'last.safetensors')
    train_clips = split_clips(load_annotations(tiny_data), 'train')
    joints = np.concatenate([c['keypoint'][c['keypoint_score'] >= 1e-3] for c in train_clips])
    assert meta.model_type == 'cnn2d'
    assert meta.c_min == pytest.approx(float(joints.min()))
    assert meta.c_max == pytest.approx(float(joints.max()))
    assert meta.input_size == (32, 32) and meta.object_mode == 'most_relevant'
    # evaluate() scores it through the same encoder the node builds from the checkpoint.
    test_clips = split_clips(load_annotations(tiny_data), 'test')
    summary = evaluate_model(model, meta, test_clips, torch.device('cpu'), 'fp32')
    assert summary['num_clips'] == len(test_clips) and summary['top1'] is not None
    assert pipeline_for(meta)(dict(test_clips[0]))['imgs'].shape == (3, 32, 32)


def test_cnn2d_config_refuses_all_objects():
    with pytest.raises(TrainError, match='most_relevant'):
        TrainConfig(model='cnn2d', object_mode='all')
    assert TrainConfig(model='cnn2d').object_mode == 'most_relevant'
    assert TrainConfig().object_mode == 'all'


def test_a_header_length_starting_with_0x80_is_not_taken_for_a_pickle(tmp_path):
    # A safetensors file's first byte is its header length's low byte; 0x80 is also the
    # pickle protocol marker. The safetensors framing decides, not the first byte alone.
    path = tmp_path / 'c.safetensors'
    make_random_checkpoint(path, class_names=list('ab'), **SMALL)
    tensors = safetensors.torch.load_file(str(path))
    with safetensors.safe_open(str(path), framework='pt') as f:
        raw = json.loads(f.metadata()[METADATA_KEY])
    for pad in range(600):
        raw['provenance']['note'] = 'x' * pad
        out = tmp_path / 'p.safetensors'
        safetensors.torch.save_file(tensors, str(out),
                                    metadata={METADATA_KEY: json.dumps(raw)})
        if out.read_bytes()[:1] == b'\x80':
            break
    assert out.read_bytes()[:1] == b'\x80'
    assert load_checkpoint(out)[1].provenance['note'] == raw['provenance']['note']
