"""The synthetic segmenter: detections drawn as part shapes come back as their centers."""

import numpy as np
from skobj_ros.core.masks import find_instances, MaskSettings
from skobj_ros.datasets.mask_render import part_sizes, render_masks


def test_isolated_parts_come_back_at_their_detections_with_their_scores():
    xy = np.array([[300.0, 200.0], [900.3, 610.7], [1500.0, 300.0], [0.0, 0.0]])
    scores = np.array([0.9, 0.35, 0.6, 0.0])  # the last slot is padding
    classes = np.array([0, 1, 6, -1])
    for scale in (1.0, 0.5, 0.25):
        px, sc = render_masks(xy, scores, classes, (1920, 1080), px_per_m=400.0, scale=scale)
        assert px.shape == (round(1080 * scale), round(1920 * scale), 2)
        assert px.dtype == np.uint8 and sc.dtype == np.float32
        found = find_instances(px, MaskSettings(output_size=(1920, 1080)), sc)
        assert sorted(found.class_ids.tolist()) == [0, 1, 6]
        for i in range(3):
            j = int(np.flatnonzero(found.class_ids == classes[i])[0])
            # pixelization of the shape's edges: well under a map pixel
            assert np.abs(found.xy[j] - xy[i]).max() <= 0.5 / scale
            assert abs(found.scores[j] - scores[i]) < 1e-6
    leg = part_sizes(400.0)[1]
    assert np.allclose(leg, [10.0, 80.0])


def test_the_more_confident_of_two_overlapping_detections_is_on_top():
    xy = np.array([[500.0, 500.0], [500.0, 560.0]])  # a front panel over a side panel's foot
    px, sc = render_masks(xy, np.array([0.2, 0.8]), np.array([3, 4]), (1920, 1080), 400.0,
                          scale=1.0)
    assert px[560, 500, 0] == 5 and sc[560, 500] == np.float32(0.8)
    found = find_instances(px, MaskSettings(), sc)
    hidden = int(np.flatnonzero(found.class_ids == 3)[0])
    assert found.xy[hidden, 1] < 490.0  # its visible part lies above its true center


def test_no_detections_give_empty_maps():
    px, sc = render_masks(np.zeros((0, 2)), np.zeros(0), np.zeros(0, int), (640, 480), 400.0)
    assert px.shape == (120, 160, 2) and not px.any() and not sc.any()
