"""The recognizer's debug picture of a window (ROS-free part)."""

import numpy as np
import pytest
from skobj_ros.core.debug_image import split_channels, top_k, window_image


def test_window_image_shows_joint_and_object_heat_where_it_is():
    imgs = np.zeros((24, 8, 56, 56), np.float32)
    imgs[9, 3, 10, 10] = 1.0  # a wrist, top left
    imgs[17 + 1, 5, 45, 45] = 1.0  # a leg, bottom right
    img = window_image(imgs, 'both', top=[('a', 0.5), ('b', 0.3), ('c', 0.1), ('d', 0.05)],
                       frames=42)
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.shape[1] >= 256 and img.shape[1] == 512
    panel = 256
    hot = img[:panel, :panel].sum(axis=2)
    y, x = np.unravel_index(np.argmax(hot[30:, :]), hot[30:, :].shape)  # below the title
    assert abs(x - 10.5 * panel / 56) < 8 and abs(y + 30 - 10.5 * panel / 56) < 8
    obj = img[:panel, panel:].astype(int)
    background = obj[panel // 2, 5]
    diff = np.abs(obj - background).sum(axis=2)
    diff[:30] = 0
    y, x = np.unravel_index(np.argmax(diff), diff.shape)
    assert abs(x - 45.5 * panel / 56) < 8 and abs(y - 45.5 * panel / 56) < 8
    assert img[panel:].any()  # the text strip has the labels written on it


def test_modalities_and_shapes():
    sk = window_image(np.zeros((1, 17, 4, 32, 32), np.float32), 'skeleton')
    assert sk.shape[1] == 512
    with pytest.raises(ValueError):
        window_image(np.zeros((20, 4, 32, 32), np.float32), 'both')
    with pytest.raises(ValueError):
        window_image(np.zeros((4, 32, 32), np.float32), 'both')
    assert split_channels(7, 'objects') == (slice(0, 0), slice(0, 7))
    assert top_k({'a': 0.1, 'b': 0.7, 'c': 0.2}, 2) == [('b', 0.7), ('c', 0.2)]
