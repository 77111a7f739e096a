"""Bag I/O, offline inference on bags and the demo bag, without DDS."""

import json
from pathlib import Path
import threading

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import PointCloud2
from skobj_ros.bags import demo_bag, infer as offline, playback
from skobj_ros.bags.bagio import (BagError, BagWriter, CLOCK_LAG_SEC, jazzy_typestore, open_bag,
                                  playback_qos, POINTCLOUD2, STRING)
from skobj_ros.messages.clouds import objects_to_cloud, skeletons_from_cloud, skeletons_to_cloud
from skobj_ros.messages.qos import QosSpec
from skobj_ros.nodes import replayer_node
from skobj_ros.tools import infer_bag as infer_cli
from std_msgs.msg import String

T0_NS = 1_700_000_000 * 1_000_000_000
FPS = 25
LABELS = ['action 0', 'action 1', 'action 2']

#: Keys of the node's action_result JSON (README "Topic contract").
RESULT_KEYS = {'schema', 'stamp', 'window_start', 'label', 'label_index', 'score', 'scores',
               'frames', 'persons', 'object_frames', 'object_mode', 'modality', 'encode_ms',
               'inference_ms', 'latency_ms', 'model', 'model_type', 'smoothed_label',
               'smoothed_score', 'smoothing_windows', 'action_started', 'person_selection',
               'next_actions', 'next_in_s', 'next_source', 'pace', 'person_track', 'person_tracks'}


def frame_ns(i):
    return T0_NS + i * 1_000_000_000 // FPS


def body(i):
    """Return one person [1, 17, 2] that moves with the frame index."""
    rng = np.random.default_rng(i)
    return (np.array([[[900.0 + 3 * i, 500.0]]]) + rng.normal(0, 40, (1, 17, 2))).astype(
        np.float32)


def write_stream(path, seconds=3.0, storage='mcap', prefix='/cam', qos=None, order=None):
    """Write a skeleton + object + ground-truth bag; return the frame count."""
    n = int(seconds * FPS)
    rows = []
    for i in range(n):
        ns = frame_ns(i)
        sk = skeletons_to_cloud(body(i), np.full((1, 17), 0.9, np.float32), ns * 1e-9)
        sk.header.stamp.sec, sk.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        obj = objects_to_cloud([[950.0, 520.0], [300.0, 800.0]], [0.9, 0.4], [1, 3],
                               sk.header.stamp)
        rows += [(f'{prefix}/skeletons', ns, serialize_message(sk)),
                 (f'{prefix}/objects', ns, serialize_message(obj)),
                 (f'{prefix}/ground_truth', ns,
                  serialize_message(String(data=LABELS[(i // 25) % 3])))]
    if order is not None:
        rows = [rows[j] for j in order(len(rows))]
    with BagWriter(path, storage=storage) as w:
        w.add_topic(f'{prefix}/skeletons', POINTCLOUD2, qos or [QosSpec('best_effort')])
        w.add_topic(f'{prefix}/objects', POINTCLOUD2)
        w.add_topic(f'{prefix}/ground_truth', STRING)
        for topic, ns, raw in rows:
            w.write(topic, ns, raw)
    return n


@pytest.mark.parametrize('storage,name', [('mcap', 'bag'), ('sqlite3', 'bag'),
                                          ('mcap', 'bag.mcap')])
def test_round_trip_keeps_stamps_order_types_and_qos(tmp_path, storage, name):
    path = tmp_path / name
    shuffled = np.random.default_rng(0).permutation
    n = write_stream(path, storage=storage, order=shuffled)
    with open_bag(path) as bag:
        assert bag.storage == storage
        assert set(bag.topics) == {'/cam/skeletons', '/cam/objects', '/cam/ground_truth'}
        sk = bag.topics['/cam/skeletons']
        assert sk.msgtype == POINTCLOUD2 and sk.count == n and sk.has_definition
        assert [q.reliability for q in sk.qos] == ['best_effort']
        # No recorded profile: a replay offers rosbag2's default, reliable depth 100.
        assert bag.topics['/cam/objects'].qos == ()
        assert playback_qos(bag.topics['/cam/objects']) == QosSpec('reliable', depth=100)
        assert playback_qos(sk).reliability == 'best_effort'
        assert (bag.start_ns, bag.end_ns) == (frame_ns(0), frame_ns(n - 1))
        log = [(m.topic, m.log_ns) for m in bag.messages()]
        assert [t for _, t in log] == sorted(t for _, t in log)  # written shuffled
        frames = [skeletons_from_cloud(msg) for m, msg in bag.decoded(['/cam/skeletons'])]
    assert len(log) == 3 * n and len(frames) == n
    for i, f in enumerate(frames):
        assert round(f.stamp * 1e9) == frame_ns(i)
        np.testing.assert_array_equal(f.keypoints, body(i))


def _mcap_record(op, body_bytes):
    return bytes([op]) + len(body_bytes).to_bytes(8, 'little') + body_bytes


def _mcap_str(text):
    data = text.encode() if isinstance(text, str) else text
    return len(data).to_bytes(4, 'little') + data


def write_foreign_mcap(path, rows, schemas):
    """
    Write an unchunked MCAP without summary or rosbag2 metadata, as small tools do.

    ``schemas`` maps topic -> (schema name, ros2msg text); ``rows`` are (topic, ns, cdr).
    """
    out = [b'\x89MCAP0\r\n', _mcap_record(0x01, _mcap_str('ros2') + _mcap_str('handmade'))]
    ids = {}
    for k, (topic, (name, text)) in enumerate(schemas.items(), start=1):
        ids[topic] = k
        out.append(_mcap_record(0x03, k.to_bytes(2, 'little') + _mcap_str(name)
                                + _mcap_str('ros2msg') + _mcap_str(text)))
        out.append(_mcap_record(0x04, k.to_bytes(2, 'little') + k.to_bytes(2, 'little')
                                + _mcap_str(topic) + _mcap_str('cdr') + (0).to_bytes(4, 'little')))
    for seq, (topic, ns, raw) in enumerate(rows):
        out.append(_mcap_record(0x05, ids[topic].to_bytes(2, 'little') + seq.to_bytes(4, 'little')
                                + ns.to_bytes(8, 'little') + ns.to_bytes(8, 'little') + raw))
    out.append(_mcap_record(0x0F, (0).to_bytes(4, 'little')))
    out.append(_mcap_record(0x02, bytes(20)))
    out.append(b'\x89MCAP0\r\n')
    Path(path).write_bytes(b''.join(out))


def test_bare_mcap_from_another_tool_is_decoded_by_its_own_layout(tmp_path):
    cloud_def = jazzy_typestore().generate_msgdef(POINTCLOUD2, ros_version=2)[0]
    # This tool's String carries one more field than ROS 2's: decode with the file's layout.
    label_def = 'string data\nuint32 seq\n'
    sk = skeletons_to_cloud(body(0), np.full((1, 17), 0.8, np.float32), 12.5)
    label = b'\x00\x01\x00\x00' + (4).to_bytes(4, 'little') + b'abc\x00' + (7).to_bytes(
        4, 'little')
    path = tmp_path / 'foxglove_like.mcap'
    write_foreign_mcap(path, [('/a/skeletons', 12_500_000_000, bytes(serialize_message(sk))),
                              ('/a/ground_truth', 12_600_000_000, label)],
                       {'/a/skeletons': ('sensor_msgs/PointCloud2', cloud_def),
                        '/a/ground_truth': ('std_msgs/String', label_def)})
    with open_bag(path) as bag:
        assert bag.topics['/a/skeletons'].msgtype == POINTCLOUD2  # ROS 1 style name normalized
        roles = bag.pick_roles()
        assert (roles.skeletons, roles.objects, roles.ground_truth) == (
            '/a/skeletons', None, '/a/ground_truth')
        decoded = list(bag.decoded())
        assert bag.layout_is_jazzy('/a/skeletons')
        assert not bag.layout_is_jazzy('/a/ground_truth')
    frame = skeletons_from_cloud(decoded[0][1])
    assert frame.stamp == 12.5
    np.testing.assert_array_equal(frame.keypoints, body(0))
    assert (decoded[1][1].data, decoded[1][1].seq) == ('abc', 7)
    # A replay republishes it as the installed type, matched field by field.
    assert playback.to_rclpy(decoded[1][1], String) == String(data='abc')
    assert playback.to_rclpy(decoded[0][1], PointCloud2) == sk


def _bad_bag(tmp_path, case):
    if case == 'missing':
        return tmp_path / 'nothing_here', 'no such bag'
    if case == 'truncated':
        write_stream(tmp_path / 'good.mcap', seconds=1.0)
        data = (tmp_path / 'good.mcap').read_bytes()
        (tmp_path / 'cut.mcap').write_bytes(data[:len(data) // 2])
        return tmp_path / 'cut.mcap', 'truncated'
    if case == 'corrupt':
        write_stream(tmp_path / 'db', seconds=1.0, storage='sqlite3')
        (tmp_path / 'db' / 'db.db3').write_bytes(b'not a database' * 100)
        return tmp_path / 'db', 'corrupt'
    if case == 'corrupt_message':
        write_stream(tmp_path / 'good.mcap', seconds=1.0)
        data = bytearray((tmp_path / 'good.mcap').read_bytes())
        data[1500:1600] = b'\xff' * 100
        (tmp_path / 'bad.mcap').write_bytes(bytes(data))
        return tmp_path / 'bad.mcap', 'corrupt message'
    if case == 'wrong_type':
        with BagWriter(tmp_path / 'w.mcap') as w:
            w.add_topic('/cam/skeletons', STRING)
            w.write('/cam/skeletons', T0_NS, serialize_message(String(data='x')))
        return tmp_path / 'w.mcap', '/cam/skeletons is std_msgs/msg/String, but the skeletons ' \
                                    'role needs sensor_msgs/msg/PointCloud2'
    if case == 'no_skeletons':
        with BagWriter(tmp_path / 'n.mcap') as w:
            w.add_topic('/cam/objects', POINTCLOUD2)
            w.write('/cam/objects', T0_NS, serialize_message(
                objects_to_cloud([[1.0, 2.0]], [0.5], [0], 1.0)))
        return tmp_path / 'n.mcap', 'no skeleton topic'
    raise AssertionError(case)


@pytest.mark.parametrize('case', ['missing', 'truncated', 'corrupt', 'corrupt_message',
                                  'wrong_type', 'no_skeletons'])
def test_bad_bags_get_one_line_errors_naming_the_problem(tmp_path, case, capsys,
                                                         small_checkpoint):
    path, expected = _bad_bag(tmp_path, case)
    with pytest.raises(BagError, match=expected) as err:
        with open_bag(path) as bag:
            bag.pick_roles()
            for _ in bag.decoded():
                pass
    assert str(path) in str(err.value) and '\n' not in str(err.value)
    # Both command-line tools stop with exit 2 and that one line, no traceback.
    assert infer_cli.main([str(path), '--model', str(small_checkpoint)]) == 2
    if case != 'corrupt_message':  # found only while reading: a replay would start first
        assert replayer_node.main([str(path)]) == 2
    lines = [x for x in capsys.readouterr().err.splitlines() if x.strip()]
    assert lines[0].startswith('infer-bag: ') and expected in lines[0]


def test_several_candidates_or_a_named_topic_of_the_wrong_type_are_refused(tmp_path):
    write_stream(tmp_path / 'a', seconds=0.2, prefix='/left')
    with open_bag(tmp_path / 'a') as bag:
        with pytest.raises(BagError, match='no topic .*/right/skeletons'):
            bag.pick_roles(skeletons='/right/skeletons')
        with pytest.raises(BagError, match='objects role needs'):
            bag.pick_roles(objects='/left/ground_truth')


@pytest.fixture(scope='module')
def labelled_checkpoint(tmp_path_factory):
    """Return a small random checkpoint whose classes are the ground-truth labels."""
    from skobj_ros.networks.checkpoint import make_random_checkpoint
    path = tmp_path_factory.mktemp('ckpt') / 'labels.safetensors'
    make_random_checkpoint(str(path), seed=1, class_names=LABELS, clip_len=16,
                           heatmap_size=(32, 32), base_channels=8)
    return path


PARAMS = {'stride_sec': 0.5, 'window_sec': 1.0, 'min_frames': 5, 'num_threads': 1}


def test_infer_bag_cuts_windows_on_the_stride_grid_and_scores_ground_truth(
        tmp_path, labelled_checkpoint):
    n = write_stream(tmp_path / 'b.mcap', seconds=3.0)
    params = offline.resolve_params(dict(PARAMS, model_path=str(labelled_checkpoint)))
    with open_bag(tmp_path / 'b.mcap') as bag:
        report = offline.infer_bag(bag, offline.build_recognizer(params))
    results = report.results
    stamps = [frame_ns(i) * 1e-9 for i in range(n)]
    # Grid points k * 0.5 s from the first frame to one stride past the last; each window
    # ends at the newest frame at or before its grid point and holds window_sec of frames
    # (the first point's half window is skipped: min_window_fill).
    grid = np.arange(2, 7) * 0.5 + stamps[0]
    ends = [max(s for s in stamps if s <= g + 1e-9) for g in grid]
    assert [r['stamp'] for r in results] == pytest.approx(ends, abs=1e-6)
    for r in results:
        assert set(r) == RESULT_KEYS
        assert r['stamp'] - r['window_start'] <= 1.0 + 1e-6
        assert r['frames'] == r['object_frames'] == round((r['stamp'] - r['window_start'])
                                                          * FPS) + 1
        assert r['latency_ms'] >= r['inference_ms'] > 0
    truth = [LABELS[(round((r['stamp'] - stamps[0]) * FPS) // 25) % 3] for r in results]
    hits = [t == r['label'] for t, r in zip(truth, results)]
    m = report.metrics
    assert m['windows'] == len(results)
    assert m['top1'] == pytest.approx(np.mean(hits))
    per = {c: np.mean([h for t, h in zip(truth, hits) if t == c]) for c in set(truth)}
    assert m['mean_class_accuracy'] == pytest.approx(np.mean(list(per.values())))
    # what action publishes: the mean of the last 3 windows (the default), scored the same way
    names = results[0]['scores'].keys()
    probs = np.array([[r['scores'][k] for k in names] for r in results])
    smoothed = [list(names)[int(np.argmax(probs[max(0, i - 2):i + 1].mean(0)))]
                for i in range(len(results))]
    assert [r['smoothed_label'] for r in results] == smoothed
    hits_smoothed = [t == s for t, s in zip(truth, smoothed)]
    assert m['smoothed']['top1'] == pytest.approx(np.mean(hits_smoothed))
    # the stream scores, raw and smoothed, against the same truth as segments: 1 s per label
    from skobj_ros.training.metrics import SEGMENT_KEYS, segment_metrics
    assert set(SEGMENT_KEYS) | {f'smoothed_{k}' for k in SEGMENT_KEYS} <= set(m)
    assert m['window_top1'] == pytest.approx(m['top1'])
    assert m['smoothed_window_top1'] == pytest.approx(m['smoothed']['top1'])
    segments = [(stamps[j], stamps[j] + 1.0, LABELS[(j // 25) % 3]) for j in range(0, n, 25)]
    expect = segment_metrics(segments, [(r['stamp'], s) for r, s in zip(results, smoothed)],
                             step=0.5)
    assert {k: m[f'smoothed_{k}'] for k in SEGMENT_KEYS} == pytest.approx(expect)
    # a new label every second: one boundary inside the scored span (the first window, at
    # 1 s when it is full, to the end)
    assert m['truth_switches_per_min'] * m['span_s'] / 60 == pytest.approx(1.0)


def test_infer_bag_command_writes_one_json_line_per_window(
        tmp_path, labelled_checkpoint, capsys):
    write_stream(tmp_path / 'b', seconds=2.0, storage='sqlite3')
    (tmp_path / 'p.yaml').write_text('/**:\n  ros__parameters:\n    window_sec: 1.0\n'
                                     '    min_frames: 5\n')
    out, scores = tmp_path / 'r.jsonl', tmp_path / 'm.json'
    code = infer_cli.main([str(tmp_path / 'b'), '--model', str(labelled_checkpoint), '--out',
                           str(out), '--params-file', str(tmp_path / 'p.yaml'),
                           '--metrics-json', str(scores),
                           '-p', 'stride_sec:=1', '-p', 'num_threads:=1'])
    assert code == 0
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    # Grid points 1 s and 2 s after the first frame (the one at 0 s has too few frames).
    assert len(lines) == 2 and all(set(x) == RESULT_KEYS for x in lines)
    assert [x['stamp'] - T0_NS * 1e-9 for x in lines] == pytest.approx([1.0, 1.96], abs=1e-6)
    printed = capsys.readouterr().out
    assert '2 windows' in printed and 'top-1' in printed and 'mAcc' in printed
    assert 'smoothed stream: F1@10/25/50' in printed
    m = json.loads(scores.read_text())
    assert m['scored_windows'] == 2 and 0 <= m['smoothed_f1_25'] <= 1
    assert infer_cli.main([str(tmp_path / 'b'), '--model', str(labelled_checkpoint),
                           '-p', 'bogus:=1']) == 2
    assert "unknown parameter 'bogus'" in capsys.readouterr().err
    assert infer_cli.main([str(tmp_path / 'b'), '-p', 'window_secs:=3.0']) == 2
    err = capsys.readouterr().err
    assert "unknown parameter 'window_secs' (did you mean 'window_sec'?)" in err


def test_make_demo_bag_has_skeletons_objects_and_ground_truth_on_one_clock(tmp_path):
    from skobj_ros.datasets.synth import ACTIONS
    frames, used = demo_bag.make_demo_bag(tmp_path / 'demo.mcap', seconds=3.0, seed=3)
    assert frames == 75 and set(used) <= set(ACTIONS)
    with open_bag(tmp_path / 'demo.mcap') as bag:
        assert {t: i.count for t, i in bag.topics.items()} == {
            '/skeletons': 75, '/objects': 75, '/ground_truth': 75}
        roles = bag.pick_roles()
        assert roles.ground_truth == '/ground_truth'
        for m, msg in bag.decoded():
            if m.topic != '/ground_truth':
                assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec \
                    == m.log_ns
            else:
                assert msg.data in ACTIONS


def test_shipped_demo_bag_is_small_and_readable():
    path = Path(__file__).resolve().parent.parent / 'data' / 'demo.mcap'
    assert path.stat().st_size < 5_000_000
    with open_bag(path) as bag:
        roles = bag.pick_roles()
        assert (roles.skeletons, roles.objects, roles.ground_truth) == (
            '/skeletons', '/objects', '/ground_truth')
        assert bag.topics['/skeletons'].count >= 25 * 30


class FakeTime:
    """A clock for play(): waiting advances it, nothing sleeps."""

    def __init__(self):
        self.t = 100.0
        self.stopped = threading.Event()

    def now(self):
        return self.t

    def is_set(self):
        return self.stopped.is_set()

    def wait(self, seconds):
        self.t += seconds


def test_play_keeps_relative_timing_and_publishes_before_the_clock(tmp_path):
    write_stream(tmp_path / 'b.mcap', seconds=1.0)
    fake = FakeTime()
    events = []
    with open_bag(tmp_path / 'b.mcap') as bag:
        passes = playback.play(
            bag, lambda m: events.append(('msg', fake.t, m.log_ns)), rate=2.0, loop=False,
            clock=lambda ns: events.append(('clock', fake.t, ns)), stop=fake, now=fake.now)
    assert passes == 1
    msgs = [e for e in events if e[0] == 'msg']
    assert len(msgs) == 75
    # Published at (log time - start) / rate after the start, to within the clock period.
    for _, wall, ns in msgs:
        assert wall - 100.0 == pytest.approx((ns - T0_NS) * 1e-9 / 2.0, abs=1e-6)
    lag_ns = round(CLOCK_LAG_SEC * 1e9)
    clocks = [e for e in events if e[0] == 'clock']
    logged = np.array([m[2] for m in msgs])
    published = 0
    for kind, _, ns in events:
        if kind == 'msg':
            published += 1
        else:  # every message the clock (plus the lag) has passed is already out
            assert published >= np.count_nonzero(logged <= ns + lag_ns)
    assert clocks[0][2] == T0_NS - lag_ns and clocks[-1][2] == frame_ns(24)
    assert np.all(np.diff([c[2] for c in clocks]) > 0)
    assert np.diff([c[1] for c in clocks]) == pytest.approx(0.01)


def test_play_loop_restarts_and_the_clock_jumps_back(tmp_path):
    write_stream(tmp_path / 'b.mcap', seconds=0.4)
    fake = FakeTime()
    clocks = []

    def clock(ns):
        clocks.append(ns)
        if len(clocks) > 150:
            fake.stopped.set()
    with open_bag(tmp_path / 'b.mcap') as bag:
        passes = playback.play(bag, lambda m: None, loop=True, clock=clock, stop=fake,
                               now=fake.now)
    assert passes >= 3
    jumps = [i for i in range(1, len(clocks)) if clocks[i] < clocks[i - 1]]
    assert len(jumps) == passes - 1
    assert all(clocks[i] == T0_NS - round(CLOCK_LAG_SEC * 1e9) for i in jumps)


def test_infer_bag_scores_a_segments_csv_like_the_truth_topic(
        tmp_path, labelled_checkpoint, capsys):
    n = write_stream(tmp_path / 'b.mcap', seconds=3.0)
    # The truth topic's labels (a new one every 25 frames = 1 s) as make-dataset's CSV rows,
    # seconds from the first skeleton stamp, with another bag's row that must be left out.
    rows = [f'b.mcap,{j / FPS:g},{min(j + 25, n) / FPS:g},{LABELS[(j // 25) % 3]}'
            for j in range(0, n, 25)]
    csv_path = tmp_path / 'segments.csv'
    csv_path.write_text('bag,start_sec,end_sec,label\nother.mcap,0,1,x\n' + '\n'.join(rows)
                        + '\n')
    by_topic, by_csv = tmp_path / 'topic.json', tmp_path / 'csv.json'
    args = [str(tmp_path / 'b.mcap'), '--model', str(labelled_checkpoint),
            '-p', 'window_sec:=1.0', '-p', 'min_frames:=5', '-p', 'stride_sec:=0.5',
            '-p', 'num_threads:=1', '--out', str(tmp_path / 'r.jsonl')]
    assert infer_cli.main(args + ['--metrics-json', str(by_topic)]) == 0
    assert infer_cli.main(args + ['--metrics-json', str(by_csv), '--segments',
                                  str(csv_path)]) == 0
    topic, csv = json.loads(by_topic.read_text()), json.loads(by_csv.read_text())
    assert csv['windows'] == topic['windows'] > 0
    for key in ('top1', 'mean_class_accuracy', 'f1_25', 'smoothed_f1_25', 'edit',
                'delay_median_s', 'missed_segments'):
        assert csv[key] == pytest.approx(topic[key]), key
    # Only the first 2 s labelled: the rest of the bag is not scored (the CSV, not the topic).
    (tmp_path / 'first.csv').write_text('bag,start_sec,end_sec,label\n' + '\n'.join(rows[:2])
                                        + '\n')
    assert infer_cli.main(args + ['--metrics-json', str(by_csv), '--segments',
                                  str(tmp_path / 'first.csv')]) == 0
    assert 0 < json.loads(by_csv.read_text())['windows'] < topic['windows']
    capsys.readouterr()
    (tmp_path / 'none.csv').write_text('bag,start_sec,end_sec,label\nother.mcap,0,1,x\n')
    assert infer_cli.main(args + ['--segments', str(tmp_path / 'none.csv')]) == 2
    assert "no row names the bag 'b'" in capsys.readouterr().err


#: A writer process that records a stream (25 fps, a fake clock advancing with the frames, so its
#: chunks close every CHUNK frames) and kills itself with SIGKILL in the middle of a chunk.
KILLED_WRITER = r"""
import os, signal, sys
import numpy as np
from rclpy.serialization import serialize_message
from skobj_ros.bags.bagio import BagWriter, POINTCLOUD2, STRING
from skobj_ros.messages.clouds import objects_to_cloud, skeletons_to_cloud
from std_msgs.msg import String
path, storage, frames, kill_after = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
now = [0.0]
w = BagWriter(path, storage=storage, chunk_sec=0.2, clock=lambda: now[0])
w.add_topic('/cam/skeletons', POINTCLOUD2)
w.add_topic('/cam/objects', POINTCLOUD2)
w.add_topic('/cam/ground_truth', STRING)
for i in range(frames):
    now[0] = i / 25
    stamp = 1700000000 + i / 25
    rng = np.random.default_rng(i)
    kp = (np.array([[[900.0 + 3 * i, 500.0]]]) + rng.normal(0, 40, (1, 17, 2))).astype(np.float32)
    ns = int(round(stamp * 1e9))
    w.write('/cam/skeletons', ns, serialize_message(
        skeletons_to_cloud(kp, np.full((1, 17), 0.9, np.float32), stamp)))
    w.write('/cam/objects', ns, serialize_message(
        objects_to_cloud([[950.0, 520.0]], [0.9], [1], stamp)))
    w.write('/cam/ground_truth', ns, serialize_message(String(data=f'action {i // 25 % 3}')))
    if i + 1 == kill_after:
        print(w.synced, sum(w.counts.values()), flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
"""


def killed_recording(path, storage='mcap', frames=100, kill_after=87):
    """Write a stream with a writer process killed mid-chunk; return (synced, written)."""
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, '-c', KILLED_WRITER, str(path), storage, str(frames),
                           str(kill_after)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == -9, proc.stderr
    synced, written = map(int, proc.stdout.split())
    return synced, written


@pytest.mark.parametrize('storage,name', [('mcap', 'cut.mcap'), ('mcap', 'cut'),
                                          ('sqlite3', 'cut')],
                         ids=['mcap-file', 'mcap-folder', 'sqlite3-folder'])
def test_a_writer_killed_mid_recording_leaves_every_chunk_it_synced(tmp_path, storage, name):
    path = tmp_path / name
    synced, written = killed_recording(path, storage)
    assert written - 3 * 5 <= synced < written  # at most one chunk (5 frames, 3 topics) pending
    assert synced >= 0.9 * written
    assert path.exists() and not (tmp_path / f'.{name}.part').exists()
    with open_bag(path) as bag:
        assert bag.recovered and 'recovered a recording cut off' in bag.recovered
        assert f'{synced} messages on 3 topics' in bag.recovered
        got = list(bag.decoded())
    assert len(got) == synced
    stamps = [skeletons_from_cloud(m).stamp for msg, m in got if msg.topic == '/cam/skeletons']
    assert stamps == pytest.approx([1_700_000_000 + i / 25 for i in range(len(stamps))])


def test_a_closed_recording_is_not_called_recovered(tmp_path):
    write_stream(tmp_path / 'whole.mcap', seconds=0.5)
    write_stream(tmp_path / 'whole_db', seconds=0.5, storage='sqlite3')
    for path in (tmp_path / 'whole.mcap', tmp_path / 'whole_db'):
        with open_bag(path) as bag:
            assert bag.recovered is None and bag.message_count == 3 * int(0.5 * FPS)


def test_a_cut_off_mcap_is_read_to_its_last_complete_chunk_wherever_the_cut_falls(tmp_path):
    synced, _ = killed_recording(tmp_path / 'cut.mcap', frames=60, kill_after=60)
    data = (tmp_path / 'cut.mcap').read_bytes()
    counts = []
    for cut in [len(data) * k // 9 for k in range(2, 9)] + [len(data)]:
        (tmp_path / 'part.mcap').write_bytes(data[:cut] + b'\0' * 64)  # zeros: a power loss
        with open_bag(tmp_path / 'part.mcap') as bag:
            counts.append(len(list(bag.messages())))
            assert bag.recovered and 'recovered' in bag.recovered
    assert counts == sorted(counts) and 0 < counts[0] and counts[-1] == synced
    (tmp_path / 'head.mcap').write_bytes(data[:60])
    with pytest.raises(BagError, match=r'truncated MCAP file: .* \(nothing to recover\)'):
        open_bag(tmp_path / 'head.mcap')


def test_replay_infer_bag_and_make_dataset_read_a_killed_recording_and_say_so(
        tmp_path, labelled_checkpoint, capsys):
    import subprocess
    import sys
    from skobj_ros.tools import make_dataset
    path = tmp_path / 'killed.mcap'
    synced, _ = killed_recording(path)
    out = tmp_path / 'r.jsonl'
    assert infer_cli.main([str(path), '--model', str(labelled_checkpoint), '--out', str(out),
                           '-p', 'num_threads:=1', '-p', 'stride_sec:=0.5', '-p',
                           'window_sec:=1.0', '-p', 'min_frames:=5']) == 0
    err = capsys.readouterr().err
    assert f'infer-bag: {path}: recovered a recording cut off' in err
    assert len(out.read_text().splitlines()) >= 4
    assert make_dataset.main([str(path), '--segments-from-topic', '/cam/ground_truth',
                              '--export-segments', str(tmp_path / 'seg.csv')]) == 0
    assert f'make-dataset: {path}: recovered a recording cut off' in capsys.readouterr().err
    replay = subprocess.run([sys.executable, '-m', 'skobj_ros', 'replay', str(path), '--rate',
                             '20', '--quiet'], capture_output=True, text=True, timeout=120)
    assert replay.returncode == 0, replay.stderr
    assert f'replay: {path}: recovered a recording cut off' in replay.stderr
    assert f'replayed {path} (1 pass)' in replay.stderr


@pytest.mark.parametrize('classes,scored', [(['idle', 'work'], False),
                                            (['action 0', 'idle'], True)],
                         ids=['none-a-class', 'some-not-classes'])
def test_infer_bag_against_labels_the_model_lacks_says_so_and_exits_3(tmp_path, capsys, classes,
                                                                      scored):
    from skobj_ros.networks.checkpoint import make_random_checkpoint
    model = tmp_path / 'other.safetensors'
    make_random_checkpoint(str(model), seed=1, class_names=classes, clip_len=16,
                           heatmap_size=(32, 32), base_channels=8)
    n = write_stream(tmp_path / 'b.mcap', seconds=3.0)
    out, scores = tmp_path / 'r.jsonl', tmp_path / 'm.json'
    args = [str(tmp_path / 'b.mcap'), '--model', str(model), '--out', str(out),
            '--metrics-json', str(scores), '-p', 'window_sec:=1.0', '-p', 'min_frames:=5',
            '-p', 'stride_sec:=0.5', '-p', 'num_threads:=1']
    assert infer_cli.main(args) == 3
    printed = capsys.readouterr()
    assert len(out.read_text().splitlines()) >= 4  # the results are written all the same
    said = [line for line in printed.err.splitlines() if line.startswith('infer-bag: ')]
    assert len(said) == 1 and '--segments CSV' in said[0] and '--label-map' in said[0]
    assert json.loads(scores.read_text())['truth_labels_not_classes'] == (
        LABELS if not scored else LABELS[1:])
    if scored:
        assert said[0].startswith('infer-bag: 2 of the 3 truth labels (/cam/ground_truth) are '
                                  "not classes of this model (e.g. 'action 1'; classes: "
                                  "'action 0', 'idle'): their windows count as wrong")
        assert 'ground truth /cam/ground_truth: top-1' in printed.out
    else:
        assert said[0].startswith('infer-bag: not scored: the truth (/cam/ground_truth) has 3 '
                                  "labels (e.g. 'action 0'), none of them a class of this model "
                                  "(2 classes: 'idle', 'work')")
        assert 'top-1' not in printed.out and '0.0 %' not in printed.out
    # The header names the truth it scored: the segments file, not the bag's topic.
    rows = [f'b,{j / FPS:g},{min(j + 25, n) / FPS:g},{classes[0]}' for j in range(0, n, 25)]
    (tmp_path / 'mine.csv').write_text('bag,start_sec,end_sec,label\n' + '\n'.join(rows) + '\n')
    assert infer_cli.main(args + ['--segments', str(tmp_path / 'mine.csv')]) == 0
    printed = capsys.readouterr()
    assert f'ground truth {tmp_path / "mine.csv"} ({len(rows)} segments): top-1' in printed.out
    assert 'infer-bag: ' not in printed.err
