"""IKEA ASM importer on small hand-made trees in the release's layout."""

import json
import pickle

import numpy as np
import pytest

from skobj_ros.datasets import ikea_asm_release as rel
from skobj_ros.datasets.verbs import IKEA_ASM_ACTIONS, verb_classes, verb_of, VERBS
from skobj_ros.layout import IKEA_OBJECT_CLASSES
from skobj_ros.tools import import_ikea_asm

N_FRAMES = 40
TRAIN = ('Lack_TV_Bench/0001_white_floor', 'Kallax_Shelf_Drawer/0002_oak_table')
TEST = ('Lack_TV_Bench/0003_black_floor',)
UNLISTED = 'Lack_Side_Table/0004_not_in_a_split'
# Back-to-back segments (inclusive ends), NA gaps written as NA segments, a one-frame gap (19).
SEGMENTS = [('NA', 0, 4), ('pick up leg', 5, 11), ('spin leg', 12, 18),
            ('tighten leg', 20, 27), ('NA', 28, 31), ('other', 32, 35), ('flip table', 36, 39)]
EMPTY_FRAME = 7          # no detection: one all-zero person
ALL_SMALL_FRAME = 13     # two small boxes only: the loader keeps the last one listed
NO_OBJECT_FRAME = 9      # an image without annotations
VIEW_SHIFT = {'dev1': 100.0, 'dev2': -60.0, 'dev3': 0.0}
SCAN_SHIFT = {s: 7.0 * i for i, s in enumerate(TRAIN + TEST + (UNLISTED,))}

# An irregular polygon (a comb-like L): its area centroid is far from its vertex mean.
L_SHAPE = [(0, 0), (200, 0), (200, 30), (40, 30), (40, 140), (30, 140), (30, 35), (20, 35),
           (20, 140), (0, 140)]


def polygon_centroid(points):
    """Return the area centroid of a simple polygon (shoelace), independent of OpenCV."""
    p = np.asarray(points, np.float64)
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6 * area)


def person_main(scan, view, f):
    """Return the worker: a large box right of the centre, keypoints moving with the frame."""
    base = np.stack([850 + 10 * np.arange(17), 350 + 25 * np.arange(17)], 1).astype(float)
    xy = base + [VIEW_SHIFT[view] + SCAN_SHIFT[scan] + 2.5 * f, 0.5 * f]
    raw = np.linspace(-3.0, 6.0, 17) + 0.01 * f
    return xy, raw, [800.0, 300.0, 1100.0, 900.0]


def person_child(f):
    """Return a child: a small box nearer the image centre than the worker (not kept)."""
    xy = np.stack([950 + np.arange(17), 530 + np.arange(17)], 1) + [0.1 * f, 0.0]
    return xy, np.full(17, 9.0), [940.0, 520.0, 1000.0, 560.0]


def person_far(f):
    """Return a bystander: a large box far from the centre, listed first."""
    xy = np.stack([100 + np.arange(17), 300 + np.arange(17)], 1) + [0.2 * f, 0.0]
    return xy, np.full(17, 2.0), [0.0, 0.0, 400.0, 800.0]


def people_of(scan, view, f):
    """Return the people listed in one frame's pose file, in file order."""
    if f == EMPTY_FRAME:
        return 'empty'
    if f == ALL_SMALL_FRAME:
        return [person_child(f), person_child(f + 100)]
    return [person_far(f), person_main(scan, view, f), person_child(f)]


def write_pose(path, people):
    if people == 'empty':
        listed = [{'person_id': [-1], 'pose_keypoints_2d': [0.0] * 51,
                   'keypoint_visibility': [0.0] * 17, 'boxes': [0.0] * 4, 'score': 0.0}]
    else:
        listed = [{'person_id': [-1],
                   'pose_keypoints_2d': np.c_[xy, raw].reshape(-1).tolist(),
                   'keypoint_visibility': [1.0] * 17, 'boxes': box, 'score': 0.99}
                  for xy, raw, box in people]
    path.write_text(json.dumps({'format': 'ikea', 'people': listed}))


def objects_of(scan, f, view='dev3'):
    """Return the annotations of one frame: (category_id, polygons, score)."""
    if f == NO_OBJECT_FRAME:
        return []
    dx = SCAN_SHIFT[scan] + 3.0 * f + VIEW_SHIFT[view]
    top = [[c for x, y in L_SHAPE for c in (x + 600 + dx, y + 400.0)]]
    leg = [[1200 + dx, 500, 1230 + dx, 500, 1230 + dx, 600, 1200 + dx, 600],
           [1300 + dx, 500, 1330 + dx, 500, 1330 + dx, 520, 1300 + dx, 520]]
    return [(1, top, 0.6), (2, leg, 0.9)]


def write_coco(path, scan, view, scores):
    images, anns = [], []
    for f in range(N_FRAMES):
        images.append({'id': f + 1, 'file_name': f'{scan}/{view}/images/{f:06d}.jpg',
                       'height': 1080, 'width': 1920})
        for cid, polys, score in objects_of(scan, f, view):
            ann = {'id': len(anns) + 1, 'image_id': f + 1, 'category_id': cid,
                   'segmentation': polys, 'bbox': [0, 0, 1, 1], 'area': 1}
            if scores:
                ann['score'] = score
            anns.append(ann)
    cats = [{'id': i + 1, 'name': n} for i, n in enumerate(IKEA_OBJECT_CLASSES)]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({'images': images, 'annotations': anns, 'categories': cats}))


def make_release(root):
    """Write a small release: 3 listed scans + 1 unlisted, 3 views, poses, segments, masks."""
    index = root / 'indexing_files'
    index.mkdir(parents=True)
    (index / 'atomic_action_list.txt').write_text('\n'.join(reversed(IKEA_ASM_ACTIONS)) + '\n')
    (index / 'action_object_relation_list.txt').write_text('0 0\n' * len(IKEA_ASM_ACTIONS))
    (index / 'train_cross_env.txt').write_text('\n'.join(TRAIN) + '\n')
    (index / 'test_cross_env.txt').write_text('\n'.join(TEST) + '\n')
    database = {}
    for scan in TRAIN + TEST + (UNLISTED,):
        subset = 'testing' if scan in TEST else 'training'
        database[scan] = {'subset': subset, 'annotation': [
            {'label': lab, 'segment': [a, b]} for lab, a, b in SEGMENTS]}
        for view in rel.VIEWS:
            folder = root / scan / view / 'predictions' / 'pose2d' / 'keypoint_rcnn'
            folder.mkdir(parents=True)
            for f in range(N_FRAMES):
                write_pose(folder / f'scan_video_{f:012d}_keypoints.json',
                           people_of(scan, view, f))
        split = 'test' if scan in TEST else 'train'
        write_coco(root / 'Final_Annotations_Segmentation_Tracking' / split / scan / 'dev3' /
                   'all_gt_coco_format.json', scan, 'dev3', scores=False)
        for view in rel.VIEWS:
            write_coco(root / 'preds' / scan.split('/')[1] / f'{view}.json', scan, view, True)
    (root / 'gt_segments.json').write_text(json.dumps({'version': 'VERSION 1.3',
                                                       'database': database}))
    return root


@pytest.fixture(scope='module')
def release(tmp_path_factory):
    return make_release(tmp_path_factory.mktemp('ikea') / 'release')


def run(root, out, *extra):
    return import_ikea_asm.main([str(root), '--out', str(out), '--quiet', *extra])


@pytest.fixture(scope='module')
def default_import(release, tmp_path_factory):
    out = tmp_path_factory.mktemp('out') / 'ikea.pkl'
    assert run(release, out) == 0
    with open(out, 'rb') as f:
        return pickle.load(f)


def clip_of(data, scan, view, start):
    found = [a for a in data['annotations']
             if a['scan'] == scan and a['view'] == view and a['segment'][0] == start]
    assert len(found) == 1
    return found[0]


# --------------------------------------------------------------------------- classes, clips

def test_classes_are_the_sorted_action_list_with_na_first(default_import):
    classes = default_import['classes']
    assert len(classes) == 33 and classes[0] == 'NA'
    assert list(classes[1:]) == sorted(IKEA_ASM_ACTIONS)
    assert default_import['object_classes'] == IKEA_OBJECT_CLASSES


def test_one_clip_per_segment_and_view_with_inclusive_ends(default_import, capsys):
    data = default_import
    assert len(data['annotations']) == len(TRAIN + TEST) * 3 * len(SEGMENTS)
    for scan in TRAIN + TEST:
        for view in rel.VIEWS:
            for name, start, end in SEGMENTS:
                clip = clip_of(data, scan, view, start)
                assert clip['segment'] == [start, end]
                assert clip['total_frames'] == end - start + 1
                assert clip['keypoint'].shape == (1, end - start + 1, 17, 2)
                assert clip['keypoint_score'].shape == (1, end - start + 1, 17)
                assert clip['keypoint'].dtype == np.float32
                assert data['classes'][clip['label']] == name and clip['action'] == name
                assert clip['frame_dir'] == f'{scan}/{view}/{start:06d}-{end:06d}'
                assert clip['img_shape'] == (1080, 1920)


def test_split_membership_follows_the_cross_env_files(default_import):
    data = default_import
    by_dir = {a['frame_dir']: a for a in data['annotations']}
    assert {by_dir[d]['scan'] for d in data['split']['train']} == set(TRAIN)
    assert {by_dir[d]['scan'] for d in data['split']['test']} == set(TEST)
    assert not any(a['scan'] == UNLISTED for a in data['annotations'])
    assert sorted(data['split']['train'] + data['split']['test']) == sorted(by_dir)


def test_report_counts_skipped_scans_and_notes(release, tmp_path, capsys):
    assert run(release, tmp_path / 'a.pkl') == 0
    text = capsys.readouterr().out
    assert 'skipped: scans in the segments file but in no split file: 1' in text
    per_scan_view = len(TRAIN + TEST) * 3
    assert f'frames without a detected person: {per_scan_view}' in text


# --------------------------------------------------------------------------- poses

def logistic(x):
    return 1.0 / (1.0 + np.exp(-np.asarray(x, np.float64)))


def test_keypoints_equal_the_json_values_of_the_active_person(default_import):
    scan, view = TRAIN[1], 'dev2'
    clip = clip_of(default_import, scan, view, 12)  # frames 12..18, 13 is all-small
    for t, f in enumerate(range(12, 19)):
        if f == ALL_SMALL_FRAME:
            continue
        xy, raw, _ = person_main(scan, view, f)
        np.testing.assert_allclose(clip['keypoint'][0, t], xy, atol=1e-3)
        np.testing.assert_allclose(clip['keypoint_score'][0, t], logistic(raw), atol=1e-6)
    assert clip['keypoint_score'].min() >= 0 and clip['keypoint_score'].max() <= 1


def test_person_rule_fallback_and_empty_frame(default_import):
    scan, view = TRAIN[0], 'dev3'
    clip = clip_of(default_import, scan, view, 12)
    t = ALL_SMALL_FRAME - 12
    xy, raw, _ = person_child(ALL_SMALL_FRAME + 100)  # the last person listed
    np.testing.assert_allclose(clip['keypoint'][0, t], xy, atol=1e-3)
    empty = clip_of(default_import, scan, view, 5)
    t = EMPTY_FRAME - 5
    assert not empty['keypoint'][0, t].any() and not empty['keypoint_score'][0, t].any()


def test_active_person_rule_directly():
    center = (960.0, 540.0)
    people = [person_far(0), person_main(TRAIN[0], 'dev3', 0), person_child(0)]
    kp = np.array([p[0] for p in people])
    boxes = np.array([p[2] for p in people])
    assert rel.active_person(kp, boxes, center) == 1
    # Without boxes (OpenPose), the box is the extent of the nonzero joints.
    assert rel.active_person(kp, np.full((3, 4), np.nan), center) == 1
    assert rel.active_person(kp[2:], boxes[2:], center) == 0  # one person: kept as is
    assert rel.active_person(kp[:0], boxes[:0], center) is None


def test_score_maps_are_monotonic_into_unit_interval():
    raw = np.array([-50.0, -3.0, 0.0, 0.5, 4.0, 80.0])
    for how in rel.SCORE_MAPS:
        out = rel.map_scores(raw, how)
        assert (np.diff(out) >= 0).all() and out.min() >= 0 and out.max() <= 1
    assert rel.map_scores([0.0])[0] == pytest.approx(0.5)


# --------------------------------------------------------------------------- objects

def test_object_centers_are_mask_centers_of_mass(default_import):
    scan = TEST[0]
    clip = clip_of(default_import, scan, 'dev3', 5)  # frames 5..11, frame 9 without objects
    for t, f in enumerate(range(5, 12)):
        n = int((clip['object_score'][t] > 0).sum())
        if f == NO_OBJECT_FRAME:
            assert n == 0 and (clip['object_class'][t] == -1).all()
            continue
        assert n == 2 and (clip['object_score'][t, :2] == 1.0).all()
        anns = {cid: polys for cid, polys, _ in objects_of(scan, f)}
        top = np.asarray(anns[1][0]).reshape(-1, 2)
        got = dict(zip(clip['object_class'][t, :2].tolist(), clip['object_xy'][t, :2]))
        assert np.abs(got[0] - polygon_centroid(top)).max() < 0.5
        assert np.abs(top.mean(0) - polygon_centroid(top)).max() > 10  # not the vertex mean
        box_mid = (top.min(0) + top.max(0)) / 2
        assert np.abs(box_mid - polygon_centroid(top)).max() > 10      # nor the box centre
        # Two polygons of one leg: the area-weighted union, not either part.
        parts = [np.asarray(p).reshape(-1, 2) for p in anns[2]]
        areas = np.array([30 * 100, 30 * 20], float)
        want = (np.array([polygon_centroid(p) for p in parts]) * areas[:, None]).sum(0)
        want /= areas.sum()
        assert np.abs(got[1] - want).max() < 0.5


def test_polygon_center_clips_to_the_image_and_rejects_degenerate():
    assert rel.polygon_center([[0, 0, 1]]) is None
    assert rel.polygon_center([[-500, -500, -400, -500, -400, -400]]) is None
    cx, cy = rel.polygon_center([[-100, 0, 100, 0, 100, 50, -100, 50]])
    assert cx == pytest.approx(50, abs=0.6) and cy == pytest.approx(25, abs=0.6)


def test_view_option_own_gives_objects_only_to_the_top_view(default_import):
    for clip in default_import['annotations']:
        assert {'object_xy', 'object_score', 'object_class'} <= set(clip)
        has = clip['object_score'].shape[1] > 0
        assert has == (clip['view'] == 'dev3')


def test_view_option_top_imports_only_top_view_clips(release, tmp_path):
    assert run(release, tmp_path / 'top.pkl', '--object-views', 'top') == 0
    data = pickle.loads((tmp_path / 'top.pkl').read_bytes())
    assert {a['view'] for a in data['annotations']} == {'dev3'}
    assert len(data['annotations']) == len(TRAIN + TEST) * len(SEGMENTS)


def test_view_option_copy_top_copies_the_top_view_objects(release, tmp_path, default_import):
    assert run(release, tmp_path / 'copy.pkl', '--object-views', 'copy-top') == 0
    data = pickle.loads((tmp_path / 'copy.pkl').read_bytes())
    assert len(data['annotations']) == len(default_import['annotations'])
    for view in ('dev1', 'dev2'):
        side = clip_of(data, TRAIN[0], view, 20)
        top = clip_of(data, TRAIN[0], 'dev3', 20)
        for key in ('object_xy', 'object_score', 'object_class'):
            np.testing.assert_array_equal(side[key], top[key])
        assert not np.array_equal(side['keypoint'], top['keypoint'])


def test_objects_none_leaves_the_object_fields_out(release, tmp_path):
    assert run(release, tmp_path / 'none.pkl', '--object-source', 'none', '--views', 'dev1') == 0
    data = pickle.loads((tmp_path / 'none.pkl').read_bytes())
    assert {a['view'] for a in data['annotations']} == {'dev1'}
    assert not any('object_xy' in a for a in data['annotations'])


def test_predicted_masks_per_view_through_the_same_path(release, tmp_path):
    pattern = str(release / 'preds' / '{scan}' / '{view}.json')
    assert run(release, tmp_path / 'pred.pkl', '--object-source', pattern) == 0
    data = pickle.loads((tmp_path / 'pred.pkl').read_bytes())
    scan = TRAIN[1]
    for view in rel.VIEWS:
        clip = clip_of(data, scan, view, 36)
        t = 0  # frame 36
        assert clip['object_score'][t].tolist() == pytest.approx([0.9, 0.6])  # sorted by score
        assert clip['object_class'][t].tolist() == [1, 0]
        top = np.asarray(objects_of(scan, 36, view)[0][1][0]).reshape(-1, 2)
        assert np.abs(clip['object_xy'][t, 1] - polygon_centroid(top)).max() < 0.5
    # Without {view} the pattern is the top view's file: own gives the other views none.
    top_only = str(release / 'preds' / '{scan}' / 'dev3.json')
    assert run(release, tmp_path / 'pred_top.pkl', '--object-source', top_only) == 0
    data = pickle.loads((tmp_path / 'pred_top.pkl').read_bytes())
    assert clip_of(data, scan, 'dev1', 36)['object_score'].shape[1] == 0
    assert clip_of(data, scan, 'dev3', 36)['object_score'].shape[1] == 2


# --------------------------------------------------------------------------- labels

def test_verbs_cover_every_release_and_synthetic_class_exactly():
    from skobj_ros.datasets.synth import ACTIONS
    classes = ('NA',) + IKEA_ASM_ACTIONS
    names, mapping = verb_classes(classes, keep_na=False)
    assert names == VERBS and len(VERBS) == 12
    kept = {names[m] for m in mapping if m >= 0}
    assert kept == set(VERBS)  # every verb is used by some class
    assert [c for c, m in zip(classes, mapping) if m < 0] == ['NA', 'other']
    assert verb_of('lay down leg') == 'lay down' and verb_of('pick up pin') == 'pick up'
    assert verb_of('position the drawer right side up') == 'position'
    for name in ACTIONS:
        assert verb_of(name) in VERBS or name == 'NA'
    with pytest.raises(ValueError, match='none of the verbs'):
        verb_of('juggle leg')


def test_labels_verbs_and_drop_na(release, tmp_path, capsys):
    assert run(release, tmp_path / 'v.pkl', '--labels', 'verbs') == 0
    data = pickle.loads((tmp_path / 'v.pkl').read_bytes())
    assert data['classes'] == ('NA',) + VERBS
    clip = clip_of(data, TRAIN[0], 'dev3', 5)
    assert data['classes'][clip['label']] == 'pick up' and clip['action'] == 'pick up leg'
    assert not any(a['action'] == 'other' for a in data['annotations'])
    assert "'other' clips: no verb" in capsys.readouterr().out
    assert run(release, tmp_path / 'v12.pkl', '--labels', 'verbs', '--drop-na') == 0
    data = pickle.loads((tmp_path / 'v12.pkl').read_bytes())
    assert data['classes'] == VERBS
    assert {data['classes'][a['label']] for a in data['annotations']} == {
        'pick up', 'spin', 'tighten', 'flip'}
    assert run(release, tmp_path / 'a.pkl', '--drop-na') == 0
    data = pickle.loads((tmp_path / 'a.pkl').read_bytes())
    assert len(data['classes']) == 32 and 'NA' not in data['classes']
    assert all(a['action'] != 'NA' for a in data['annotations'])
    assert all(data['classes'][a['label']] == a['action'] for a in data['annotations'])


def test_exclusive_segment_end_option(release, tmp_path):
    assert run(release, tmp_path / 'x.pkl', '--segment-end', 'exclusive', '--views', 'dev3',
               '--object-source', 'none') == 0
    data = pickle.loads((tmp_path / 'x.pkl').read_bytes())
    assert clip_of(data, TRAIN[0], 'dev3', 5)['segment'] == [5, 10]


# --------------------------------------------------------------------------- bad input

def _drop(path):
    if path.is_dir():
        import shutil
        shutil.rmtree(path)
    else:
        path.unlink()


def _edit_segments(root, fn):
    path = root / 'gt_segments.json'
    data = json.loads(path.read_text())
    fn(data['database'])
    path.write_text(json.dumps(data))


BAD_INPUTS = {
    'no root': (lambda r: _drop(r), 'missing folder'),
    'no indexing_files': (lambda r: _drop(r / 'indexing_files'), 'missing folder'),
    'no action list': (lambda r: _drop(r / 'indexing_files' / 'atomic_action_list.txt'),
                       'missing file'),
    'no split file': (lambda r: _drop(r / 'indexing_files' / 'test_cross_env.txt'),
                      'missing file'),
    'no segments': (lambda r: _drop(r / 'gt_segments.json'), 'missing file'),
    'malformed segments': (lambda r: (r / 'gt_segments.json').write_text('{"database": {'),
                           'malformed json'),
    'unknown label': (lambda r: _edit_segments(r, lambda d: d[TRAIN[0]]['annotation'].append(
        {'label': 'juggle leg', 'segment': [1, 2]})), 'unknown label'),
    'segment outside the frames': (lambda r: _edit_segments(
        r, lambda d: d[TEST[0]]['annotation'].append({'label': 'spin leg',
                                                      'segment': [30, N_FRAMES]})),
        'segment outside the frames'),
    'scan in split without poses': (lambda r: _drop(r / TEST[0] / 'dev2' / 'predictions'),
                                    'has no poses'),
    'scan in split without segments': (lambda r: _edit_segments(r, lambda d: d.pop(TRAIN[1])),
                                       'has no entry'),
    'missing pose file': (lambda r: _drop(
        r / TRAIN[0] / 'dev1' / 'predictions' / 'pose2d' / 'keypoint_rcnn' /
        f'scan_video_{15:012d}_keypoints.json'), 'missing file'),
    'malformed pose file': (lambda r: (
        r / TRAIN[0] / 'dev1' / 'predictions' / 'pose2d' / 'keypoint_rcnn' /
        f'scan_video_{16:012d}_keypoints.json').write_text(
            '{"people": [{"pose_keypoints_2d": [1, 2]}]}'), 'malformed pose file'),
    'missing object file': (lambda r: _drop(
        r / 'Final_Annotations_Segmentation_Tracking' / 'test'), 'missing file'),
    'malformed object file': (lambda r: (
        r / 'Final_Annotations_Segmentation_Tracking' / 'train' / TRAIN[0] / 'dev3' /
        'all_gt_coco_format.json').write_text('[1, 2'), 'malformed json'),
}


@pytest.mark.parametrize('case', sorted(BAD_INPUTS))
def test_bad_input_is_one_line_exit_2_and_nothing_written(case, tmp_path, capsys):
    root = make_release(tmp_path / 'r')
    breaker, phrase = BAD_INPUTS[case]
    breaker(root)
    out = tmp_path / 'out' / 'bad.pkl'
    assert run(root, out) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith('import-ikea-asm: ') and phrase in err
    assert not out.exists()
    assert not out.parent.exists() or not any(out.parent.iterdir())


def test_bad_options_exit_2(release, tmp_path, capsys):
    cases = [('--views', 'dev4'), ('--object-source', str(release / '{bogus}.json')),
             ('--object-source', str(release / 'preds' / 'same.json')),
             ('--views', 'dev1', '--object-views', 'top')]
    for extra in cases:
        assert run(release, tmp_path / 'o.pkl', *extra) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert import_ikea_asm.main([str(release), '--quiet']) == 2
    assert not (tmp_path / 'o.pkl').exists()


def test_bad_category_id_is_refused(tmp_path, capsys):
    root = make_release(tmp_path / 'r')
    path = (root / 'Final_Annotations_Segmentation_Tracking' / 'train' / TRAIN[0] / 'dev3' /
            'all_gt_coco_format.json')
    data = json.loads(path.read_text())
    data['annotations'][3]['category_id'] = 8
    path.write_text(json.dumps(data))
    assert run(root, tmp_path / 'c.pkl') == 2
    assert 'category_id 8' in capsys.readouterr().err


def test_existing_output_survives_a_failed_run(tmp_path, capsys):
    root = make_release(tmp_path / 'r')
    out = tmp_path / 'keep.pkl'
    out.write_bytes(b'previous')
    _drop(root / 'gt_segments.json')
    assert run(root, out) == 2
    assert out.read_bytes() == b'previous'


# --------------------------------------------------------------------------- consumers

def test_training_loader_and_encoder_read_the_pickle(release, tmp_path):
    from skobj_ros.encoding import build_pipeline
    from skobj_ros.datasets.annotations import check_modality, class_names_of, \
        load_annotations, split_clips
    out = tmp_path / 'c.pkl'
    assert run(release, out, '--object-views', 'copy-top') == 0
    data = load_annotations(out)
    assert len(class_names_of(data)) == 33
    clips = split_clips(data, 'train') + split_clips(data, 'test')
    check_modality(clips, 'both')
    pipeline = build_pipeline(clip_len=8, heatmap_size=(16, 16), modality='both', train=False)
    imgs = pipeline(dict(clips[0]))['imgs']
    assert imgs.shape[-2:] == (16, 16) and np.isfinite(imgs).all() and imgs.max() > 0


def test_bag_of_a_scan_is_scored_by_infer_bag(release, tmp_path, capsys):
    from skobj_ros.tools import infer_bag as infer_cli
    from skobj_ros.bags.bagio import open_bag
    from skobj_ros.networks.checkpoint import make_random_checkpoint
    bag_path = tmp_path / 'scan.mcap'
    scan = TRAIN[0]
    assert import_ikea_asm.main([str(release), '--bag', str(bag_path), '--scan', scan,
                                 '--view', 'dev3', '--quiet']) == 0
    classes = ('NA',) + tuple(sorted(IKEA_ASM_ACTIONS))
    with open_bag(bag_path) as bag:
        assert {t: i.count for t, i in bag.topics.items()} == {
            '/skeletons': N_FRAMES, '/objects': N_FRAMES, '/ground_truth': N_FRAMES}
        truth = [(m.log_ns, msg.data) for m, msg in bag.decoded(['/ground_truth'])]
        stamps = [m.log_ns for m, _ in bag.decoded(['/skeletons'])]
        objects = [msg.width for _, msg in bag.decoded(['/objects'])]
    want = ['NA'] * N_FRAMES
    for name, a, b in SEGMENTS:
        want[a:b + 1] = [name] * (b - a + 1)
    assert [t for _, t in truth] == want and want[19] == 'NA'  # the gap between segments
    assert np.allclose(np.diff(stamps), 1e9 / rel.FPS, atol=1)
    assert objects[NO_OBJECT_FRAME] == 0 and objects[0] > 0
    ckpt = tmp_path / 'ikea.safetensors'
    make_random_checkpoint(str(ckpt), seed=0, class_names=list(classes), clip_len=8,
                           heatmap_size=(16, 16), base_channels=8)
    code = infer_cli.main([str(bag_path), '--model', str(ckpt), '--out',
                           str(tmp_path / 'r.jsonl'), '-p', 'num_threads:=1', '-p',
                           'warmup:=false'])
    printed = capsys.readouterr().out
    assert code == 0, printed
    lines = [json.loads(x) for x in (tmp_path / 'r.jsonl').read_text().splitlines()]
    assert lines and all(x['label'] in classes for x in lines)
    assert 'ground truth /ground_truth' in printed and 'not classes of this model' not in printed
    # Every detection instead of the active person: three persons a frame.
    all_path = tmp_path / 'all.mcap'
    assert import_ikea_asm.main([str(release), '--bag', str(all_path), '--scan', scan,
                                 '--quiet', '--bag-persons', 'all', '--object-source', 'none',
                                 '--fps', '30']) == 0
    with open_bag(all_path) as bag:
        assert set(bag.topics) == {'/skeletons', '/ground_truth'}
        widths = [msg.width for _, msg in bag.decoded(['/skeletons'])]
    assert widths[0] == 3 * 17 and widths[EMPTY_FRAME] == 0 and widths[ALL_SMALL_FRAME] == 34


def test_command_is_registered():
    from skobj_ros.__main__ import COMMANDS
    assert COMMANDS['import-ikea-asm'][:2] == ('skobj_ros.tools.import_ikea_asm', 'main')


def test_evaluate_scores_an_imported_file_with_a_33_class_model(release, tmp_path, capsys):
    from skobj_ros.networks.checkpoint import make_random_checkpoint
    from skobj_ros.tools import evaluate
    out = tmp_path / 'top.pkl'
    assert run(release, out, '--object-views', 'top') == 0
    classes = pickle.loads(out.read_bytes())['classes']
    ckpt = tmp_path / 'm.safetensors'
    make_random_checkpoint(str(ckpt), seed=1, class_names=list(classes), clip_len=8,
                           heatmap_size=(16, 16), base_channels=8)
    capsys.readouterr()
    assert evaluate.main(['--model', str(ckpt), '--data', str(out), '--json', '--precision',
                          'fp32', '--threads', '1', '--device', 'cpu']) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['num_clips'] == len(TEST) * len(SEGMENTS) and summary['num_classes'] == 33
