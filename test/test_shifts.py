"""Camera-pipeline shifts: each one does what its help line says, ``perturb`` keeps the truth."""

import numpy as np
import pytest
from skobj_ros.__main__ import main as cli
from skobj_ros.bags.bagio import open_bag
from skobj_ros.bags.demo_bag import demo_stream, write_stream_bag
from skobj_ros.bags.perturb import read_stream
from skobj_ros.encoding.shifts import (body_sizes, help_lines, parse_shift, RandomShifts, seen,
                                       SHIFTS)


@pytest.fixture(scope='module')
def stream():
    s, n = demo_stream(12.0, seed=21, view='front', speed=1.0)
    return {k: (v[:, :n] if k in ('keypoint', 'keypoint_score') else v[:n])
            for k, v in s.items() if k in ('keypoint', 'keypoint_score', 'object_xy',
                                           'object_score', 'object_class', 'label')} | {
        'img_shape': tuple(s['img_shape']), 'total_frames': n, 'stamp': s['stamp'][:n],
        'classes': s['classes']}


@pytest.fixture(scope='module')
def bag(stream, tmp_path_factory):
    path = tmp_path_factory.mktemp('shifts') / 'clean.mcap'
    write_stream_bag(path, stream, stream['total_frames'], 25.0)
    return path


def _frozen(clip):
    """Make every array of ``clip`` read-only, so a shift that writes into one fails."""
    for v in clip.values():
        if isinstance(v, np.ndarray):
            v.setflags(write=False)
    return clip


def test_every_shift_has_one_help_line_and_parses_its_default():
    lines = help_lines()
    assert len(lines) == len(SHIFTS) >= 13
    for name, line in zip(SHIFTS, lines):
        assert line.startswith(name + '[:') and '\n' not in line and 'default' in line
        assert parse_shift(name).spec == parse_shift(parse_shift(name).spec).spec


@pytest.mark.parametrize('spec, words', [
    ('noise:-1', ['noise:-1', 'in [0']), ('fps:0', ['fps:0', '(0']),
    ('bystander:1.5', ['integer']),
    ('resolution:12', ['WxH']), ('wobble', ['wobble', 'one of']), ('noise:abc', ['number'])])
def test_bad_shift_values_are_one_line(spec, words):
    with pytest.raises(ValueError) as err:
        parse_shift(spec)
    assert all(w in str(err.value) for w in words) and '\n' not in str(err.value)


@pytest.mark.parametrize('name', list(SHIFTS))
def test_no_shift_writes_into_its_input(stream, name):
    clip = _frozen({k: np.array(v) if isinstance(v, np.ndarray) else v
                    for k, v in stream.items()})
    out = parse_shift(name)(clip, np.random.default_rng(0))
    assert out is not clip
    assert out['keypoint'].shape[1:] == (out['total_frames'], 17, 2)
    assert out['object_score'].shape == out['object_class'].shape


def test_pose_shifts_move_by_the_stated_fraction_of_body_size(stream):
    size = body_sizes(stream['keypoint'], stream['keypoint_score'])[0]
    ok = stream['keypoint_score'][0] > 0
    for name, value in (('noise', 0.02), ('drift', 0.04)):
        out = parse_shift(f'{name}:{value}')(stream, np.random.default_rng(1))
        moved = np.linalg.norm(out['keypoint'][0] - stream['keypoint'][0], axis=-1)[ok]
        rms = np.sqrt((moved ** 2).mean() / 2)  # per axis
        assert rms == pytest.approx(value * size, rel=0.25), name


def test_always_17_publishes_every_joint_of_a_seen_person_low(stream):
    out = parse_shift('low-joints:0.1')(stream, np.random.default_rng(2))
    person = seen(stream['keypoint_score'])[0]
    assert (out['keypoint_score'][0][person] > 0).all()
    changed = out['keypoint_score'][0] != stream['keypoint_score'][0]
    assert changed.mean() > 0.08
    assert out['keypoint_score'][0][changed].max() <= 0.3


def test_persons_are_added_beside_the_worker_with_new_ids(stream):
    rng = np.random.default_rng(3)
    two = parse_shift('bystander:2')(stream, rng)
    assert list(two['person_id']) == [0, 1, 2] and seen(two['keypoint_score'])[1:].all()
    walk = parse_shift('passer-by:4')(stream, rng)
    assert len(walk['person_id']) >= 3  # a pass every 4 s over 12 s
    assert not seen(walk['keypoint_score'])[1:].all()  # each pass comes and goes
    co = parse_shift('co-worker:1')(stream, rng)
    assert co['keypoint'].shape[0] == 2 and co['object_xy'].shape[1] > stream['object_xy'].shape[1]


def test_id_switches_split_a_track_without_losing_a_frame(stream):
    out = parse_shift('id-switch:20')(stream, np.random.default_rng(4))
    assert len(out['person_id']) > 1
    present = seen(out['keypoint_score'])
    assert (present.sum(axis=0) == seen(stream['keypoint_score'])[0]).all()  # one id a frame
    np.testing.assert_array_equal(out['keypoint'].sum(axis=0), stream['keypoint'][0])


def test_frame_rate_drops_frames_on_its_grid(stream):
    out = parse_shift('fps:10')(stream, np.random.default_rng(0))
    assert out['total_frames'] == pytest.approx(stream['total_frames'] * 10 / 25, abs=1)
    assert np.diff(out['stamp']).min() >= 0.08 - 1e-9


def test_random_shifts_off_is_the_identity_and_on_is_seeded(stream):
    assert RandomShifts(0.0, rng=1)(stream) is stream
    a = RandomShifts(0.5, rng=7)(dict(stream))
    b = RandomShifts(0.5, rng=7)(dict(stream))
    np.testing.assert_array_equal(a['keypoint'], b['keypoint'])
    with pytest.raises(ValueError, match='shift'):
        RandomShifts(0.2, names=['nope'])


def test_perturb_keeps_the_truth_and_writes_the_shifted_clouds(bag, tmp_path, capsys):
    out = tmp_path / 'moved.mcap'
    assert cli(['perturb', str(bag), '--shift', 'bystander', '--shift', 'late-objects:0.5',
                '--shift', 'resolution:1280x720', '--out', str(out), '--seed', '3']) == 0
    text = capsys.readouterr().out
    assert 'image_width:=1280' in text
    with open_bag(bag) as a, open_bag(out) as b:
        truth = [(m.log_ns, msg.data) for m, msg in a.decoded(['/ground_truth'])]
        assert truth == [(m.log_ns, msg.data) for m, msg in b.decoded(['/ground_truth'])]
        objects_a = [m.log_ns for m in a.messages(['/objects'])]
        objects_b = [m.log_ns for m in b.messages(['/objects'])]
        assert np.all(np.array(objects_b) - objects_a == 500_000_000)
        clip, rejected = read_stream(b, b.pick_roles(), (1280, 720))
    assert rejected == 0 and len(clip['person_id']) == 2
    assert clip['keypoint'][..., 0].max() < 1280 and clip['keypoint'][..., 1].max() < 720


def test_perturb_refuses_bad_input_with_one_line_and_writes_nothing(bag, tmp_path, capsys):
    out = tmp_path / 'x.mcap'
    for args in (['--shift', 'noise:2'], ['--shift', 'nope'], ['--shift', 'fps:-3']):
        assert cli(['perturb', str(bag), *args, '--out', str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith('perturb:') and err.count('\n') == 1
        assert not out.exists()
    assert cli(['perturb', str(bag), '--shift', 'noise', '--out', str(bag)]) == 2
    assert 'exists' in capsys.readouterr().err


def test_a_bag_without_objects_takes_every_shift(stream, tmp_path):
    bag = tmp_path / 'skeletons_only.mcap'
    write_stream_bag(bag, stream, 100, 25.0, objects=False)
    out = tmp_path / 'moved.mcap'
    specs = ['co-worker:1', 'false-objects', 'late-objects', 'fps:10', 'id-switch:30',
             'miss-objects']
    assert cli(['perturb', str(bag), *[a for s in specs for a in ('--shift', s)],
                '--out', str(out)]) == 0
    with open_bag(out) as b:
        assert set(b.topics) == {'/skeletons', '/ground_truth'}
        assert b.topics['/skeletons'].count == 40


@pytest.mark.parametrize('name', list(SHIFTS))
@pytest.mark.parametrize('joints_seen', [0, 1])
def test_a_worker_seen_as_one_joint_or_none_never_breaks_a_shift(stream, name, joints_seen):
    """A clip whose person has at most one joint per frame (a far or cut-off worker) is valid."""
    clip = dict(stream, keypoint_score=np.zeros_like(stream['keypoint_score']))
    clip['keypoint_score'][:, :, :joints_seen] = 0.9
    out = parse_shift(name)(clip, np.random.default_rng(0))
    assert out['keypoint'].shape[-1] == 2 and np.isfinite(out['keypoint']).all()
    if name in ('bystander', 'passer-by'):  # nobody to copy: nobody is added
        assert out['keypoint'].shape[0] == clip['keypoint'].shape[0]
