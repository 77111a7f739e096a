"""The sparse stem kernel against torch's conv + ReLU + max pool, and its use by the backends."""

import os

import numpy as np
import pytest
from skobj_ros.backends import cpu_features, make_backend, OneDNNBackend, sparse_stem
from skobj_ros.backends.sparse_stem import SparseStem, unfit
from skobj_ros.networks.checkpoint import load_checkpoint, make_random_checkpoint
import torch
import torch.nn.functional as F

needs_kernel = pytest.mark.skipif(sparse_stem.UNAVAILABLE is not None,
                                  reason=str(sparse_stem.UNAVAILABLE))


def test_kernel_is_built_where_required():
    # .ci/run builds from scratch with a compiler, so there the kernel must exist.
    if os.environ.get('SKOBJ_ROS_REQUIRE_SPARSE_STEM') != '1':
        pytest.skip('the kernel is optional on this install (no C compiler is fine); .ci/run '
                    'sets SKOBJ_ROS_REQUIRE_SPARSE_STEM=1 to require it')
    assert sparse_stem.UNAVAILABLE is None


def spec(out_channels=32, in_channels=5, kernel=(7, 7), pool=(3, 3), seed=0):
    g = torch.Generator().manual_seed(seed)
    stem = {'weight': torch.randn(out_channels, in_channels, 1, *kernel, generator=g,
                                  dtype=torch.float64),
            'bias': torch.randn(out_channels, generator=g, dtype=torch.float64) * 0.5,
            'padding': [0, kernel[0] // 2, kernel[1] // 2], 'stride': [1, 1, 1],
            'dilation': [1, 1, 1]}
    return stem, {'kernel_size': (1, *pool), 'stride': (1, 1, 1),
                  'padding': (0, pool[0] // 2, pool[1] // 2)}


def sparse_window(shape, density, seed=0):
    """Return a float32 window with ``density`` nonzeros, borders and corners included."""
    rng = np.random.default_rng(seed)
    x = (rng.random(shape) < density) * rng.uniform(0.05, 1.0, shape)
    x[:, :, 0, 0] = 0.7
    x[:, :, -1, -1] = 0.3
    x[0, :, :, -1] = 0.2
    return torch.from_numpy(x.astype(np.float32))


def reference(x, stem, pool, t0=0, t1=None):
    """Return torch's pool(relu(conv(x) + b)) of frames [t0, t1) as [t, H, W, O]."""
    y = F.conv3d(x[None, :, t0:t1].double(), stem['weight'], stem['bias'],
                 padding=stem['padding'])
    y = F.max_pool3d(F.relu(y), pool['kernel_size'], pool['stride'], pool['padding'])
    return y[0].permute(1, 2, 3, 0).float()


@needs_kernel
@pytest.mark.parametrize('out_channels,kernel,pool', [
    (32, (7, 7), (3, 3)),   # PC3D's stem: the constant-width fast path
    (20, (7, 7), (3, 3)),   # any other width: the generic path
    (32, (3, 5), (1, 1)),   # non-square kernel, no pool
    (8, (5, 3), (5, 3)),    # pool wider than the kernel's reach in one direction
])
@pytest.mark.parametrize('density', [0.01, 0.2, 1.0])
def test_fp32_equals_torch(out_channels, kernel, pool, density):
    stem, pool_spec = spec(out_channels, 5, kernel, pool)
    x = sparse_window((5, 4, 13, 11), density)
    got = SparseStem(stem, pool_spec)(x, 0, 4)
    assert got.shape == (1, out_channels, 4, 13, 11)
    assert got.is_contiguous(memory_format=torch.channels_last_3d)
    want = reference(x, stem, pool_spec)
    np.testing.assert_allclose(got[0].permute(1, 2, 3, 0).numpy(), want.numpy(),
                               rtol=1e-5, atol=1e-5)


@needs_kernel
def test_frame_range_threads_and_buffer_reuse():
    stem, pool = spec()
    x = sparse_window((5, 9, 16, 16), 0.05, seed=1)
    kernel = SparseStem(stem, pool)
    out = kernel.new_out(5, 16, 16)
    one = kernel(x, 2, 7, out=out, threads=1).clone()
    # Each frame's arithmetic is the same whichever thread does it: equal to the bit.
    assert torch.equal(kernel(x, 2, 7, out=out, threads=3), one)
    assert kernel(x, 2, 7, out=out).data_ptr() == out.data_ptr()
    np.testing.assert_allclose(one[0].permute(1, 2, 3, 0).numpy(),
                               reference(x, stem, pool, 2, 7).numpy(), rtol=1e-5, atol=1e-5)


@needs_kernel
def test_bf16_is_the_fp32_result_rounded_like_torch():
    stem, pool = spec()
    x = sparse_window((5, 3, 16, 16), 0.05, seed=2)
    fp32 = SparseStem(stem, pool, torch.float32)(x, 0, 3)
    bf16 = SparseStem(stem, pool, torch.bfloat16)(x, 0, 3)
    assert bf16.dtype == torch.bfloat16
    assert torch.equal(bf16, fp32.to(torch.bfloat16))


@needs_kernel
def test_empty_window_and_negative_zero():
    stem, pool = spec()
    x = torch.zeros(5, 2, 8, 8)
    x[1, 0, 3, 3] = -0.0
    got = SparseStem(stem, pool)(x, 0, 2)
    want = torch.relu(stem['bias'].float()).view(1, -1, 1, 1, 1).expand_as(got)
    assert torch.equal(got, want)
    assert SparseStem(stem, pool).count_nonzero(x, 0, 2) == 0


@needs_kernel
def test_count_and_density_threshold():
    stem, pool = spec()
    x = sparse_window((5, 4, 10, 10), 0.02, seed=3)
    kernel = SparseStem(stem, pool, max_density=0.5)
    assert kernel.count_nonzero(x, 1, 3) == int((x[:, 1:3] != 0).sum())
    assert kernel.worth_it(x, 0, 4)
    assert not kernel.worth_it(torch.ones(5, 4, 10, 10), 0, 4)


@needs_kernel
@pytest.mark.parametrize('bad,message', [
    (lambda x: x.double(), 'contiguous float32'),
    (lambda x: x.transpose(2, 3), 'contiguous float32'),
    (lambda x: x[:3], 'window has 3 channels, the stem takes 5'),
])
def test_bad_windows_are_refused(bad, message):
    stem, pool = spec()
    x = sparse_window((5, 2, 8, 8), 0.1)
    with pytest.raises(ValueError, match=message):
        SparseStem(stem, pool)(bad(x), 0, 2)


@needs_kernel
def test_bad_frames_and_buffers_are_refused():
    stem, pool = spec()
    kernel = SparseStem(stem, pool)
    x = sparse_window((5, 2, 8, 8), 0.1)
    with pytest.raises(ValueError, match=r'frames \[1, 3\) outside a 2-frame window'):
        kernel(x, 1, 3)
    with pytest.raises(ValueError, match='out must be a contiguous torch.float32 tensor'):
        kernel(x, 0, 2, out=torch.empty(2, 8, 8, 31))


@pytest.mark.parametrize('change,message', [
    (lambda s, p: s.update(stride=[1, 2, 2]), 'not a 1 x k x k "same" convolution'),
    (lambda s, p: s.update(padding=[0, 2, 2]), 'not a 1 x k x k "same" convolution'),
    (lambda s, p: s.update(weight=torch.zeros(32, 5, 3, 7, 7)), '"same" convolution'),
    (lambda s, p: p.update(stride=(1, 2, 2)), 'not a 1 x k x k stride-1 "same" max pool'),
])
def test_stems_the_kernel_cannot_do_are_named(change, message):
    stem, pool = spec()
    change(stem, pool)
    if sparse_stem.UNAVAILABLE is None:
        assert message in unfit(stem, pool)
    else:
        assert unfit(stem, pool) == sparse_stem.UNAVAILABLE


# --------------------------------------------------------------------------- in the backends

@pytest.fixture(scope='module')
def model(tmp_path_factory):
    path = tmp_path_factory.mktemp('ckpt') / 'stem.safetensors'
    make_random_checkpoint(str(path), seed=5, class_names=[f'c{i}' for i in range(4)],
                           clip_len=8, heatmap_size=(24, 24), base_channels=32,
                           stage_blocks=(1, 1, 1))
    return load_checkpoint(str(path))[0]


@needs_kernel
@pytest.mark.parametrize('dtype', [torch.float32, torch.bfloat16])
def test_backend_runs_sparse_windows_sparse_and_dense_windows_dense(model, dtype):
    if dtype == torch.bfloat16 and not cpu_features()['native_bf16']:
        pytest.skip('CPU has no native bf16')
    shape = (24, 8, 24, 24)
    backend = OneDNNBackend(model, dtype, shape, chunk_frames=3)
    dense_only = OneDNNBackend(model, dtype, shape, chunk_frames=3, sparse_stem=False)
    eager = make_backend('eager', model)
    assert 'sparse stem' in backend.describe()
    assert 'dense stem (disabled)' in dense_only.describe()
    atol = 2e-2 if dtype == torch.bfloat16 else 1e-4
    sparse = sparse_window(shape, 0.005, seed=6).numpy()
    dense = np.random.default_rng(7).random(shape, dtype=np.float32)
    for window, path in ((sparse, 'sparse'), (dense, 'dense')):
        before = dict(backend.stem_counts)
        got = backend(window)
        assert backend.stem_counts[path] == before[path] + 1
        np.testing.assert_allclose(got, eager(window), rtol=0, atol=atol)
        np.testing.assert_allclose(got, dense_only(window), rtol=0, atol=atol)
    assert dense_only.stem_counts['sparse'] == 0


def test_backend_without_the_kernel_says_so(model, monkeypatch):
    monkeypatch.setattr(sparse_stem, '_stem', None)
    monkeypatch.setattr(sparse_stem, 'UNAVAILABLE', 'the sparse stem kernel is not built (test)')
    backend = OneDNNBackend(model, torch.float32, (24, 8, 24, 24))
    assert backend.sparse is None
    assert 'dense stem (the sparse stem kernel is not built (test))' in backend.describe()
    window = sparse_window((24, 8, 24, 24), 0.01).numpy()
    np.testing.assert_allclose(backend(window), make_backend('eager', model)(window),
                               rtol=0, atol=1e-4)
