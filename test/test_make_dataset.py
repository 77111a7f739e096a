"""make-dataset: bags + a segments CSV (or a label topic) -> the annotation pickle train reads."""

from pathlib import Path
import pickle

import numpy as np
import pytest
from skobj_ros.__main__ import main as cli
from skobj_ros.bags.demo_bag import DEMO_START_NS, write_stream_bag
from skobj_ros.core.window import frames_to_clip
from skobj_ros.datasets.annotations import load_annotations
from skobj_ros.datasets.synth import generate_stream

FPS = 25.0


@pytest.fixture(scope='module')
def cell(tmp_path_factory):
    """Two 8-second recordings of the synthetic cell, with their streams."""
    root = tmp_path_factory.mktemp('cell')
    out = {}
    for k, name in enumerate(('monday', 'tuesday')):
        stream = generate_stream(n_segments=8, seed=40 + k)
        assert stream['keypoint'].shape[1] >= 200
        write_stream_bag(root / f'{name}.mcap', stream, 200, FPS)
        out[name] = stream
    return root, out


def write_csv(path, rows, header='bag,start_sec,end_sec,label'):
    path.write_text('\n'.join([header] + rows) + '\n')
    return path


def run(tmp_path, *args):
    out = tmp_path / 'out.pkl'
    return cli(['make-dataset', *map(str, args), '--out', str(out)]), out


def test_segments_become_clips_of_the_frames_the_node_parses(cell, tmp_path, capsys):
    root, streams = cell
    csv = write_csv(tmp_path / 'seg.csv', [
        'monday,0.0,2.0,fetch', 'monday.mcap,2.0,4.0,fasten',
        f'{root / "tuesday.mcap"},1.0,3.5,fetch', 'tuesday,3.5,6.0,idle'])
    code, out = run(tmp_path, root / 'monday.mcap', root / 'tuesday.mcap', '--segments', csv,
                    '--split', 'test=tuesday')
    assert code == 0
    data = load_annotations(out)
    assert data['classes'] == ('fasten', 'fetch', 'idle')  # sorted labels
    assert data['person_selection'] == 'worker'  # the default rule
    clips = {a['frame_dir']: a for a in data['annotations']}
    assert [clips[d]['bag'] for d in data['split']['train']] == ['monday', 'monday']
    assert [clips[d]['bag'] for d in data['split']['test']] == ['tuesday', 'tuesday']
    first = clips[data['split']['train'][0]]
    assert first['label'] == 1 and first['action'] == 'fetch' and first['total_frames'] == 50
    # The clip holds the recorded frames [0 s, 2 s) exactly (end exclusive).
    s = streams['monday']
    np.testing.assert_allclose(first['keypoint'][0], s['keypoint'][0, :50], atol=1e-3)
    assert first['object_xy'].shape[0] == 50 and first['img_shape'] == (1080, 1920)
    sizes = [clips[d]['total_frames'] for d in data['split']['test']]
    assert sizes == [63, 62]  # 1.0-3.5 s and 3.5-6.0 s at 25 fps
    assert 'wrote' in capsys.readouterr().out


def test_windows_are_cut_as_the_node_cuts_them(cell, tmp_path):
    root, streams = cell
    csv = write_csv(tmp_path / 'seg.csv', ['monday,0,4,a', 'monday,4,8,b'])
    code, out = run(tmp_path, root / 'monday.mcap', '--segments', csv, '--online-windows', '2:0.5')
    assert code == 0
    data = load_annotations(out)
    wins = [a for a in data['annotations'] if a['frame_dir'] in data['split']['train_windows']]
    assert len(data['split']['train_segments']) == 2
    assert len(wins) == 16  # ticks every 0.5 s from 0.5 to 8.0 s (last frame 7.96 s)
    by_end = {round(w['window_end'], 2): w for w in wins}
    w = by_end[4.0]  # the frame at 4.0 s ends it: labelled by the segment in force there
    assert w['label'] == 1 and w['total_frames'] == 51  # [2.0, 4.0] both ends, as the node
    assert by_end[3.48]['label'] == 0  # the tick at 3.5 s ends on the frame at 3.48 s
    from skobj_ros.messages.frames import Skeletons
    s = streams['monday']
    frames = [Skeletons(stamp=i / FPS, keypoints=s['keypoint'][:, i],
                        scores=s['keypoint_score'][:, i], persons=np.array([0]))
              for i in range(50, 101)]
    np.testing.assert_allclose(w['keypoint'], frames_to_clip(frames)['keypoint'], atol=1e-3)


def test_labels_from_the_bag_topic_and_a_fixed_class_order(cell, tmp_path):
    root, streams = cell
    s = streams['monday']
    used = sorted({s['classes'][i] for i in s['label'][:200]})
    classes = tmp_path / 'classes.txt'
    classes.write_text('\n'.join(reversed(s['classes'])) + '\n')
    code, out = run(tmp_path, root / 'monday.mcap', '--segments-from-topic', '/ground_truth',
                    '--classes', classes)
    assert code == 0
    data = load_annotations(out)
    assert data['classes'] == tuple(reversed(s['classes']))
    got = sorted({a['action'] for a in data['annotations']})
    assert got == used
    for a in data['annotations']:
        start = int(round(a['segment'][0] * FPS))
        assert s['classes'][s['label'][start]] == a['action'] == data['classes'][a['label']]


def test_drops_and_clips_are_reported(cell, tmp_path, capsys):
    root, _ = cell
    csv = write_csv(tmp_path / 'seg.csv', ['monday,0,0.2,a', 'monday,1,2,b', 'monday,6,30,c'])
    code, out = run(tmp_path, root / 'monday.mcap', '--segments', csv, '--persons', 'active')
    assert code == 0
    text = capsys.readouterr().out
    assert 'dropped segments: fewer than --min-frames 8 frames: 1' in text
    assert 'segments clipped at the end of their bag: 1' in text
    data = load_annotations(out)
    assert data['person_selection'] == 'active' and len(data['annotations']) == 2
    assert data['annotations'][1]['total_frames'] == 50  # 6 s to the end (8 s)


def test_test_fraction_splits_by_bag(cell, tmp_path):
    root, _ = cell
    csv = write_csv(tmp_path / 'seg.csv', ['monday,0,4,a', 'tuesday,0,4,a', 'tuesday,4,8,b'])
    code, out = run(tmp_path, root / 'monday.mcap', root / 'tuesday.mcap', '--segments', csv,
                    '--test-fraction', '0.5', '--online-windows', '2:1')
    assert code == 0
    data = load_annotations(out)
    clips = {a['frame_dir']: a for a in data['annotations']}
    train = {clips[d]['bag'] for d in data['split']['train']}
    test = {clips[d]['bag'] for d in data['split']['test']}
    assert len(train) == len(test) == 1 and not train & test


@pytest.mark.parametrize('rows, needle', [
    (['friday,0,1,a'], ['seg.csv:2', "bag 'friday'"]),
    (['monday,0,1,a', 'monday,3,2,b'], ['seg.csv:3', 'end_sec 2 is not after start_sec 3']),
    (['monday,20,25,a'], ['seg.csv:2', 'outside the bag']),
    (['monday,0,1'], ['seg.csv:2', "3 fields in 'monday,0,1'"]),
    (['monday,zero,1,a'], ['seg.csv:2', "start_sec 'zero'"]),
])
def test_bad_rows_name_file_row_and_value(cell, tmp_path, capsys, rows, needle):
    root, _ = cell
    csv = write_csv(tmp_path / 'seg.csv', rows)
    code, out = run(tmp_path, root / 'monday.mcap', '--segments', csv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists()
    assert len(err.splitlines()) == 1 and err.startswith('make-dataset: ')
    for text in needle:
        assert text in err


def test_bad_header_and_a_bag_without_skeletons(cell, tmp_path, capsys):
    root, _ = cell
    csv = write_csv(tmp_path / 'seg.csv', ['monday,0,1,a'], header='bag,start,end,label')
    code, out = run(tmp_path, root / 'monday.mcap', '--segments', csv)
    assert code == 2 and 'seg.csv:1: header' in capsys.readouterr().err and not out.exists()
    from skobj_ros.bags.bagio import BagWriter, STRING
    from std_msgs.msg import String
    from rclpy.serialization import serialize_message
    empty = tmp_path / 'labels_only.mcap'
    with BagWriter(empty) as w:
        w.add_topic('/ground_truth', STRING)
        w.write('/ground_truth', DEMO_START_NS, serialize_message(String(data='a')))
    csv = write_csv(tmp_path / 'seg2.csv', ['labels_only,0,1,a'])
    code, out = run(tmp_path, empty, '--segments', csv)
    err = capsys.readouterr().err
    assert code == 2 and 'no skeleton topic' in err and not out.exists()


def test_multi_camera_bags_keep_each_view(tmp_path):
    from rclpy.serialization import serialize_message
    from skobj_ros.bags.bagio import BagWriter, POINTCLOUD2
    from skobj_ros.datasets.stream_messages import frame_messages
    from builtin_interfaces.msg import Time
    stream = generate_stream(n_segments=4, seed=3, views=('top', 'front'))
    bag = tmp_path / 'two.mcap'
    with BagWriter(bag) as w:
        for cam in ('top', 'front'):
            for role in ('skeletons', 'objects'):
                w.add_topic(f'/{cam}/{role}', POINTCLOUD2)
        for i in range(100):
            ns = DEMO_START_NS + int(i * 1e9 / FPS)
            stamp = Time(sec=ns // 10 ** 9, nanosec=ns % 10 ** 9)
            for cam in ('top', 'front'):
                view = dict(stream['views'][cam], label=stream['label'],
                            classes=stream['classes'])
                sk, ob, _ = frame_messages(view, i, stamp)
                w.write(f'/{cam}/skeletons', ns, serialize_message(sk))
                w.write(f'/{cam}/objects', ns, serialize_message(ob))
    csv = write_csv(tmp_path / 'seg.csv', ['two,0,2,a', 'two,2,4,b'])
    code, out = run(tmp_path, bag, '--segments', csv, '--cameras', 'top,front')
    assert code == 0
    data = pickle.loads(Path(out).read_bytes())
    views = sorted(a['view'] for a in data['annotations'])
    assert views == ['front', 'front', 'top', 'top']
    top = [a for a in data['annotations'] if a['view'] == 'top'][0]
    np.testing.assert_allclose(top['keypoint'][0], stream['views']['top']['keypoint'][0, :50],
                               atol=1e-3)


def test_label_map_merges_labels_and_export_writes_the_segments_used(cell, tmp_path, capsys):
    root, streams = cell
    used = sorted({streams['monday']['classes'][i] for i in streams['monday']['label'][:200]})
    rows = [f'{lab},{"" if lab == "NA" else "work"}' for lab in used]
    lmap = write_csv(tmp_path / 'map.csv', rows, header='label,class')
    exported = tmp_path / 'exported.csv'
    code, out = run(tmp_path, root / 'monday.mcap', '--segments-from-topic', '/ground_truth',
                    '--label-map', lmap, '--export-segments', exported)
    assert code == 0
    data = load_annotations(out)
    assert data['classes'] == ('work',)
    lines = exported.read_text().splitlines()
    assert lines[0] == 'bag,start_sec,end_sec,label' and lines[1].startswith('monday,0.000,')
    assert all(line.endswith(',work') for line in lines[1:])
    # The exported file reads back as the same data set.
    capsys.readouterr()
    code, again = cli(['make-dataset', str(root / 'monday.mcap'), '--segments', str(exported),
                       '--out', str(tmp_path / 'again.pkl')]), tmp_path / 'again.pkl'
    assert code == 0
    assert len(load_annotations(again)['annotations']) == len(data['annotations'])
    # A label the map does not list is an error, not a silent class.
    lmap = write_csv(tmp_path / 'map.csv', rows[1:], header='label,class')
    code, out = run(tmp_path, root / 'monday.mcap', '--segments-from-topic', '/ground_truth',
                    '--label-map', lmap)
    assert code == 2 and 'is not in the label map' in capsys.readouterr().err


@pytest.mark.parametrize('typo,how', [
    ('fetch prat', "'fetch prat' is 2 edits away from class 'fetch part' (row 2)"),
    ('Fetch  Part', "'Fetch  Part' differs only in case or spacing from class 'fetch part' "
                    '(row 2)')], ids=['two-edits', 'case-and-spacing'])
def test_a_label_map_class_like_another_is_refused_with_both_names(cell, tmp_path, capsys, typo,
                                                                   how):
    root, _ = cell
    seg = write_csv(tmp_path / 'seg.csv', ['monday,0,2,a', 'monday,2,4,b', 'monday,4,6,c'])
    lmap = write_csv(tmp_path / 'map.csv', ['a,fetch part', 'b,screw leg', f'c,{typo}'],
                     header='label,class')
    code, out = run(tmp_path, root / 'monday.mcap', '--segments', seg, '--label-map', lmap)
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists()
    assert err == (f'make-dataset: {lmap}:4: class {how}: a typo would become a class of its '
                   'own; correct it, or keep both with --allow-similar-classes')
    code, out = run(tmp_path, root / 'monday.mcap', '--segments', seg, '--label-map', lmap,
                    '--allow-similar-classes')
    assert code == 0
    assert load_annotations(out)['classes'] == tuple(sorted(['fetch part', 'screw leg', typo]))


def test_classes_of_the_tutorials_map_are_not_similar():
    from skobj_ros.datasets.segments import edit_distance, similar_class
    assert edit_distance('fetch part', 'fetch prat') == 2
    assert edit_distance('idle', 'idle') == 0 and edit_distance('', 'abc') == 3
    names = ['idle', 'fetch part', 'screw leg', 'attach shelf', 'move table']
    assert all(similar_class(n, names) is None for n in names)


def test_ros2_run_name_and_no_torch_or_rclpy_needed(cell, tmp_path):
    import subprocess
    import sys
    root, _ = cell
    csv = write_csv(tmp_path / 'seg.csv', ['monday,0,2,a'])
    code = ('import sys\n'
            'from skobj_ros.__main__ import run_tool\n'
            f'sys.argv = ["/prefix/lib/skobj_ros/make_dataset", {str(root / "monday.mcap")!r},'
            f' "--segments", {str(csv)!r}, "--out", {str(tmp_path / "o.pkl")!r}]\n'
            'rc = run_tool()\n'
            'print(rc, "torch" in sys.modules, "rclpy" in sys.modules)\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.stdout.strip().splitlines()[-1] == '0 False False', out.stderr
    assert load_annotations(tmp_path / 'o.pkl')['classes'] == ('a',)
