"""Checkpoints round-trip exactly, and every malformed or unsafe file is refused clearly."""

import json
import pickle

import pytest
import safetensors.torch
from skobj_ros.layout import IKEA_OBJECT_CLASSES
from skobj_ros.networks.checkpoint import (build_model, CheckpointError, load_checkpoint,
                                           make_random_checkpoint, METADATA_KEY, ModelMeta,
                                           read_checkpoint_meta, save_checkpoint,
                                           SCHEMA_VERSION)
from skobj_ros.networks.pc3d import PC3D
import torch

torch.set_num_threads(1)

SMALL = {'clip_len': 8, 'heatmap_size': (32, 32), 'base_channels': 8, 'stage_blocks': (1, 1, 1)}


def _refused(path, *words, expect=None):
    """Load ``path``, require a one-line CheckpointError containing every word."""
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(path, expect=expect)
    message = str(info.value)
    assert '\n' not in message
    for word in words:
        assert word in message, message
    return message


@pytest.fixture(scope='module')
def small_ckpt(tmp_path_factory):
    path = tmp_path_factory.mktemp('ckpt') / 'small.safetensors'
    meta, ckpt_id = make_random_checkpoint(path, seed=3, class_names=['a', 'b', 'c'], **SMALL)
    return path, meta, ckpt_id


def _tensors_and_header(path):
    with safetensors.safe_open(str(path), framework='pt') as f:
        header = f.metadata()
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    return tensors, header


# --- round trip -------------------------------------------------------------------------------

def test_round_trip_gives_identical_outputs_and_meta(tmp_path, small_ckpt):
    model, meta, _ = load_checkpoint(small_ckpt[0])
    meta = ModelMeta(**{**meta.to_dict(), 'provenance': {
        'command': 'train', 'seed': 1, 'dataset': 'synthetic', 'epochs': 2,
        'metrics': {'top1': 0.5, 'per_class': (1, 2)}, 'created': '2026-01-01T00:00:00Z'}})
    path = tmp_path / 'rt.safetensors'
    ckpt_id = save_checkpoint(path, model, meta)
    loaded, loaded_meta, loaded_id = load_checkpoint(path)
    assert loaded_meta == meta
    assert loaded_meta.provenance['metrics']['per_class'] == [1, 2]
    assert loaded_id == ckpt_id
    assert not loaded.training
    x = torch.rand(2, meta.in_channels, 8, 32, 32)
    with torch.no_grad():
        torch.testing.assert_close(loaded(x), model.eval()(x), atol=0, rtol=0)


def test_checkpoint_id_is_stem_plus_content_hash(tmp_path, small_ckpt):
    path, _, ckpt_id = small_ckpt
    stem, digest = ckpt_id.rsplit('-', 1)
    assert stem == 'small' and len(digest) == 12 and int(digest, 16) >= 0
    copy = tmp_path / 'other.safetensors'
    copy.write_bytes(path.read_bytes())
    assert load_checkpoint(copy)[2] == f'other-{digest}'
    assert read_checkpoint_meta(path) == (small_ckpt[1], ckpt_id)


def test_saving_a_channels_last_model_stores_plain_fp32(tmp_path, small_ckpt):
    model, meta, _ = load_checkpoint(small_ckpt[0])
    x = torch.rand(1, meta.in_channels, 8, 32, 32)
    with torch.no_grad():
        ref = model(x)
    model = model.to(memory_format=torch.channels_last_3d)
    path = tmp_path / 'cl.safetensors'
    save_checkpoint(path, model, meta)
    tensors, header = _tensors_and_header(path)
    assert all(t.is_contiguous() for t in tensors.values())
    assert {t.dtype for t in tensors.values()} == {torch.float32, torch.int64}
    assert list(header) == [METADATA_KEY]
    assert json.loads(header[METADATA_KEY])['class_names'] == ['a', 'b', 'c']
    with torch.no_grad():
        torch.testing.assert_close(load_checkpoint(path)[0](x), ref, atol=1e-5, rtol=1e-5)


def test_save_is_atomic_and_overwrites(tmp_path, small_ckpt):
    model, meta, _ = load_checkpoint(small_ckpt[0])
    path = tmp_path / 'sub' / 'm.safetensors'
    save_checkpoint(path, model, meta)
    with torch.no_grad():
        model.cls_head.fc_cls.bias.add_(1.0)
    second = save_checkpoint(path, model, meta)
    assert sorted(p.name for p in path.parent.iterdir()) == ['m.safetensors']
    assert load_checkpoint(path)[2] == second
    torch.testing.assert_close(load_checkpoint(path)[0].cls_head.fc_cls.bias,
                               model.cls_head.fc_cls.bias)


def test_save_refuses_meta_that_does_not_describe_the_model(tmp_path):
    model = PC3D(24, 5, base_channels=8, stage_blocks=(1, 1, 1))
    meta = ModelMeta(class_names=[f'c{i}' for i in range(4)], **SMALL)
    with pytest.raises(CheckpointError, match='cls_head.fc_cls.weight'):
        save_checkpoint(tmp_path / 'bad.safetensors', model, meta)
    with pytest.raises(CheckpointError, match='.safetensors'):
        save_checkpoint(tmp_path / 'bad.pt', model, meta)
    assert list(tmp_path.iterdir()) == []


# --- random checkpoints -------------------------------------------------------------------------

def test_make_random_checkpoint_is_deterministic(tmp_path):
    a, b, c = (tmp_path / f'{n}.safetensors' for n in 'abc')
    _, id_a = make_random_checkpoint(a, seed=7, **SMALL)
    _, id_b = make_random_checkpoint(b, seed=7, **SMALL)
    make_random_checkpoint(c, seed=8, **SMALL)
    for _ in range(3):  # header maps are written in hash order: check it stays fixed
        make_random_checkpoint(b, seed=7, **SMALL)
        assert a.read_bytes() == b.read_bytes()
    assert id_a.split('-')[1] == id_b.split('-')[1]
    ta, tc = _tensors_and_header(a)[0], _tensors_and_header(c)[0]
    assert not torch.equal(ta['backbone.conv1.conv.weight'], tc['backbone.conv1.conv.weight'])


def test_random_checkpoint_defaults_and_output_spread(tmp_path):
    path = tmp_path / 'r.safetensors'
    meta, _ = make_random_checkpoint(path, base_channels=8, stage_blocks=(1, 1, 1),
                                     clip_len=8, heatmap_size=(32, 32))
    assert meta.num_classes == 33 and meta.in_channels == 24
    assert meta.object_classes == IKEA_OBJECT_CLASSES and meta.modality == 'both'
    model = load_checkpoint(path, expect={'num_classes': 33, 'in_channels': 24})[0]
    with torch.no_grad():
        logits = model(torch.rand(2, 24, 8, 32, 32))
    assert torch.isfinite(logits).all()
    assert logits.std(dim=1).min() > 0.05  # untrained, but classes are distinguishable


# --- expectations -----------------------------------------------------------------------------

@pytest.mark.parametrize('expect,words', [
    ({'num_classes': 33}, ['num_classes', '3', '33']),
    ({'object_mode': 'most_relevant'}, ['object_mode', "'all'", "'most_relevant'"]),
    ({'clip_len': 48}, ['clip_len', '8', '48']),
    ({'object_classes': ['leg']}, ['object_classes', "['leg']"]),
    ({'modality': 'skeleton'}, ['modality', "'both'", "'skeleton'"]),
    ({'heatmap_size': (56, 56)}, ['heatmap_size', '[32, 32]', '[56, 56]']),
    ({'sigma': 1.0}, ['sigma', '0.6', '1.0']),
    ({'no_such_field': 1}, ['no_such_field']),
])
def test_expect_contradictions_are_refused(small_ckpt, expect, words):
    _refused(small_ckpt[0], *words, expect=expect)


def test_matching_expectations_pass(small_ckpt):
    meta = load_checkpoint(small_ckpt[0], expect={
        'num_classes': 3, 'clip_len': 8, 'object_mode': 'all', 'heatmap_size': [32, 32],
        'object_classes': list(IKEA_OBJECT_CLASSES), 'sigma': 0.6, 'modality': None})[1]
    assert meta.class_names == ('a', 'b', 'c')


# --- refusals: the file itself ----------------------------------------------------------------

def test_missing_file_and_directory(tmp_path):
    _refused(tmp_path / 'nope.safetensors', 'not found')
    _refused(tmp_path, 'directory')


def test_empty_and_truncated_files(tmp_path, small_ckpt):
    data = small_ckpt[0].read_bytes()
    empty = tmp_path / 'empty.safetensors'
    empty.write_bytes(b'')
    _refused(empty, 'empty')
    for cut in (5, 8 + 10, len(data) // 2, len(data) - 1):
        part = tmp_path / f'cut{cut}.safetensors'
        part.write_bytes(data[:cut])
        _refused(part, 'truncated')


def test_pickle_and_torch_archives_are_refused_unloaded(tmp_path, small_ckpt, monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError('an unpickler was called')

    renamed = tmp_path / 'weights.safetensors'
    renamed.write_bytes(pickle.dumps({'backbone.conv1.conv.weight': [1.0, 2.0]}))
    pt = tmp_path / 'weights.pt'
    torch.save({'w': torch.zeros(2)}, pt)
    pt_renamed = tmp_path / 'pt_renamed.safetensors'
    pt_renamed.write_bytes(pt.read_bytes())
    monkeypatch.setattr(torch, 'load', forbidden)
    monkeypatch.setattr(pickle, 'load', forbidden)
    monkeypatch.setattr(pickle, 'loads', forbidden)
    monkeypatch.setattr(pickle, 'Unpickler', forbidden)
    _refused(renamed, 'pickle', 'will not be loaded')
    _refused(pt, '.pt', 'pickle')
    _refused(pt_renamed, 'zip', 'torch', 'will not be loaded')
    for suffix in ('.pth', '.pkl', '.ckpt', '.PT'):
        named = tmp_path / f'valid{suffix}'
        named.write_bytes(small_ckpt[0].read_bytes())  # valid content, refused by name alone
        _refused(named, suffix, 'pickle')
    assert load_checkpoint(small_ckpt[0])[1] == small_ckpt[1]  # safe path needs no unpickler


def test_other_non_safetensors_content(tmp_path):
    text = tmp_path / 'text.safetensors'
    text.write_bytes(b'hello, this is not a checkpoint at all\n' * 4)
    _refused(text, 'not a safetensors file')
    bad_json = tmp_path / 'badjson.safetensors'
    body = b'{not json at all}'
    bad_json.write_bytes(len(body).to_bytes(8, 'little') + body)
    _refused(bad_json, 'not a safetensors file')


# --- refusals: metadata -----------------------------------------------------------------------

def _rewrite(path, out, tensors=None, metadata=None, edit_meta=None):
    old_tensors, header = _tensors_and_header(path)
    tensors = old_tensors if tensors is None else tensors(old_tensors)
    if edit_meta is not None:
        meta = json.loads(header[METADATA_KEY])
        edit_meta(meta)
        header = {**header, METADATA_KEY: json.dumps(meta)}
    if metadata is not None:
        header = metadata(header)
    safetensors.torch.save_file(tensors, str(out), metadata=header)
    return out


def test_corrupt_and_missing_metadata(tmp_path, small_ckpt):
    src = small_ckpt[0]
    bad = _rewrite(src, tmp_path / 'bad.safetensors',
                   metadata=lambda h: {**h, METADATA_KEY: '{"class_names": ["a", '})
    _refused(bad, 'metadata is corrupt', 'JSON')
    none = _rewrite(src, tmp_path / 'none.safetensors', metadata=lambda h: {'other': 'x'})
    _refused(none, 'not a skobj_ros checkpoint')
    plain = tmp_path / 'plain.safetensors'
    safetensors.torch.save_file({'w': torch.zeros(3)}, str(plain))
    _refused(plain, 'not a skobj_ros checkpoint')


@pytest.mark.parametrize('edit,words', [
    (lambda m: m.update(clip_len='48'), ['clip_len', "'48'"]),
    (lambda m: m.update(clip_len=True), ['clip_len', 'True']),
    (lambda m: m.update(modality='rgb'), ['modality', "'rgb'"]),
    (lambda m: m.update(object_mode='some'), ['object_mode', "'some'"]),
    (lambda m: m.update(sigma=-1), ['sigma', '-1']),
    (lambda m: m.update(object_score_threshold=1.5), ['object_score_threshold', '1.5']),
    (lambda m: m.update(heatmap_size=[32]), ['heatmap_size', '[32]']),
    (lambda m: m.update(stage_blocks=[1, 1]), ['stage_blocks']),
    (lambda m: m.update(class_names=['a', 'a', 'b']), ['class_names']),
    (lambda m: m.update(in_channels=17), ['in_channels', '17', '24']),
    (lambda m: m.update(provenance=[1]), ['provenance']),
    (lambda m: m.pop('sigma'), ['sigma', 'missing']),
    (lambda m: m.update(extra=1), ['unknown field', 'extra']),
    (lambda m: m.update(schema=SCHEMA_VERSION + 1, extra=1),
     [f'schema {SCHEMA_VERSION + 1}', 'newer']),
])
def test_invalid_metadata_fields_are_named(tmp_path, small_ckpt, edit, words):
    path = _rewrite(small_ckpt[0], tmp_path / 'm.safetensors', edit_meta=edit)
    _refused(path, *words)


# --- refusals: tensors ------------------------------------------------------------------------

def _edit(name, fn):
    def apply(tensors):
        tensors = dict(tensors)
        fn(tensors, name)
        return tensors
    return apply


@pytest.mark.parametrize('fn,words', [
    (lambda t, n: t.update({n: torch.zeros(4, t[n].shape[1])}),
     ['cls_head.fc_cls.weight', 'shape', '[4, 128]', '[3, 128]']),
    (lambda t, n: t.pop(n), ['cls_head.fc_cls.weight', 'missing']),
    (lambda t, n: t.update({'extra.weight': torch.zeros(1)}), ['unexpected', 'extra.weight']),
    (lambda t, n: t.update({n: t[n].double()}), ['cls_head.fc_cls.weight', 'float64']),
])
def test_tensor_mismatches_are_refused(tmp_path, small_ckpt, fn, words):
    path = _rewrite(small_ckpt[0], tmp_path / 't.safetensors',
                    tensors=_edit('cls_head.fc_cls.weight', fn))
    _refused(path, *words)


def test_wrong_channel_count_is_refused(tmp_path, small_ckpt):
    # Weights of a skeleton-only network (17 channels) under 'both' (24 channels) metadata.
    other = build_model(ModelMeta(class_names=['a', 'b', 'c'], modality='skeleton', **SMALL))
    path = _rewrite(small_ckpt[0], tmp_path / 'c.safetensors',
                    tensors=lambda t: {k: v.contiguous() for k, v in other.state_dict().items()})
    _refused(path, 'backbone.conv1.conv.weight', '[8, 17, 1, 7, 7]', '24 input channels')


# --- ModelMeta directly -----------------------------------------------------------------------

def test_meta_derives_channels_and_round_trips_dict():
    meta = ModelMeta(class_names=['x', 'y'], modality='objects')
    assert meta.in_channels == len(IKEA_OBJECT_CLASSES)
    assert ModelMeta(class_names=['x'], modality='skeleton').in_channels == 17
    assert ModelMeta.from_dict(json.loads(json.dumps(meta.to_dict()))) == meta
    with pytest.raises(CheckpointError, match='class_names'):
        ModelMeta(class_names=[])
    with pytest.raises(CheckpointError, match='object_classes'):
        ModelMeta(class_names=['x'], modality='objects', object_classes=[])


def test_a_schema_2_file_samples_frames_uniformly_and_end_density_round_trips(tmp_path):
    meta = ModelMeta(class_names=('a', 'b'), clip_len=16, heatmap_size=(24, 24),
                     end_density=1.5)
    assert ModelMeta.from_dict(meta.to_dict()).end_density == 1.5
    old = {k: v for k, v in meta.to_dict().items() if k != 'end_density'}
    loaded = ModelMeta.from_dict(dict(old, schema=2))  # written before end_density existed
    assert loaded.end_density == 1.0 and loaded.schema == SCHEMA_VERSION
    with pytest.raises(CheckpointError, match='end_density'):
        ModelMeta(class_names=('a', 'b'), end_density=0.5)
    with pytest.raises(CheckpointError, match='end_density'):  # a pc3d setting only
        ModelMeta(class_names=('a', 'b'), model_type='cnn2d', end_density=1.5)
