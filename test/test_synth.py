"""Synthetic IKEA-ASM-like data: determinism, layout, class semantics, noise, streams, CLI."""


import numpy as np
import pytest

from skobj_ros.datasets import synth
from skobj_ros.layout import IKEA_OBJECT_CLASSES, LEFT_WRIST, NUM_JOINTS, RIGHT_WRIST
from skobj_ros.tools import synth as synth_command

# IKEA ASM's 33 atomic actions (Ben-Shabat et al., WACV 2021).
IKEA_ASM_ACTIONS = {
    'NA', 'align leg screw with table thread', 'align side panel holes with front panel dowels',
    'attach drawer back panel', 'attach drawer side panel', 'attach shelf to table',
    'flip shelf', 'flip table', 'flip table top', 'insert drawer pin', 'lay down back panel',
    'lay down bottom panel', 'lay down front panel', 'lay down leg', 'lay down shelf',
    'lay down side panel', 'lay down table top', 'other', 'pick up back panel',
    'pick up bottom panel', 'pick up front panel', 'pick up leg', 'pick up pin',
    'pick up shelf', 'pick up side panel', 'pick up table top',
    'position the drawer right side up', 'push table', 'push table top', 'rotate table',
    'slide bottom of drawer', 'spin leg', 'tighten leg',
}
CLIP_KEYS = ('keypoint', 'keypoint_score', 'object_xy', 'object_score', 'object_class',
             'img_shape', 'total_frames')


def _rng(seed):
    return np.random.default_rng(seed)


def _subject(seed=0, handedness=None):
    sub = synth.make_subject(_rng(1000 + seed), f's{seed}')
    if handedness:
        sub['handedness'] = handedness
    return sub


def _assert_clip_equal(a, b):
    for k in CLIP_KEYS:
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)


def _differs(a, b, key):
    a, b = np.asarray(a[key]), np.asarray(b[key])
    return a.shape != b.shape or not np.array_equal(a, b)


def test_actions_are_ikea_asm_names_with_the_designed_groups():
    assert len(synth.ACTIONS) >= 12
    assert len(set(synth.ACTIONS)) == len(synth.ACTIONS)
    assert set(synth.ACTIONS) <= IKEA_ASM_ACTIONS
    parts = ('leg', 'shelf', 'table top', 'side panel')
    pick = {synth.ACTIONS.index(f'pick up {x}') for x in parts}
    assert pick in [set(g) for g in synth.SAME_MOTION_GROUPS]
    assert max(len(g) for g in synth.SAME_OBJECT_GROUPS) >= 3
    assert len(synth.SAME_PART_GROUP) >= 3
    assert {synth.ACTIONS.index(n) for n in ('pick up leg', 'lay down leg', 'spin leg')} <= set(
        synth.SAME_PART_GROUP)


def test_same_seed_same_arrays_other_seed_differs():
    sub = _subject()
    a = synth.generate_clip(5, _rng(3), sub, 'front')
    b = synth.generate_clip(5, _rng(3), sub, 'front')
    c = synth.generate_clip(5, _rng(4), sub, 'front')
    _assert_clip_equal(a, b)
    assert _differs(a, c, 'keypoint') and _differs(a, c, 'object_xy')
    d1 = synth.generate_dataset(6, 4, seed=2)
    d2 = synth.generate_dataset(6, 4, seed=2)
    d3 = synth.generate_dataset(6, 4, seed=3)
    for x, y in zip(d1['annotations'], d2['annotations']):
        _assert_clip_equal(x, y)
        assert x['label'] == y['label'] and x['frame_dir'] == y['frame_dir']
    assert any(_differs(x, y, 'keypoint') for x, y in zip(d1['annotations'], d3['annotations']))


@pytest.mark.parametrize('view', synth.VIEWS)
def test_clip_layout_for_every_label(view):
    h, w = synth.IMG_SHAPE
    for label in range(len(synth.ACTIONS)):
        clip = synth.generate_clip(synth.ACTIONS[label], _rng(label), view=view)
        kp, ks = clip['keypoint'], clip['keypoint_score']
        xy, sc, cl = clip['object_xy'], clip['object_score'], clip['object_class']
        m, t = kp.shape[:2]
        assert clip['label'] == label and (h, w) == clip['img_shape'] == (1080, 1920)
        assert clip['total_frames'] == t and 25 <= t <= 150 and m in (1, 2)
        assert kp.dtype == ks.dtype == xy.dtype == sc.dtype == np.float32
        assert cl.dtype == np.int64
        assert kp.shape == (m, t, NUM_JOINTS, 2) and ks.shape == (m, t, NUM_JOINTS)
        assert xy.shape[:1] == sc.shape[:1] == cl.shape[:1] == (t,) and xy.shape[2] == 2
        assert xy.shape[1] == sc.shape[1] == cl.shape[1]
        assert ((kp >= 0) & (kp[..., 0] < w)[..., None] & (kp[..., 1] < h)[..., None]).all()
        assert ((ks >= 0) & (ks <= 1)).all()
        pad = cl == -1
        np.testing.assert_array_equal(pad, sc == 0)
        assert (xy[pad] == 0).all() and ((cl >= -1) & (cl < len(IKEA_OBJECT_CLASSES))).all()
        assert (np.diff(sc, axis=1) <= 0).all(), 'detections are sorted by score per frame'
        assert sc.shape[1] == 0 or (sc > 0).sum(1).max() == sc.shape[1]


def test_annotation_pickle_round_trip(tmp_path):
    data = synth.generate_dataset(8, 5, seed=4)
    path = tmp_path / 'synth.pkl'
    synth.save_annotations(path, data)
    back = synth.load_annotations(path)
    assert back['classes'] == synth.ACTIONS
    assert back['object_classes'] == IKEA_OBJECT_CLASSES
    gen = back['generator']
    assert gen['version'] == synth.VERSION and gen['seed'] == 4
    assert gen['parameters']['n_train'] == 8 and gen['parameters']['n_test'] == 5
    dirs = [a['frame_dir'] for a in back['annotations']]
    assert len(set(dirs)) == 13
    assert back['split']['train'] + back['split']['test'] == dirs
    assert len(back['split']['train']) == 8
    for a, b in zip(data['annotations'], back['annotations']):
        _assert_clip_equal(a, b)
        assert tuple(b['original_shape']) == tuple(b['img_shape'])
        assert isinstance(b['label'], int) and b['view'] in synth.VIEWS
    bad = tmp_path / 'bad.pkl'
    synth.save_annotations(bad, {'something': 1})
    with pytest.raises(ValueError):
        synth.load_annotations(bad)


def test_train_and_test_subjects_are_disjoint():
    data = synth.generate_dataset(30, 15, seed=5, n_subjects=(6, 3))
    subj = data['generator']['subjects']
    train_ids = {s['id'] for s in subj['train']}
    test_ids = {s['id'] for s in subj['test']}
    assert len(train_ids) == 6 and len(test_ids) == 3 and not train_ids & test_ids
    train_bodies = {(s['height'], s['speed']) for s in subj['train']}
    assert not train_bodies & {(s['height'], s['speed']) for s in subj['test']}
    by_dir = {a['frame_dir']: a for a in data['annotations']}
    assert {by_dir[f]['subject'] for f in data['split']['train']} <= train_ids
    assert {by_dir[f]['subject'] for f in data['split']['test']} <= test_ids
    labels = [by_dir[f]['label'] for f in data['split']['train']]
    assert np.bincount(labels).max() - np.bincount(labels).min() <= 1, 'balanced labels'


def test_same_motion_classes_have_identical_skeletons_but_other_moved_parts():
    for group in synth.SAME_MOTION_GROUPS:
        for seed, view in zip(range(6), synth.VIEWS * 2):
            sub = _subject(seed, 'left' if seed % 2 else 'right')
            clips = [synth.generate_clip(lab, _rng(seed), sub, view, truth=True)
                     for lab in group]
            for c in clips[1:]:
                np.testing.assert_array_equal(c['keypoint'], clips[0]['keypoint'])
                np.testing.assert_array_equal(c['keypoint_score'], clips[0]['keypoint_score'])
            moving = set()
            for c in clips:
                tr = c['truth']
                step = np.linalg.norm(tr['object_track3d'][:, -1] - tr['object_track3d'][:, 0],
                                      axis=1)
                moving.add(frozenset(tr['object_track_class'][step > 0.05].tolist()))
            assert len(moving) == len(group), 'each label moves other kinds of parts'


def test_same_object_classes_have_identical_objects_but_other_bodies():
    for group in synth.SAME_OBJECT_GROUPS:
        for seed, view in zip(range(6), synth.VIEWS * 2):
            sub = _subject(seed)
            clips = [synth.generate_clip(lab, _rng(seed), sub, view) for lab in group]
            for c in clips[1:]:
                for k in ('object_xy', 'object_score', 'object_class'):
                    np.testing.assert_array_equal(c[k], clips[0][k])
                assert c['total_frames'] == clips[0]['total_frames']
            for i in range(len(clips)):
                for j in range(i):
                    assert _differs(clips[i], clips[j], 'keypoint')


def _dominant_wrist(clip, subject):
    joints = clip['truth']['joints3d'][0]
    return joints[:, RIGHT_WRIST if subject['handedness'] == 'right' else LEFT_WRIST]


def test_same_part_classes_differ_in_motion():
    names = ('pick up leg', 'lay down leg', 'spin leg', 'tighten leg',
             'align leg screw with table thread')
    assert {synth.ACTIONS.index(n) for n in names} == set(synth.SAME_PART_GROUP)
    lift, freq, speed = {}, {}, {}
    for name in names:
        lift[name], freq[name], speed[name] = [], [], []
        for i in range(30):
            sub = _subject(i % 6, 'left' if i % 4 == 0 else 'right')
            clip = synth.generate_clip(name, _rng(i), sub, synth.VIEWS[i % 3], truth=True)
            w = _dominant_wrist(clip, sub)
            lift[name].append(w[-5:, 2].mean() - w[:5, 2].mean())
            v = np.diff(w[len(w) // 3:], axis=0) * synth.FPS  # after reaching the part
            spec = np.abs(np.fft.rfft(v - v.mean(0), n=256, axis=0)).sum(1)
            freq[name].append(np.fft.rfftfreq(256, 1.0 / synth.FPS)[np.argmax(spec)])
            speed[name].append(np.linalg.norm(v, axis=1).mean())
    # same generator state, same part, different label: different skeletons
    sub = _subject(1)
    clips = [synth.generate_clip(n, _rng(7), sub, 'front') for n in names]
    assert all(_differs(a, b, 'keypoint') for i, a in enumerate(clips) for b in clips[:i])
    # picking up lifts the hands, laying down lowers them
    assert np.mean(np.array(lift['pick up leg']) > 0) > 0.9
    assert np.mean(np.array(lift['lay down leg']) < 0) > 0.9
    # tightening twists fast, spinning turns slower but wider, aligning barely moves
    assert np.median(freq['tighten leg']) > 1.5 * np.median(freq['spin leg'])
    assert np.median(speed['spin leg']) > 1.8 * np.median(
        speed['align leg screw with table thread'])


def test_views_change_the_projection():
    ratio = {}
    for view in ('front', 'side'):
        r = []
        for i in range(30):
            tr = synth.generate_clip(0, _rng(i), _subject(i), view, truth=True)['truth']
            k = tr['keypoint'][0]
            width = np.abs(k[:, 5, 0] - k[:, 6, 0])
            height = np.abs(k[:, [15, 16], 1].mean(1) - k[:, [5, 6], 1].mean(1))
            r.append(np.median(width / height))
        ratio[view] = np.median(r)
    assert ratio['front'] > 1.5 * ratio['side']
    a = synth.generate_clip(4, _rng(1), _subject(), 'top')
    b = synth.generate_clip(4, _rng(1), _subject(), 'front')
    assert _differs(a, b, 'keypoint')


def test_detector_and_pose_noise_look_like_real_models():
    fp, tp = [], []
    held_miss, static_miss, lengths, zero_joints, persons = [], [], [], 0, []
    multi = 0
    for i in range(90):
        clip = synth.generate_clip(i % len(synth.ACTIONS), _rng(500 + i), truth=True,
                                   bystander_prob=0.2)
        tr = clip['truth']
        sc = clip['object_score']
        on = sc > 0
        fp.append(sc[on & tr['is_fp']])
        tp.append(sc[on & ~tr['is_fp']])
        lengths.append(clip['total_frames'])
        persons.append(clip['keypoint'].shape[0])
        zero = clip['keypoint_score'] == 0
        zero_joints += zero.sum()
        assert (clip['keypoint'][zero] == 0).all(), 'a missing joint has coordinates 0'
        # how often each visible part is detected, held vs lying still
        seen = np.zeros(tr['held'].shape, bool)
        t_idx, k_idx = np.nonzero(on & ~tr['is_fp'])
        seen[tr['instance'][t_idx, k_idx], t_idx] = True
        held_miss += list(~seen[tr['held']])
        static_miss += list(~seen[~tr['held']])
        counts = np.stack([(clip['object_class'] == c).sum(1) for c in range(7)])
        multi += (counts >= 2).any()
    fp, tp = np.concatenate(fp), np.concatenate(tp)
    assert len(fp) > 50 and fp.min() >= 0.1 and fp.max() <= 0.5
    assert tp.max() < 1.0 and tp.std() > 0.05 and (tp < 0.9).mean() > 0.1
    assert np.mean(held_miss) > 2 * np.mean(static_miss) > 0
    assert zero_joints > 0
    assert min(lengths) >= 25 and max(lengths) <= 150
    assert min(lengths) < 45 and max(lengths) > 110, 'clip lengths spread over 1-6 s'
    assert 1 in persons and 2 in persons and np.mean(np.array(persons) == 1) > 0.6
    assert multi > 20, 'several instances of one class are common'


def test_stream_is_continuous_and_labelled_per_frame():
    names = ['pick up leg', 'align leg screw with table thread', 'spin leg', 'tighten leg',
             'pick up shelf', 'NA', 'attach shelf to table', 'push table']
    s = synth.generate_stream(names, seed=3, view='front', truth=True)
    t = s['total_frames']
    assert s['keypoint'].shape[:2] == (1, t) and s['object_xy'].shape[0] == t
    assert s['label'].dtype == np.int64 and s['label'].shape == (t,)
    np.testing.assert_allclose(np.diff(s['stamp']), 1.0 / s['fps'])
    starts = [a for a, _, _ in s['segments']]
    assert starts[0] == 0 and s['segments'][-1][1] == t
    for (a, b, lab), name in zip(s['segments'], names):
        assert lab == synth.ACTIONS.index(name) and (s['label'][a:b] == lab).all()
        assert all(x[1] == y[0] for x, y in zip(s['segments'], s['segments'][1:]))
    j = s['truth']['joints3d'][0]
    step = np.linalg.norm(np.diff(j, axis=0), axis=-1).max(1)
    assert step.max() < 0.3, 'no joint teleports (m per frame)'
    assert step[np.array(starts[1:]) - 1].max() < 0.15, 'segment boundaries are smooth'
    tracks = s['truth']['object_track']
    assert np.linalg.norm(np.diff(tracks, axis=1), axis=-1).max() < 150
    # the shelf picked up rides with the hands through NA, then is attached and stays put
    track3d = s['truth']['object_track3d']
    shelf = int(np.nonzero(s['truth']['object_track_class'] == synth.SHELF)[0][0])
    a, b, _ = s['segments'][5]
    rel = track3d[shelf, a:b] - j[a:b, [LEFT_WRIST, RIGHT_WRIST]].mean(1)
    np.testing.assert_allclose(rel, np.repeat(rel[:1], b - a, 0), atol=1e-9)
    a, b, _ = s['segments'][6]
    assert np.linalg.norm(track3d[shelf, b - 1] - track3d[shelf, a]) > 0.05
    a, b, _ = s['segments'][7]
    # pushing the table drags the attached shelf along
    assert np.linalg.norm(track3d[shelf, b - 1] - track3d[shelf, a]) > 0.1


def test_default_stream_program_and_parts_stay_put():
    s = synth.generate_stream(n_segments=5, seed=1, truth=True)
    assert len(s['segments']) == 5 and s['classes'] == synth.ACTIONS
    s = synth.generate_stream(['pick up leg', 'lay down leg', 'NA', 'NA'], seed=2,
                              view='side', truth=True)
    tracks = s['truth']['object_track3d']
    (_, b0, _), (a1, b1, _), (a2, _, _), (_, b3, _) = s['segments']
    np.testing.assert_array_equal(tracks[:, b0 - 1], tracks[:, a1])
    moved = np.linalg.norm(tracks[:, b1 - 1] - tracks[:, a1], axis=1)
    assert (moved > 0.1).sum() == 1, 'lay down moves the one leg in hand'
    assert not s['truth']['held'][:, a2:].any()
    # standing by leaves every part exactly where the last action put it
    np.testing.assert_array_equal(tracks[:, a2:b3], np.repeat(tracks[:, b1 - 1:b1], b3 - a2, 1))


def test_cli_writes_a_loadable_file_and_prints_counts(tmp_path, capsys):
    out = tmp_path / 'd' / 'synth.pkl'
    assert synth_command.main(['--out', str(out), '--train', '15', '--test', '15',
                               '--seed', '1']) == 0
    data = synth.load_annotations(out)
    assert len(data['split']['train']) == len(data['split']['test']) == 15
    text = capsys.readouterr().out
    assert 'pick up leg' in text and 'total' in text and str(out) in text
    with pytest.raises(SystemExit) as e:
        synth_command.main(['--help'])
    assert e.value.code == 0


def test_the_wide_randomization_widens_and_demo_is_the_default():
    from skobj_ros.datasets.synth.common import randomization
    wide = synth.generate_dataset(45, 0, seed=3, randomize='wide')
    views = {a['view'] for a in wide['annotations']}
    assert 'around' in views and views <= {'top', 'front', 'side', 'around'}
    assert max(a['keypoint'].shape[0] for a in wide['annotations']) >= 2  # others in view
    assert wide['generator']['parameters']['randomization'] == 'wide'
    low = [((a['keypoint_score'] > 0) & (a['keypoint_score'] <= 0.3)).mean()
           for a in wide['annotations']]
    assert max(low) > 0.05  # some persons come from an always-17 estimator
    speeds = [s['speed'] for s in wide['generator']['subjects']['train']]
    assert min(speeds) >= randomization('wide').speed[0]
    demo = synth.generate_dataset(6, 0, seed=3)
    again = synth.generate_dataset(6, 0, seed=3, randomize='demo')
    for a, b in zip(demo['annotations'], again['annotations']):
        np.testing.assert_array_equal(a['keypoint'], b['keypoint'])
    with pytest.raises(ValueError, match='randomization'):
        synth.generate_dataset(1, 0, randomize='huge')
