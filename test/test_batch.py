"""Batched inference (several cameras' windows in one forward pass) equals window by window."""

import numpy as np
import pytest
from skobj_ros.backends import make_backend, OneDNNBackend
from skobj_ros.encoding import build_pipeline
from skobj_ros.networks.checkpoint import load_checkpoint, make_random_checkpoint
import torch

CLIP_LEN, SIZE = 8, 32
SHAPE = (24, CLIP_LEN, SIZE, SIZE)


@pytest.fixture(scope='module', autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope='module')
def model(tmp_path_factory):
    path = tmp_path_factory.mktemp('ckpt') / 'small.safetensors'
    make_random_checkpoint(str(path), seed=5, class_names=[f'c{i}' for i in range(5)],
                           clip_len=CLIP_LEN, heatmap_size=(SIZE, SIZE), base_channels=8,
                           stage_blocks=(1, 1, 1))
    return load_checkpoint(str(path))[0]


@pytest.fixture(scope='module')
def sparse_windows():
    """Three cameras' heatmap windows (sparse: the stem kernel's case)."""
    rng = np.random.default_rng(1)
    pipeline = build_pipeline(CLIP_LEN, SIZE)
    out = []
    for _ in range(3):
        kp = rng.uniform(300, 1500, (2, CLIP_LEN, 17, 2)).astype(np.float32)
        xy = rng.uniform(200, 900, (CLIP_LEN, 5, 2)).astype(np.float32)
        clip = {'keypoint': kp, 'keypoint_score': np.ones((2, CLIP_LEN, 17), np.float32),
                'object_xy': xy, 'object_score': np.ones((CLIP_LEN, 5), np.float32),
                'object_class': rng.integers(0, 7, (CLIP_LEN, 5)), 'img_shape': (1080, 1920),
                'total_frames': CLIP_LEN}
        out.append(pipeline(clip)['imgs'])
    return np.stack(out)


@pytest.fixture(scope='module')
def dense_windows():
    """Dense inputs: the dense stem, in chunks of frames."""
    return np.random.default_rng(2).random((3,) + SHAPE).astype(np.float32)


BUILDERS = {
    'eager': lambda m: make_backend('eager', m, SHAPE),
    'fp32': lambda m: make_backend('fp32', m, SHAPE, engine='onednn'),
    'fp32_chunked': lambda m: OneDNNBackend(m, torch.float32, SHAPE, chunk_frames=3),
    'fp32_channels_last': lambda m: make_backend('fp32', m, SHAPE, engine='channels_last'),
    'auto': lambda m: make_backend('auto', m, SHAPE),
}


@pytest.mark.parametrize('kind', sorted(BUILDERS))
@pytest.mark.parametrize('inputs', ['sparse_windows', 'dense_windows'])
def test_batch_rows_equal_single_windows(kind, inputs, model, request):
    windows = request.getfixturevalue(inputs)
    backend = BUILDERS[kind](model)
    eager = make_backend('eager', model)
    # fp32 engines agree to 1e-4; auto runs bf16 where the CPU has it natively (its tolerance)
    atol = max(1e-4, backend.tolerance)
    single = np.stack([backend.logits(w) for w in windows])
    for n in (3, 2, 3):  # a second batch size, then the first again (its packing kept)
        batch = backend.logits_batch(windows[:n])
        assert batch.shape == (n, 5)
        np.testing.assert_allclose(batch, single[:n], atol=atol, rtol=0)
    np.testing.assert_allclose(backend.logits_batch(windows),
                               np.stack([eager.logits(w) for w in windows]), atol=atol, rtol=0)
    probs = backend.probs_batch(windows)
    np.testing.assert_allclose(probs, np.stack([backend(w) for w in windows]), atol=atol)
    np.testing.assert_allclose(probs.sum(axis=1), 1.0)


def test_sparse_batch_uses_the_stem_kernel_per_window(model, sparse_windows):
    backend = make_backend('fp32', model, SHAPE, engine='onednn')
    if backend.sparse is None:
        pytest.skip(f'sparse stem not built: {backend.stem_note}')
    before = dict(backend.stem_counts)
    backend.logits_batch(sparse_windows)
    assert backend.stem_counts['sparse'] - before['sparse'] == 3


def test_a_batch_must_be_windows_of_the_model(model, sparse_windows):
    backend = make_backend('fp32', model, SHAPE, engine='onednn')
    with pytest.raises(ValueError, match='batch of windows'):
        backend.logits_batch(sparse_windows[0])
    with pytest.raises(ValueError, match='channels'):
        backend.logits_batch(sparse_windows[:, :3])
