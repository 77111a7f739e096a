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


def test_offline_demo_scores_each_view_and_the_fusion(small_checkpoint):
    from skobj_ros.tools.demo import offline_accuracy
    lines = []
    score = offline_accuracy(str(small_checkpoint), views=('top', 'side'), seconds=3.0,
                             stride=0.5, window=1.0, segments=2, log=lines.append)
    assert set(score) == {'top', 'side', 'fused'}
    ticks = score['fused'][1]
    assert ticks >= 4  # one fused result per tick with windows
    assert score['top'][1] == score['side'][1] == ticks  # every tick served every camera
    assert all(0 <= right <= total for right, total in score.values())
    assert any(line.startswith('accuracy fused') for line in lines)
