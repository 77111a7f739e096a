"""ONNX export, ONNX Runtime / OpenVINO backends, int8 and auto's timed choice, on small models."""

import json
import re

import numpy as np
import pytest


@pytest.fixture(scope='module')
def cache(tmp_path_factory):
    """Point the exported-model cache at a temp dir for this module."""
    import os
    old = os.environ.get('XDG_CACHE_HOME')
    os.environ['XDG_CACHE_HOME'] = str(tmp_path_factory.mktemp('xdg_cache'))
    yield
    if old is None:
        os.environ.pop('XDG_CACHE_HOME')
    else:
        os.environ['XDG_CACHE_HOME'] = old


@pytest.fixture(scope='module')
def pc3d(small_checkpoint, cache):
    from skobj_ros.encoding.example import example_window
    from skobj_ros.networks.checkpoint import load_checkpoint
    model, meta, cid = load_checkpoint(small_checkpoint)
    return model, meta, cid, example_window(meta)


@pytest.fixture(scope='module')
def cnn2d(tmp_path_factory, cache):
    from skobj_ros.encoding.example import example_window
    from skobj_ros.networks.checkpoint import load_checkpoint, make_random_checkpoint
    path = tmp_path_factory.mktemp('cnn') / 'cnn_small.safetensors'
    make_random_checkpoint(str(path), seed=0, class_names=[f'a{i}' for i in range(5)],
                           model_type='cnn2d', input_size=(48, 48), base_channels=8)
    model, meta, cid = load_checkpoint(path)
    return model, meta, cid, example_window(meta), path


def test_export_carries_the_metadata_and_a_dynamic_batch(small_checkpoint, cache, tmp_path,
                                                         capsys):
    import onnx
    from skobj_ros.backends.onnx_export import ort_logits
    from skobj_ros.networks.checkpoint import load_checkpoint
    from skobj_ros.tools.export_onnx import main
    out = tmp_path / 'm.onnx'
    assert main(['--model', str(small_checkpoint), '--out', str(out)]) == 0
    printed = capsys.readouterr().out
    assert 'max |logit - eager|' in printed
    assert [p.name for p in tmp_path.iterdir()] == ['m.onnx']  # no temp file left behind
    proto = onnx.load(str(out))
    props = {p.key: p.value for p in proto.metadata_props}
    model, meta, cid = load_checkpoint(small_checkpoint)
    assert props['model_type'] == 'pc3d' and props['checkpoint_id'] == cid
    assert json.loads(props['class_names']) == list(meta.class_names)
    encoder = json.loads(props['encoder'])
    assert encoder['clip_len'] == 16 and encoder['heatmap_size'] == [32, 32]
    assert float(props['max_logit_diff_vs_eager']) < 1e-3
    assert proto.opset_import[0].version == 17
    batch = np.random.default_rng(0).random((3,) + meta.input_shape).astype(np.float32)
    import torch
    with torch.inference_mode():
        want = model(torch.from_numpy(batch)).double().numpy()
    assert np.abs(ort_logits(out.read_bytes(), batch) - want).max() < 1e-4


def test_export_refuses_what_is_not_a_checkpoint(tmp_path, capsys):
    from skobj_ros.tools.export_onnx import main
    bad = tmp_path / 'x.pt'
    bad.write_bytes(b'PK')
    assert main(['--model', str(bad), '--out', str(tmp_path / 'm.onnx')]) == 2
    assert 'pickle' in capsys.readouterr().err
    assert not (tmp_path / 'm.onnx').exists()


@pytest.mark.parametrize('engine', ['onnxruntime', 'openvino'])
@pytest.mark.parametrize('stem', [None, 'dense', 'full'])
def test_peer_backends_equal_eager_on_pc3d(pc3d, engine, stem):
    from skobj_ros.backends import make_backend
    from skobj_ros.backends.peers import PEER_ENGINES
    model, meta, _, window = pc3d
    backend = PEER_ENGINES[engine](model, input_shape=meta.input_shape, stem=stem)
    ref = make_backend('eager', model)
    assert backend.name == 'fp32' and backend.engine == engine
    assert np.abs(backend(window) - ref(window)).max() <= backend.tolerance == 1e-4
    rows = backend.probs_batch(np.stack([window, window * 0.5]))
    assert np.abs(rows[1] - ref(window * 0.5)).max() <= 1e-4
    expected = {None: 'sparse', 'dense': 'dense', 'full': None}[stem]
    if expected:
        assert backend.stem_counts[expected] >= 1
    else:
        assert backend.part == 'full'


def test_a_dense_window_takes_the_dense_stem_and_stays_exact(pc3d):
    from skobj_ros.backends import make_backend
    from skobj_ros.backends.peers import OpenVINOBackend
    model, meta, _, _ = pc3d
    dense = np.random.default_rng(1).random(meta.input_shape).astype(np.float32)
    backend = OpenVINOBackend(model, input_shape=meta.input_shape)
    assert np.abs(backend(dense) - make_backend('eager', model)(dense)).max() <= 1e-4
    assert backend.stem_counts['dense'] == 1


@pytest.mark.parametrize('kind', ['onnxruntime', 'openvino'])
def test_peer_backends_equal_eager_on_the_2d_cnn(cnn2d, kind):
    from skobj_ros.backends import make_backend
    model, meta, _, image, _ = cnn2d
    backend = make_backend(kind, model, meta.input_shape)
    assert np.abs(backend(image) - make_backend('eager', model)(image)).max() <= 1e-4
    with pytest.raises(ValueError, match='skeleton image'):
        backend(np.zeros((3, 1, 48, 48), np.float32))


def test_openvino_bf16_only_where_native(pc3d):
    import torch
    from skobj_ros.backends import BackendUnavailable, cpu_features
    from skobj_ros.backends.peers import OpenVINOBackend, OrtBackend
    model, meta, _, _ = pc3d
    with pytest.raises(BackendUnavailable, match='no bf16'):
        OrtBackend(model, torch.bfloat16)
    if not cpu_features()['native_bf16']:
        with pytest.raises(BackendUnavailable, match='no native bf16'):
            OpenVINOBackend(model, torch.bfloat16)


def test_int8_agrees_with_fp32_and_is_found_beside_its_checkpoint(cnn2d, tmp_path):
    from skobj_ros.backends import make_backend
    from skobj_ros.backends.onnx_export import read_metadata, with_metadata
    from skobj_ros.backends.quantize import find_int8, int8_path
    from skobj_ros.training.quantize import encode_windows, quantize_model
    from skobj_ros.datasets import synth
    model, meta, cid, image, path = cnn2d
    clips = synth.generate_dataset(16, 16, seed=3)['annotations']
    windows = encode_windows(meta, clips)
    blob, figures = quantize_model(model, meta, windows[:16], windows[16:],
                                   [int(c['label']) % 5 for c in clips[16:]])
    assert figures['windows'] == 16 and figures['top1_agreement'] >= 0.9
    assert figures['macc_fp32'] is not None and figures['macc_int8'] is not None
    ckpt = tmp_path / path.name
    ckpt.write_bytes(path.read_bytes())
    target = int8_path(ckpt)
    assert target.name == 'cnn_small.int8.onnx'
    assert find_int8(ckpt, cid)[0] is None  # none yet
    props = {'checkpoint_id': cid, 'part': 'full', 'precision': 'int8'}
    target.write_bytes(with_metadata(blob, dict(props, top1_agreement='0.95')))
    found, why = find_int8(ckpt, cid)
    assert found is None and '95.0 % < 99 %' in why  # auto refuses it
    assert find_int8(ckpt, cid, 0.0)[0] == target      # backend int8 takes it
    assert 'not' in find_int8(ckpt, 'other-000000000000')[1]
    target.write_bytes(with_metadata(blob, dict(props, top1_agreement='1.0')))
    assert find_int8(ckpt, cid)[0] == target
    int8 = make_backend('int8', model, meta.input_shape, int8_model=target)
    assert int8.name == 'int8' and read_metadata(target)['precision'] == 'int8'
    fp32 = make_backend('eager', model)
    agree = np.mean([int8(w).argmax() == fp32(w).argmax() for w in windows[16:]])
    assert agree >= 0.9


def own_plan():
    """Return the label of auto's own plan on this CPU and the peers only native bf16 adds."""
    from skobj_ros.backends.cpu import cpu_features
    native = cpu_features()['native_bf16']
    return ('bf16', ('openvino_bf16',)) if native else ('fp32', ())


def test_auto_times_the_candidates_and_keeps_the_fastest(pc3d, monkeypatch):
    from skobj_ros.backends import make_backend
    monkeypatch.setenv('SKOBJ_ROS_AUTO_PEERS', '1')
    model, meta, _, window = pc3d
    auto = make_backend('auto', model, window=window)
    assert re.fullmatch(r'auto: (\S+ \d+\.\d ms, )+\S+ \d+\.\d ms -> \S+', auto.timing)
    own, extra = own_plan()
    assert {own, 'onnxruntime', 'openvino', 'openvino/full', *extra} <= set(auto.timings)
    winner = min(auto.timings, key=auto.timings.get)
    assert auto.timing.endswith(f'-> {winner}')
    assert winner.split('/')[0] in (auto.engine, auto.name, f'{auto.engine}_{auto.name}')
    assert auto.timing in auto.describe()
    ref = make_backend('eager', model)
    assert np.abs(auto(window) - ref(window)).max() <= auto.tolerance


def test_auto_passes_over_a_peer_that_cannot_build(pc3d, monkeypatch):
    from skobj_ros.backends import BackendUnavailable, make_backend
    from skobj_ros.backends import timing
    monkeypatch.setenv('SKOBJ_ROS_AUTO_PEERS', '1')

    def broken(*args, **kwargs):
        raise BackendUnavailable('openvino is not installed (no module)')
    monkeypatch.setattr(timing, 'OpenVINOBackend', broken)  # what auto's candidates build
    model, meta, _, window = pc3d
    auto = make_backend('auto', model, window=window)
    lines = [n for n in auto.notes if n.startswith('openvino')]
    own, extra = own_plan()
    assert lines == [f'{label}: BackendUnavailable: openvino is not installed (no module)'
                     for label in ('openvino', 'openvino/full', *extra)]
    assert 'openvino' not in auto.timings and own in auto.timings
    assert np.all(np.isfinite(auto(window)))


def test_a_winner_that_fails_its_first_window_falls_back_to_the_own_plan(pc3d, monkeypatch):
    from skobj_ros.backends import make_backend
    model, meta, _, window = pc3d
    auto = make_backend('auto', model, meta.input_shape)
    own = auto.current

    class Failing:
        name, engine = 'fp32', 'openvino'

        def __call__(self, imgs):
            raise RuntimeError('compiled model lost')
    auto.put_first(Failing())
    assert np.all(np.isfinite(auto(window)))
    assert auto.current is own and 'fp32/openvino: RuntimeError: compiled model lost' in auto.notes


def test_the_node_parameters_pick_int8_and_auto(small_checkpoint, monkeypatch):
    from skobj_ros.core.params import defaults, PARAMS_BY_NAME
    from skobj_ros.core.recognizer import build_recognizer
    assert PARAMS_BY_NAME['allow_int8'].default is True
    assert {'onnxruntime', 'openvino', 'int8'} <= set(PARAMS_BY_NAME['backend'].choices)
    params = dict(defaults(), model_path=str(small_checkpoint), backend='int8')
    with pytest.raises(ValueError, match='no usable int8 model'):
        build_recognizer(params)
    monkeypatch.setenv('SKOBJ_ROS_AUTO_PEERS', '1')
    core = build_recognizer(dict(params, backend='auto'))
    assert core.backend.timing.startswith('auto: ')
    assert any(n.startswith('int8: no int8 model') for n in core.backend.notes)


def test_auto_times_at_the_node_cadence_and_gives_the_close_ones_more_rounds(monkeypatch):
    """A fake clock: each call costs its backend's ms, each pause what the cadence leaves."""
    from skobj_ros.backends import timing
    clock = {'now': 0.0}
    pauses = []

    class Fake:
        def __init__(self, ms):
            self.ms, self.calls = ms, 0

        def logits(self, window):
            self.calls += 1
            clock['now'] += self.ms / 1e3

    def sleep(seconds):
        pauses.append(seconds)
        clock['now'] += seconds
    monkeypatch.setattr(timing.time, 'perf_counter', lambda: clock['now'])
    backends = {'slow': Fake(40.0), 'a': Fake(10.0), 'b': Fake(10.5)}
    ms = timing.cadence_times(backends, None, cadence_s=0.25, sleep=sleep)
    assert ms == pytest.approx({'slow': 40.0, 'a': 10.0, 'b': 10.5})
    # every call after the idle gap the node leaves: the stride less the call, >= MIN_PAUSE_S
    assert pauses[:3] == pytest.approx([0.25, 0.25, 0.25])
    assert pauses[3:6] == pytest.approx([0.21, 0.24, 0.2395])
    assert backends['slow'].calls == timing.MIN_ROUNDS  # clearly slower: no more rounds
    assert backends['a'].calls == backends['b'].calls > timing.MIN_ROUNDS  # close: ranked longer
    fast = timing.cadence_times({'x': Fake(300.0)}, None, cadence_s=0.2, sleep=sleep)
    assert fast == pytest.approx({'x': 300.0}) and pauses[-1] == timing.MIN_PAUSE_S


def test_openvino_sends_no_telemetry_and_leaves_no_thread_at_exit(tmp_path):
    """Its telemetry thread, alive at exit, crashed the node's Ctrl-C (SIGSEGV) now and then."""
    import os
    import subprocess
    import sys
    from skobj_ros.networks.checkpoint import make_random_checkpoint
    path = tmp_path / 'small.safetensors'
    make_random_checkpoint(path, seed=1, class_names=['a', 'b'], clip_len=8,
                           heatmap_size=(24, 24), base_channels=4)
    code = ('import threading, numpy as np\n'
            'from skobj_ros.networks.checkpoint import load_checkpoint\n'
            'from skobj_ros.backends.peers import OpenVINOBackend\n'
            f'model, meta, _ = load_checkpoint({str(path)!r})\n'
            'OpenVINOBackend(model, input_shape=meta.input_shape).logits('
            'np.zeros(meta.input_shape, np.float32))\n'
            'print(sorted(t.name for t in threading.enumerate()))\n')
    env = {k: v for k, v in os.environ.items() if k != 'OPENVINO_TELEMETRY_OPTOUT'}
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert 'telemetry' not in out.stdout, out.stdout
