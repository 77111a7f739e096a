"""Inference backends against the eager reference: values, choice, fallbacks, threads."""

import os
import threading

import numpy as np
import pytest
from skobj_ros import families
from skobj_ros.backends import auto as backend_factory, onednn
from skobj_ros.backends import BACKENDS, BackendUnavailable, cpu_features, make_backend
from skobj_ros.encoding import build_pipeline
from skobj_ros.networks.checkpoint import load_checkpoint, make_random_checkpoint
import torch

NATIVE_BF16 = cpu_features()['native_bf16']
needs_bf16 = pytest.mark.skipif(not NATIVE_BF16, reason='CPU has no native bf16')
CLIP_LEN, SIZE = 8, 32
SHAPE = (24, CLIP_LEN, SIZE, SIZE)


@pytest.fixture(scope='module', autouse=True)
def one_thread():
    # Two cores shared with other jobs: more threads than free cores makes OpenMP spin-wait.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope='module')
def model(tmp_path_factory):
    path = tmp_path_factory.mktemp('ckpt') / 'small.safetensors'
    make_random_checkpoint(str(path), seed=3, class_names=[f'c{i}' for i in range(6)],
                           clip_len=CLIP_LEN, heatmap_size=(SIZE, SIZE), base_channels=8)
    return load_checkpoint(str(path))[0]


def random_clip(rng, frames=12, persons=2, objects=10):
    """Return a moving two-person clip with objects near the hands, as a window would be."""
    t = np.arange(frames)[:, None]
    base = rng.uniform(300, 1500, (persons, 1, 17, 2))
    kp = base + rng.normal(0, 30, (persons, 1, 17, 2)) * np.sin(t / 3.0)[None, :, :, None]
    xy = rng.uniform((400, 200), (1500, 900), (frames, objects, 2))
    return {'keypoint': kp.astype(np.float32),
            'keypoint_score': rng.uniform(0.3, 1.0, (persons, frames, 17)).astype(np.float32),
            'object_xy': xy.astype(np.float32),
            'object_score': rng.uniform(0.2, 1.0, (frames, objects)).astype(np.float32),
            'object_class': rng.integers(0, 7, (frames, objects)),
            'img_shape': (1080, 1920), 'total_frames': frames}


@pytest.fixture(scope='module')
def windows():
    rng = np.random.default_rng(0)
    pipeline = build_pipeline(CLIP_LEN, SIZE)
    return [pipeline(random_clip(rng))['imgs'] for _ in range(12)]


@pytest.fixture(scope='module')
def reference(model, windows):
    eager = make_backend('eager', model)
    return np.stack([eager.logits(w) for w in windows])


def softmax(logits):
    e = np.exp(logits - logits.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


@pytest.mark.parametrize('engine', ['onednn', 'channels_last'])
def test_fp32_equals_eager(model, windows, reference, engine):
    backend = make_backend('fp32', model, SHAPE, engine=engine)
    assert (backend.name, backend.engine) == ('fp32', engine)
    logits = np.stack([backend.logits(w) for w in windows])
    np.testing.assert_allclose(logits, reference, rtol=0, atol=1e-4)
    probs = np.stack([backend(w) for w in windows])
    np.testing.assert_allclose(probs, softmax(reference), rtol=0, atol=1e-4)
    assert probs.dtype == np.float64 and np.allclose(probs.sum(axis=1), 1.0)


@needs_bf16
@pytest.mark.parametrize('engine', ['onednn', 'channels_last'])
def test_bf16_close_to_eager_and_same_top1(model, windows, reference, engine):
    backend = make_backend('bf16', model, SHAPE, engine=engine)
    assert (backend.name, backend.engine) == ('bf16', engine)
    logits = np.stack([backend.logits(w) for w in windows])
    scale = np.abs(reference).max()
    assert np.abs(logits - reference).max() <= 0.05 * scale
    np.testing.assert_allclose(np.stack([backend(w) for w in windows]), softmax(reference),
                               rtol=0, atol=backend.tolerance)
    agree = (logits.argmax(axis=1) == reference.argmax(axis=1)).mean()
    assert agree >= 11 / 12


def test_bf16_refused_without_native_support(model, monkeypatch):
    features = dict(cpu_features(), native_bf16=False, capability='AVX2')
    monkeypatch.setattr(backend_factory, 'cpu_features', lambda: features)
    with pytest.raises(BackendUnavailable, match='no native bf16.*use fp32 or auto'):
        make_backend('bf16', model)
    auto = make_backend('auto', model, SHAPE)
    assert auto.name == 'fp32' and any('no native bf16' in n for n in auto.notes)


def test_auto_picks_the_fastest_valid_backend(model, windows, reference):
    auto = make_backend('auto', model, SHAPE)
    assert auto.name == ('bf16' if NATIVE_BF16 else 'fp32') and auto.engine == 'onednn'
    probs = np.stack([auto(w) for w in windows])
    np.testing.assert_allclose(probs, softmax(reference), rtol=0, atol=auto.tolerance)
    assert auto.startup_s > 0 and 'auto ->' in auto.describe()


@pytest.mark.parametrize('kind,engine,message', [
    ('tensorrt', None, r"backend='tensorrt': must be one of \('auto', 'eager', 'fp32', 'bf16', "
                       r"'onnxruntime', 'openvino', 'int8'\)"),
    ('fp32', 'tvm', r"engine='tvm': must be one of"),
])
def test_unknown_backend_or_engine_is_rejected(model, kind, engine, message):
    with pytest.raises(ValueError, match=message):
        make_backend(kind, model, engine=engine)
    assert set(BACKENDS) == {'auto', 'eager', 'fp32', 'bf16', 'onnxruntime', 'openvino', 'int8'}


def test_wrong_window_is_rejected_and_input_is_not_modified(model, windows):
    backend = make_backend('fp32', model)
    with pytest.raises(ValueError, match='channels'):
        backend(np.zeros((17, CLIP_LEN, SIZE, SIZE), np.float32))
    with pytest.raises(ValueError, match=r'\[C, T, H, W\]'):
        backend(np.zeros((1,) + SHAPE, np.float32))
    window = windows[0].copy()
    backend(window)
    np.testing.assert_array_equal(window, windows[0])


def test_a_new_window_shape_is_prepared_on_first_use(model):
    eager, fast = make_backend('eager', model), make_backend('fp32', model, SHAPE)
    other = np.random.default_rng(1).random((24, 4, 24, 40), dtype=np.float32)
    np.testing.assert_allclose(fast.logits(other), eager.logits(other), atol=1e-4)


def test_build_failure_falls_back_to_the_next_engine(model, monkeypatch, windows, reference):
    def broken(*args, **kwargs):
        raise BackendUnavailable('oneDNN ops missing')
    monkeypatch.setitem(families.get('pc3d').engines, 'onednn', broken)
    backend = make_backend('fp32', model, SHAPE)
    assert backend.engine == 'channels_last'
    np.testing.assert_allclose(backend.logits(windows[0]), reference[0], atol=1e-4)


def test_auto_falls_back_when_the_first_window_fails(model, monkeypatch, windows, reference):
    def fail(self, x):
        raise RuntimeError('primitive creation failed')
    monkeypatch.setattr(onednn.OneDNNBackend, '_logits', fail)
    auto = make_backend('auto', model)  # lazy: the failure comes with the first window
    probs = auto(windows[0])
    assert auto.engine == 'channels_last'
    assert any('primitive creation failed' in note for note in auto.notes)
    np.testing.assert_allclose(probs, softmax(reference[0]), atol=auto.tolerance)


def test_a_model_the_plan_does_not_know_is_refused_or_run_eagerly():
    other = torch.nn.Sequential(torch.nn.Conv3d(24, 4, 1), torch.nn.Flatten(),
                                torch.nn.Linear(4, 3))
    with pytest.raises(BackendUnavailable, match='not a PC3D network'):
        make_backend('fp32', other)
    assert make_backend('auto', other).name == 'eager'


def test_built_in_one_thread_called_from_others(model, windows, reference):
    backend = make_backend('auto', model, SHAPE)
    out, errors = {}, []

    def work(i):
        try:
            out[i] = [backend(windows[j]) for j in range(i, len(windows), 3)]
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)
    threads = [threading.Thread(target=work, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not errors and len(out) == 3
    for i, probs in out.items():
        np.testing.assert_allclose(probs, softmax(reference[i::3]), atol=backend.tolerance)


@pytest.mark.skipif(not os.environ.get('SKOBJ_TEST_COMPILE'),
                    reason='torch.compile takes 20-45 s here; set SKOBJ_TEST_COMPILE=1')
def test_compile_engine_equals_eager(model, windows, reference, tmp_path, monkeypatch):
    monkeypatch.setenv('TORCHINDUCTOR_CACHE_DIR', str(tmp_path / 'inductor'))
    backend = make_backend('fp32', model, SHAPE, engine='compile')
    np.testing.assert_allclose(backend.logits(windows[0]), reference[0], atol=1e-4)


@pytest.mark.parametrize('dtype', [torch.float32, torch.bfloat16])
@pytest.mark.parametrize('kernel,padding', [((1, 3, 3), (0, 1, 1)), ((1, 5, 3), (0, 2, 1)),
                                            ((1, 1, 3), (0, 0, 1)), ((3, 3, 3), (1, 1, 1))])
def test_fast_max_pool_equals_aten_on_relu_outputs(dtype, kernel, padding):
    x = torch.relu(torch.randn(1, 5, 3, 9, 11, generator=torch.Generator().manual_seed(0)))
    x = x.to(dtype).contiguous(memory_format=torch.channels_last_3d)
    x[0, :, 1, 4, 4] = float('inf')
    pool = {'kernel_size': kernel, 'stride': (1, 1, 1), 'padding': padding}
    got = onednn.max_pool(x, pool)
    want = torch.nn.functional.max_pool3d(x, kernel, 1, padding)
    assert got.dtype == dtype and torch.equal(got, want)


@pytest.mark.parametrize('dtype', [torch.float32, torch.bfloat16])
def test_frame_chunks_give_the_whole_window_result(model, windows, reference, dtype):
    if dtype == torch.bfloat16 and not NATIVE_BF16:
        pytest.skip('CPU has no native bf16')
    # The dense stem's path (windows the sparse stem takes run whole).
    whole = onednn.OneDNNBackend(model, dtype, SHAPE, chunk_frames=CLIP_LEN, sparse_stem=False)
    chunked = onednn.OneDNNBackend(model, dtype, SHAPE, chunk_frames=3, sparse_stem=False)
    assert chunked.front == 4 and chunked._chunks(SHAPE) == [(0, 3), (3, 5), (5, 8)]
    # Every frame gets the same arithmetic; only oneDNN's choice of kernel per shape (and,
    # in bf16, the rounding that follows it) may differ.
    atol = 5e-2 if dtype == torch.bfloat16 else 1e-5
    for window, want in zip(windows[:4], reference):
        got = chunked.logits(window)
        np.testing.assert_allclose(got, whole.logits(window), rtol=0, atol=atol)
        np.testing.assert_allclose(got, want, rtol=0, atol=max(atol, 1e-4))


RETAIN_PROBE = """
import numpy as np
import torch
from skobj_ros.backends import make_backend, retain_freed_memory
from skobj_ros.networks.pc3d import PC3D
applied = retain_freed_memory()
torch.manual_seed(0)
model = PC3D(in_channels=24, num_classes=5)
shape = (24, 8, 32, 32)
window = np.random.default_rng(0).random(shape, dtype=np.float32)
fast = make_backend('fp32', model, shape)
eager = make_backend('eager', model)
same = all(np.abs(fast(window) - eager(window)).max() <= fast.tolerance for _ in range(3))
print(applied, same)
"""


@pytest.mark.skipif(not (os.uname().sysname == 'Linux' and os.confstr('CS_GNU_LIBC_VERSION')),
                    reason='glibc only')
def test_retained_memory_applies_on_glibc_and_windows_stay_correct():
    # Process-wide malloc settings: in a process of its own. Page faults per window are
    # measured by the bench (python -m skobj_ros bench, section micro).
    import subprocess
    import sys
    out = subprocess.run([sys.executable, '-c', RETAIN_PROBE], capture_output=True, text=True,
                         timeout=300, check=True).stdout.split()
    assert out == ['True', 'True'], out
