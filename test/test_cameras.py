"""Several cameras in one recognizer (ROS-free): batched windows, per-camera equality, fusion."""

import numpy as np
import pytest
from skobj_ros.backends import make_backend
from skobj_ros.core.cameras import check_cameras, FUSED_SCHEMA, Fusion, run_batch
from skobj_ros.core.recognizer import Recognizer, RecognizerConfig
from skobj_ros.messages.frames import Objects, Skeletons
from skobj_ros.messages.topics import topic
from skobj_ros.networks.checkpoint import load_checkpoint


def feed(core, rng, t0=10.0, n=40, offset=0.0):
    """One camera's view: the same person at a per-camera place (``offset`` pixels)."""
    for i in range(n):
        t = t0 + i / 30
        kp = (rng.uniform(500, 700, (1, 17, 2)) + offset).astype(np.float32)
        core.add_skeletons(Skeletons(stamp=t, keypoints=kp,
                                     scores=np.full((1, 17), 0.9, np.float32),
                                     persons=np.zeros(1, np.int64), received=float(i)))
        core.add_objects(Objects(stamp=t, xy=np.array([[600 + offset, 600]], np.float32),
                                 scores=np.array([0.8], np.float32),
                                 class_ids=np.array([i % 7])))


@pytest.mark.parametrize('kind', ['eager', 'fp32'])
def test_batched_cameras_equal_single_camera_recognizers(small_checkpoint, kind):
    model, meta, cid = load_checkpoint(str(small_checkpoint))
    config = RecognizerConfig(window_sec=1.0, min_frames=3)
    shared = make_backend(kind, model)
    cams = [Recognizer(shared, meta, cid, RecognizerConfig(**vars(config))) for _ in range(3)]
    alone = [Recognizer(make_backend(kind, model), meta, cid, RecognizerConfig(**vars(config)))
             for _ in range(3)]
    for i, (a, b) in enumerate(zip(cams, alone)):
        feed(a, np.random.default_rng(i), offset=150.0 * i)
        feed(b, np.random.default_rng(i), offset=150.0 * i)
    snaps = [c.snapshot()[0] for c in cams]
    batched = run_batch(list(zip(cams, snaps)), shared)
    single = [b.run(b.snapshot()[0]) for b in alone]
    for got, want in zip(batched, single):
        assert got['label'] == want['label'] and got['stamp'] == want['stamp']
        for name in meta.class_names:
            assert abs(got['scores'][name] - want['scores'][name]) <= 1e-4
    # The views differ, so the cameras' probabilities do too (the batch kept them apart).
    assert batched[0]['scores'] != batched[1]['scores']


def test_fusion_means_the_cameras_within_one_stride():
    names = ['a', 'b', 'c']
    fusion = Fusion(names, stride_sec=0.5)
    assert fusion.fuse() is None

    def result(stamp, probs):
        return {'stamp': stamp, 'window_start': stamp - 2.0, 'label': names[int(np.argmax(probs))],
                'scores': dict(zip(names, probs)), 'model': 'm'}
    fusion.add('top', result(10.0, [0.6, 0.3, 0.1]))
    fusion.add('front', result(10.1, [0.2, 0.7, 0.1]))
    fusion.add('side', result(9.0, [0.0, 0.0, 1.0]))  # older than one stride: left out
    fused = fusion.fuse()
    assert fused['schema'] == FUSED_SCHEMA
    assert fused['cameras'] == ['front', 'top'] and fused['left_out'] == ['side']
    assert fused['scores'] == pytest.approx({'a': 0.4, 'b': 0.5, 'c': 0.1})
    assert fused['label'] == 'b' and fused['score'] == pytest.approx(0.5)
    assert fused['stamp'] == 10.1 and fused['window_start'] == 8.0
    assert fused['camera_labels'] == {'front': 'b', 'top': 'a'}
    fusion.add('side', result(10.2, [0.0, 0.0, 1.0]))
    assert fusion.fuse()['cameras'] == ['front', 'side', 'top']


def test_camera_names_and_topics():
    assert check_cameras([]) == ()
    assert check_cameras(['cam_top', '/cell/front']) == ('cam_top', '/cell/front')
    for bad in (['cam top'], ['1cam'], ['a//b'], ['top', '/top']):
        with pytest.raises(ValueError, match='cameras'):
            check_cameras(bad)
    assert topic('', 'skeletons') == 'skeletons'
    assert topic('cam_top', 'action') == 'cam_top/action'
    assert topic('/cell/front/', 'objects') == '/cell/front/objects'


def test_camera_set_runs_one_batch_per_tick_and_fuses(small_checkpoint):
    from skobj_ros.core.cameras import CameraSet
    model, meta, cid = load_checkpoint(str(small_checkpoint))
    first = Recognizer(make_backend('eager', model), meta, cid,
                       RecognizerConfig(window_sec=1.0, min_frames=3))
    cams = CameraSet(first, ['top', 'front', 'side'])
    assert cams.multi and cams.names == ('top', 'front', 'side') and cams.first is first
    for i, name in enumerate(('top', 'front')):
        feed(cams.cores[name], np.random.default_rng(i), offset=100.0 * i)
    ready, skipped = cams.snapshots()
    assert [n for n, _ in ready] == ['top', 'front'] and skipped == {'side': 'no_fresh_skeletons'}
    out, fused, _ = cams.run(ready)
    assert [r['camera'] for _, r in out] == ['top', 'front'] and out[0][1]['batch'] == 2
    assert fused['cameras'] == ['front', 'top']
    mean = np.mean([[r['scores'][c] for c in meta.class_names] for _, r in out], axis=0)
    assert fused['score'] == pytest.approx(mean.max())
    with pytest.raises(ValueError, match='stride_sec'):
        cams.reconfigure(stride_sec=0.0)
    cams.reconfigure(stride_sec=0.25)
    assert all(c.config.stride_sec == 0.25 for c in cams.cores.values())
    assert cams.fusion.stride_sec == 0.25
    single = CameraSet(first)
    assert not single.multi and single.names == ('',)
    feed(first, np.random.default_rng(5), t0=20.0)
    out, fused, imgs = single.run(single.snapshots()[0], keep_input=True)
    assert fused is None and 'camera' not in out[0][1]
    assert imgs.shape == (meta.in_channels, meta.clip_len, *meta.heatmap_size)  # debug picture
