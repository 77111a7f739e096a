"""``render``: a bag becomes a video with skeletons, object colours and labels (real OpenCV)."""

import cv2
import numpy as np
import pytest
from skobj_ros.bags.demo_bag import make_demo_bag
from skobj_ros.layout import OBJECT_CLASS_COLORS_RGB
from skobj_ros.tools import render


@pytest.fixture(scope='module')
def demo_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('render') / 'demo.mcap'
    make_demo_bag(str(path), seconds=4.0, seed=1)
    return path


def frames_of(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    return frames


def test_render_writes_one_frame_per_skeleton_message_with_labels(demo_bag, tmp_path,
                                                                  small_checkpoint, capsys):
    out = tmp_path / 'demo.mp4'
    code = render.main([str(demo_bag), '--out', str(out), '--width', '640', '--quiet',
                        '-p', f'model_path:={small_checkpoint}', '-p', 'min_frames:=4'])
    assert code == 0
    assert '100 frames at 25 fps, 640x360' in capsys.readouterr().out
    frames = frames_of(out)
    assert len(frames) == 100 and frames[0].shape == (360, 640, 3)
    # the objects are drawn in the paper's colours (mp4v is lossy: nearest colour within 40)
    pixels = np.concatenate([f[::2, ::2].reshape(-1, 3) for f in frames[::10]]).astype(int)
    seen = 0
    for r, g, b in OBJECT_CLASS_COLORS_RGB:
        seen += int((np.abs(pixels - (b, g, r)).sum(axis=1) < 40).sum() > 20)
    assert seen >= 2


def test_render_draws_what_a_canvas_draws(tmp_path):
    from skobj_ros.core.frames import Objects, Skeletons
    canvas = render.Canvas((1920, 1080), 960)
    sk = Skeletons(stamp=0.0, keypoints=np.full((1, 17, 2), 800, np.float32),
                   scores=np.ones((1, 17), np.float32), persons=np.zeros(1, np.int64))
    obj = Objects(stamp=0.0, xy=np.array([[400.0, 600.0]], np.float32),
                  scores=np.array([0.9], np.float32), class_ids=np.array([1]))
    img = canvas.draw(sk, obj, [('hello', (255, 255, 255))], progress=0.5)
    assert img.shape == (540, 960, 3) and img.dtype == np.uint8
    assert tuple(img[300, 200]) == render.class_color_bgr(1)  # object center, scaled by 0.5
    assert tuple(img[400, 400]) == (255, 255, 255)  # the skeleton's joints
    assert img[-2, 100].mean() > 150 and img[-2, 900].mean() < 50  # progress bar half way


def test_render_rejects_bad_output_and_bags(demo_bag, tmp_path, capsys):
    assert render.main([str(demo_bag), '--out', str(tmp_path / 'x.gif'), '--no-recognize',
                        '--quiet']) == 2
    assert 'use one of .mp4' in capsys.readouterr().err
    assert render.main([str(tmp_path / 'missing.mcap'), '--out', str(tmp_path / 'x.mp4')]) == 2
    assert render.main([str(demo_bag), '--out', str(tmp_path / 'x.avi'), '--no-recognize',
                        '--quiet']) == 0
    assert len(frames_of(tmp_path / 'x.avi')) == 100
