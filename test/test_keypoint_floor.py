"""keypoint_score_threshold: a joint scored below it is missing everywhere, range written once."""

import numpy as np
import pytest
from skobj_ros.core.params import check_value, KEYPOINT_SCORE_RANGE, KEYPOINT_SCORE_THRESHOLD
from skobj_ros.core.recognizer import RecognizerConfig
from skobj_ros.datasets.synth import generate_clip
from skobj_ros.encoding import pipeline_for
from skobj_ros.encoding.selection import DropWeakJoints
from skobj_ros.networks.checkpoint import CheckpointError, ModelMeta
from skobj_ros.training.config import TrainConfig, TrainError


@pytest.fixture(scope='module')
def clip():
    """Return a clip whose left ankle (joint 15) the estimator never saw: score 0 at (0, 0)."""
    out = generate_clip('spin leg', np.random.default_rng(4), bystander_prob=0.0)
    out['keypoint'] = np.array(out['keypoint'])
    out['keypoint_score'] = np.array(out['keypoint_score'])
    out['keypoint'][:, :, 15] = 0.0
    out['keypoint_score'][:, :, 15] = 0.0
    return out


def _with_far_weak_joint(clip, score=0.2):
    """Return the clip as an always-17 estimator publishes it: that ankle far away, scored low."""
    out = dict(clip, keypoint=np.array(clip['keypoint']),
               keypoint_score=np.array(clip['keypoint_score']))
    out['keypoint'][0, :, 15] = [10.0, 10.0]
    out['keypoint_score'][0, :, 15] = score
    return out


@pytest.mark.parametrize('model_type, extra', [
    ('pc3d', {'clip_len': 8, 'heatmap_size': (24, 24)}),
    ('cnn2d', {'c_min': 0.0, 'c_max': 1920.0, 'input_size': (32, 32)})])
def test_a_weak_far_joint_changes_nothing_above_the_floor_and_everything_below(clip, model_type,
                                                                               extra):
    meta = ModelMeta(class_names=('a', 'b'), model_type=model_type, **extra)
    far = _with_far_weak_joint(clip)
    floor = pipeline_for(meta, keypoint_score_threshold=0.3)
    np.testing.assert_array_equal(floor(dict(far))['imgs'], floor(dict(clip))['imgs'])
    none = pipeline_for(meta, keypoint_score_threshold=0.0)
    assert np.abs(none(dict(far))['imgs'] - none(dict(clip))['imgs']).max() > 1e-3


def test_the_crop_box_ignores_joints_below_the_floor(clip):
    meta = ModelMeta(class_names=('a', 'b'), clip_len=8, heatmap_size=(24, 24))
    far = _with_far_weak_joint(clip)
    assert pipeline_for(meta, keypoint_score_threshold=0.3)(dict(far))['crop_box'] == \
        pipeline_for(meta, keypoint_score_threshold=0.3)(dict(clip))['crop_box']
    box = pipeline_for(meta, keypoint_score_threshold=0.0)(dict(far))['crop_box']
    assert box[0] <= 10 and box[1] <= 10


def test_drop_weak_joints_marks_them_missing_and_writes_nothing(clip):
    far = _with_far_weak_joint(clip)
    for v in far.values():
        if isinstance(v, np.ndarray):
            v.setflags(write=False)
    out = DropWeakJoints(0.3)(far)
    assert out['keypoint_score'][0, 3, 15] == 0 and (out['keypoint'][0, 3, 15] == 0).all()
    assert (out['keypoint_score'][out['keypoint_score'] > 0] >= 0.3).all()
    assert DropWeakJoints(0.0)(far)['keypoint_score'] is far['keypoint_score']


def test_the_range_is_the_parameter_tables_everywhere():
    low, high = KEYPOINT_SCORE_RANGE
    assert check_value('keypoint_score_threshold', high + 0.5) is not None
    assert check_value('keypoint_score_threshold', KEYPOINT_SCORE_THRESHOLD) is None
    assert RecognizerConfig().keypoint_score_threshold == KEYPOINT_SCORE_THRESHOLD
    with pytest.raises(ValueError, match='keypoint_score_threshold'):
        RecognizerConfig(keypoint_score_threshold=high + 1).validate()
    with pytest.raises(CheckpointError, match='keypoint_score_threshold'):
        ModelMeta(class_names=('a',), keypoint_score_threshold=-0.1)
    with pytest.raises(TrainError, match='keypoint_score_threshold'):
        TrainConfig(keypoint_score_threshold=2.0)
    with pytest.raises(ValueError, match='keypoint_score_threshold'):
        DropWeakJoints(high + 1)


def test_a_checkpoint_from_before_the_floor_means_no_floor():
    meta = ModelMeta(class_names=('a', 'b'))
    assert meta.keypoint_score_threshold == KEYPOINT_SCORE_THRESHOLD
    old = meta.to_dict()
    del old['keypoint_score_threshold']
    old['schema'] = 3
    assert ModelMeta.from_dict(old).keypoint_score_threshold == 0.0
