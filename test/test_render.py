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
    from skobj_ros.messages.frames import Objects, Skeletons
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


def _skeleton_with_arms_apart():
    """One person, arms held out sideways: the left forearm right of the body, as seen."""
    from skobj_ros.messages.frames import Skeletons
    kp = np.full((1, 17, 2), 960.0, np.float32)
    kp[0, 5], kp[0, 7], kp[0, 9] = (1100, 400), (1300, 400), (1500, 400)   # left arm
    kp[0, 6], kp[0, 8], kp[0, 10] = (820, 400), (620, 400), (420, 400)     # right arm
    kp[0, 11], kp[0, 12] = (1060, 800), (860, 800)                         # hips
    return Skeletons(stamp=0.0, keypoints=kp, scores=np.ones((1, 17), np.float32),
                     persons=np.zeros(1, np.int64))


def test_render_draws_left_and_right_limbs_in_two_colours():
    canvas = render.Canvas((1920, 1080), 960)
    img = canvas.draw(_skeleton_with_arms_apart(), None)
    left = tuple(int(v) for v in img[200, 700])    # left forearm midpoint (1400, 400) / 2
    right = tuple(int(v) for v in img[200, 260])   # right forearm midpoint (520, 400) / 2
    torso = tuple(int(v) for v in img[200, 480])   # shoulder line midpoint (960, 400) / 2
    assert left == render.LIMB_COLORS['left'] and right == render.LIMB_COLORS['right']
    assert left != right and torso == render.LIMB_COLORS['middle']
    assert len({left, right, torso}) == 3


def _contrast(rgb_a, rgb_b):
    """WCAG 2 contrast ratio of two sRGB colours."""
    def lum(rgb):
        c = np.asarray(rgb, np.float64) / 255.0
        c = np.where(c <= 0.03928, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
        return 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
    hi, lo = sorted((lum(rgb_a), lum(rgb_b)), reverse=True)
    return (hi + 0.05) / (lo + 0.05)


def test_every_object_class_stands_out_on_the_canvas_and_from_the_limbs():
    background_rgb = render.BACKGROUND[::-1]
    limbs_rgb = {c[::-1] for c in render.LIMB_COLORS.values()}
    for rgb in OBJECT_CLASS_COLORS_RGB:
        assert _contrast(rgb, background_rgb) >= 4.5, rgb
        assert tuple(rgb) not in limbs_rgb
    assert len(set(OBJECT_CLASS_COLORS_RGB)) == len(OBJECT_CLASS_COLORS_RGB)


def test_render_size_gives_that_frame_size(demo_bag, tmp_path, capsys):
    out = tmp_path / 'sized.avi'
    assert render.main([str(demo_bag), '--out', str(out), '--frame-size', '320x240',
                        '--no-recognize', '--no-progress']) == 0
    assert '320x240' in capsys.readouterr().out
    frames = frames_of(out)
    assert len(frames) == 100 and frames[0].shape == (240, 320, 3)
    # the 16:9 image is fitted and centred: darker bars above and below it
    canvas = render.Canvas((1920, 1080), size=(320, 240))
    img = canvas.draw(None, None)
    assert tuple(img[2, 160]) == render.LETTERBOX and tuple(img[120, 160]) == render.BACKGROUND
    for bad, why in (('321x240', 'even'), ('320', 'WIDTHxHEIGHT'), ('8x8', 'must be in')):
        assert render.main([str(demo_bag), '--out', str(out), '--frame-size', bad,
                            '--no-recognize', '--no-progress']) == 2
        assert why in capsys.readouterr().err


def test_the_next_action_counts_down_between_windows():
    window = {'stamp': 10.0, 'next_actions': [{'label': 'spin leg', 'probability': 0.9}],
              'next_in_s': 1.5, 'next_source': 'task_model'}
    assert render.next_line(window, 10.0) == 'next: spin leg in 1.5 s'
    assert render.next_line(window, 10.24) == 'next: spin leg in 1.3 s'
    assert render.next_line(window, 12.0) == 'next: spin leg in 0.0 s'  # due, never negative
    assert render.next_line(dict(window, next_actions=[], next_in_s=None), 10.0) == ''
    assert render.next_line(None, 10.0) == ''


def test_render_draws_the_next_action_with_a_task_model(demo_bag, tmp_path, small_checkpoint):
    from skobj_ros.core.task_model import fit, save
    names = [f'action {i}' for i in range(5)]
    task = tmp_path / 'script.task.json'
    save(task, fit([[(2.0 * k, 2.0 * k + 2.0, names[k % 5]) for k in range(10)]], names))
    out = tmp_path / 'next.avi'
    assert render.main([str(demo_bag), '--out', str(out), '--width', '1280', '--quiet',
                        '-p', f'model_path:={small_checkpoint}', '-p', 'min_frames:=4',
                        '-p', f'task_model_path:={task}']) == 0
    frames = frames_of(out)
    # the next-action line's colour, under the labels on the left (MJPG is lossy)
    color = np.array((230, 200, 120))
    band = [int((np.abs(f[60:140, :640].astype(int) - color).sum(axis=2) < 60).sum())
            for f in frames]
    assert band[0] == 0 and max(band) > 50, band  # not before the first window, then drawn
