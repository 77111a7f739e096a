"""The synthetic stream filmed by several cameras: one scene, one body, different projections."""

import numpy as np
from skobj_ros.datasets.synth import generate_stream, VIEWS


def test_views_film_the_same_scene_and_leave_the_main_stream_alone():
    plain = generate_stream(n_segments=3, seed=7)
    multi = generate_stream(n_segments=3, seed=7, views=VIEWS)
    np.testing.assert_array_equal(plain['keypoint'], multi['keypoint'])
    np.testing.assert_array_equal(plain['label'], multi['label'])
    assert sorted(multi['views']) == sorted(VIEWS)
    frames = multi['keypoint'].shape[1]
    for name, view in multi['views'].items():
        assert view['keypoint'].shape == multi['keypoint'].shape
        assert view['object_xy'].shape[0] == frames
        h, w = view['img_shape']
        seen = view['keypoint_score'] > 0
        inside = ((view['keypoint'][..., 0] >= 0) & (view['keypoint'][..., 0] < w)
                  & (view['keypoint'][..., 1] >= 0) & (view['keypoint'][..., 1] < h))
        assert inside[seen].mean() > 0.9, name
    top, front = multi['views']['top'], multi['views']['front']
    assert np.abs(top['keypoint'] - front['keypoint']).mean() > 20.0  # other camera poses
