"""record / replay over DDS, and replay --clock into a sim-time recognizer vs infer-bag."""

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import threading
import time

from builtin_interfaces.msg import Time
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from rosharness import (objects_msg, RELIABLE, ResultCollector, skeleton_msg, SpinThread,
                        wait_until)
from sensor_msgs.msg import PointCloud2
from skobj_ros.bags import demo_bag, infer as offline
from skobj_ros.bags.bagio import BagWriter, open_bag
from skobj_ros.messages.clouds import skeletons_from_cloud
from skobj_ros.nodes.recognizer_node import RecognizerNode
from skobj_ros.nodes.recorder_node import RecorderNode
from skobj_ros.nodes.replayer_node import ReplayerNode

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent
BEST_EFFORT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.BEST_EFFORT)


class Tool:
    """One ``python -m skobj_ros`` subprocess in the test's DDS domain, stopped in teardown."""

    def __init__(self, *args):
        self.proc = subprocess.Popen([sys.executable, '-m', 'skobj_ros', *map(str, args)],
                                     cwd=ROOT, env=dict(os.environ), stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.err = ''

    def stop(self, signum=signal.SIGINT, timeout=20):
        """Signal (if still running) and wait; return the exit code."""
        if self.proc.poll() is None and signum is not None:
            self.proc.send_signal(signum)
        try:
            _, self.err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, self.err = self.proc.communicate()
        return self.proc.returncode


@pytest.fixture
def tools():
    started = []

    def start(*args):
        started.append(Tool(*args))
        return started[-1]
    yield start
    for tool in started:
        tool.stop(signal.SIGKILL, timeout=5)


class Listener:
    """Keep every message of some topics with its arrival time."""

    def __init__(self, node, topics):
        self.got = {t: [] for t in topics}
        self._lock = threading.Lock()
        self.subs = [node.create_subscription(PointCloud2, t, self._on(t), qos)
                     for t, qos in topics.items()]

    def _on(self, topic):
        def keep(msg):
            with self._lock:
                self.got[topic].append((time.monotonic(), msg))
        return keep

    def count(self, topic):
        with self._lock:
            return len(self.got[topic])


@pytest.mark.parametrize('storage,signum', [('mcap', signal.SIGINT),
                                            ('sqlite3', signal.SIGTERM)],
                         ids=['mcap-sigint', 'sqlite3-sigterm'])
def test_record_then_replay_round_trip(ros_context, tools, tmp_path, storage, signum):
    ns = f'/rt_{storage}'
    node = rclpy.create_node(f'rt_{storage}', context=ros_context)
    pub_sk = node.create_publisher(PointCloud2, f'{ns}/skeletons', RELIABLE)
    pub_obj = node.create_publisher(PointCloud2, f'{ns}/objects', BEST_EFFORT)
    spin = SpinThread(node)
    bag = tmp_path / 'rec'
    try:
        rec = tools('record', '--out', bag, '--storage', storage, '--topics', f'{ns}/skeletons',
                    f'{ns}/objects')
        assert wait_until(lambda: pub_sk.get_subscription_count() == 1
                          and pub_obj.get_subscription_count() == 1, timeout=30), rec.proc.poll()
        rng = np.random.default_rng(0)
        stamps = [1000.0 + 0.04 * i for i in range(40)]
        for i, t in enumerate(stamps):
            pub_sk.publish(skeleton_msg(t, rng=rng))
            pub_obj.publish(objects_msg(t, rng=rng))
            time.sleep(0.01)  # pace like a camera; nothing below depends on it
        assert pub_sk.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
        assert rec.stop(signum) == 0, rec.err
    finally:
        spin.stop()
        node.destroy_node()
    with open_bag(bag) as b:
        assert b.storage == storage
        assert b.topics[f'{ns}/skeletons'].count == 40  # everything delivered was written
        assert b.topics[f'{ns}/objects'].qos[0].reliability == 'best_effort'
        recorded = [(m, msg) for m, msg in b.decoded([f'{ns}/skeletons'])]
        log_span = (recorded[-1][0].log_ns - recorded[0][0].log_ns) * 1e-9
    assert [skeletons_from_cloud(msg).stamp for _, msg in recorded] == pytest.approx(stamps)

    # Replay it at double speed under another name; stamps, order, QoS and timing survive.
    node = rclpy.create_node(f'rp_{storage}', context=ros_context)
    listener = Listener(node, {'/replayed/skeletons': RELIABLE,
                               '/replayed/objects': BEST_EFFORT})
    spin = SpinThread(node)
    try:
        play = tools('replay', bag, '--rate', '2', '--wait-for-subscribers', '20',
                     '--remap', f'{ns}/skeletons:=/replayed/skeletons',
                     '--remap', f'{ns}/objects:=/replayed/objects')
        assert play.stop(signum=None, timeout=60) == 0, play.err
        assert wait_until(lambda: listener.count('/replayed/skeletons') == 40)
    finally:
        spin.stop()
        node.destroy_node()
    got = listener.got['/replayed/skeletons']
    assert [skeletons_from_cloud(msg).stamp for _, msg in got] == pytest.approx(stamps)
    np.testing.assert_array_equal(skeletons_from_cloud(got[7][1]).keypoints,
                                  skeletons_from_cloud(recorded[7][1]).keypoints)
    assert got[-1][0] - got[0][0] == pytest.approx(log_span / 2, abs=0.25)
    # The replayer offers each topic the QoS its recorded publishers offered.
    with open_bag(bag) as b:
        replayer = ReplayerNode(b, list(b.topics), context=ros_context,
                                namespace=f'check_{storage}')
        try:
            offered = {t: replayer.get_publishers_info_by_topic(t)[0].qos_profile.reliability
                       for t in b.topics}
        finally:
            replayer.destroy_node()
    assert offered == {f'{ns}/skeletons': ReliabilityPolicy.RELIABLE,
                       f'{ns}/objects': ReliabilityPolicy.BEST_EFFORT}


def test_a_recorder_killed_mid_stream_keeps_what_it_had_synced(ros_context, tools, tmp_path):
    """A kill -9 of record costs at most its last chunk: >= 90 % of what came before survives."""
    ns = '/kill9'
    node = rclpy.create_node('kill9', context=ros_context)
    pub = node.create_publisher(PointCloud2, f'{ns}/skeletons', RELIABLE)
    spin = SpinThread(node)
    bag = tmp_path / 'killed.mcap'
    published, stop = [], threading.Event()

    def camera():  # 50 Hz until the test ends, through the kill
        rng = np.random.default_rng(0)
        while not stop.is_set():
            stamp = 1000.0 + 0.02 * len(published)
            pub.publish(skeleton_msg(stamp, rng=rng))
            published.append(stamp)
            stop.wait(0.02)
    thread = threading.Thread(target=camera)
    try:
        rec = tools('record', '--out', bag, '--topics', f'{ns}/skeletons')
        assert wait_until(lambda: pub.get_subscription_count() == 1, timeout=30), rec.proc.poll()
        thread.start()
        assert wait_until(lambda: len(published) >= 450, timeout=120)
        before = len(published)
        rec.proc.kill()
        assert rec.proc.wait(timeout=10) == -signal.SIGKILL
        assert wait_until(lambda: len(published) >= before + 10)  # mid-stream: it goes on
    finally:
        stop.set()
        if thread.is_alive():
            thread.join()
        spin.stop()
        node.destroy_node()
    with open_bag(bag) as b:
        assert b.recovered and 'recovered a recording cut off' in b.recovered
        got = [skeletons_from_cloud(msg).stamp for _, msg in b.decoded()]
    assert len(got) >= 0.9 * before, (len(got), before)
    assert got == pytest.approx(published[:len(got)])  # the stream's beginning, in order


def test_record_warns_at_once_about_a_topic_nobody_publishes(ros_context, tools, tmp_path):
    node = rclpy.create_node('typo', context=ros_context)
    pub = node.create_publisher(PointCloud2, '/typo/skeletons', RELIABLE)
    spin = SpinThread(node)
    try:
        rec = tools('record', '--out', tmp_path / 'typo.mcap', '--topics', '/typo/skeletonz',
                    '/typo/skeletons', '--duration', '4')
        assert wait_until(lambda: pub.get_subscription_count() == 1, timeout=30), rec.proc.poll()
        assert rec.stop(signum=None, timeout=60) == 0, rec.err
        # What the warning names: the nearest topics the recorder's graph shows a publisher on.
        recorder = RecorderNode(BagWriter(tmp_path / 'probe.mcap'), ['/typo/skeletonz'],
                                context=ros_context)
        try:
            assert wait_until(lambda: recorder.count_publishers('/typo/skeletons') == 1)
            logged = []
            recorder.get_logger().warning = logged.append
            recorder.warn_missing()
        finally:
            recorder.destroy_node()
    finally:
        spin.stop()
        node.destroy_node()
    lines = rec.err.splitlines()
    warns = [i for i, line in enumerate(lines) if 'WARN' in line and 'skeletonz' in line]
    assert len(warns) == 1, rec.err
    assert 'no publisher on /typo/skeletonz after 2 s' in lines[warns[0]]
    end = next(i for i, line in enumerate(lines) if 'never saw a publisher' in line)
    assert warns[0] < end  # said while recording, not only at the end
    assert logged == ['no publisher on /typo/skeletonz after 2 s (nearest topics with a '
                      'publisher: /typo/skeletons); still waiting for one']


# A warm model: a cold first window can take longer than a stride on a loaded machine and the
# tick after it is skipped as busy.
PARAMS = {'stride_sec': 0.5, 'window_sec': 1.0, 'min_frames': 5, 'qos': 'reliable',
          'num_threads': 1, 'warmup': True, 'smoothing_windows': 3}


@pytest.fixture(scope='module')
def demo(tmp_path_factory):
    path = tmp_path_factory.mktemp('demo') / 'demo.mcap'
    demo_bag.make_demo_bag(path, seconds=4.0, seed=1)
    return path


class SimCell:
    """A sim-time recognizer in namespace ``name`` plus a collector of its results."""

    def __init__(self, context, checkpoint, name, **params):
        overrides = [Parameter(k, value=v) for k, v in dict(PARAMS, **params).items()]
        overrides += [Parameter('model_path', value=str(checkpoint)),
                      Parameter('use_sim_time', value=True)]
        self.node = RecognizerNode(context=context, namespace=name,
                                   parameter_overrides=overrides)
        self.client = rclpy.create_node(f'{name}_client', namespace=name, context=context)
        self.results = ResultCollector(self.client)
        self.spin = SpinThread(self.node, self.client)
        assert wait_until(self.results.matched)

    def settled(self):
        """Return the results once every window cut has been published and received."""
        assert wait_until(lambda: self.node.worker.idle()
                          and len(self.results.snapshot()) == self.node.inputs.windows)
        return self.results.snapshot()

    def close(self):
        self.spin.stop()
        self.client.destroy_node()
        self.node.destroy_node()


@pytest.fixture(scope='module')
def scripted_task(small_checkpoint, tmp_path_factory):
    """Return a task model file for the small checkpoint: action 0 -> 1 -> ... -> 4 -> 0."""
    from skobj_ros.core.task_model import fit, save
    names = [f'action {i}' for i in range(5)]
    script = [(2.0 * k, 2.0 * k + 1.5 + 0.25 * (k % 3), names[k % 5]) for k in range(20)]
    path = tmp_path_factory.mktemp('task') / 'scripted.task.json'
    save(path, fit([script], names))
    return path


@pytest.fixture
def sim_cell(ros_context, small_checkpoint, scripted_task, request):
    cell = SimCell(ros_context, small_checkpoint, f'sim_{request.node.name[5:20]}',
                   task_model_path=str(scripted_task))
    yield cell
    cell.close()


def replay_args(bag, ns, *extra):
    return ('replay', bag, '--clock', '--wait-for-subscribers', '20',
            '--topics', '/skeletons', '/objects', '--remap', f'/skeletons:=/{ns}/skeletons',
            '--remap', f'/objects:=/{ns}/objects', *extra)


def test_replay_with_clock_gives_the_windows_of_infer_bag(sim_cell, tools, demo,
                                                          small_checkpoint, scripted_task):
    ns = sim_cell.node.get_namespace().strip('/')
    play = tools(*replay_args(demo, ns))
    assert play.stop(signum=None, timeout=60) == 0, play.err
    online = sim_cell.settled()
    params = offline.resolve_params(dict(PARAMS, model_path=str(small_checkpoint),
                                         task_model_path=str(scripted_task)))
    with open_bag(demo) as bag:
        report = offline.infer_bag(bag, offline.build_recognizer(params))
    offline_by_stamp = {r['stamp']: r for r in report.results}
    # 4 s at a 0.5 s stride, the first tick's half window skipped (min_window_fill): 6 windows
    # online (the clock stops at the last frame), one more offline (the tick after it); a
    # busy or late tick could only remove online windows.
    assert len(report.results) == 7 and len(online) >= 4, [r['stamp'] for r in online]
    for r in online:
        o = offline_by_stamp[r['stamp']]
        assert (r['label'], r['window_start'], r['frames'], r['object_frames']) == (
            o['label'], o['window_start'], o['frames'], o['object_frames'])
        assert max(abs(r['scores'][k] - o['scores'][k]) for k in o['scores']) < 1e-5
    # Smoothing is the core's, so both smooth alike: wherever online had the windows the
    # decision reads (the default task filter: all since the start; k-window modes: the last
    # three), the smoothed decision agrees (and is what `action` carried).
    task = params['smoothing_mode'] == 'task'
    offline_stamps = [o['stamp'] for o in report.results]
    online_stamps = {r['stamp'] for r in online}
    compared = 0
    for r in online:
        j = offline_stamps.index(r['stamp'])
        if all(s in online_stamps for s in offline_stamps[0 if task else max(0, j - 2):j + 1]):
            o = report.results[j]
            assert (r['smoothed_label'], r['smoothing_windows']) == (
                o['smoothed_label'], o['smoothing_windows']) == (
                o['smoothed_label'], j + 1 if task else min(3, j + 1))
            assert abs(r['smoothed_score'] - o['smoothed_score']) < 1e-5
            # what comes next is the core's too: the same next actions and countdown
            assert r['next_source'] == o['next_source'] == 'task_model'
            assert [n['label'] for n in r['next_actions']] == [
                n['label'] for n in o['next_actions']]
            assert r['smoothed_label'] not in [n['label'] for n in r['next_actions']]
            assert abs(r['next_in_s'] - o['next_in_s']) < 1e-3
            assert r['pace'] == o['pace']  # the worker's pace: the same finished actions
            compared += 1
    assert compared >= 3
    assert sim_cell.results.labels[:len(online)] == [r['smoothed_label'] for r in online]


def test_loop_jumps_the_clock_back_and_the_recognizer_keeps_going(sim_cell, tools, demo,
                                                                  small_checkpoint):
    ns = sim_cell.node.get_namespace().strip('/')
    params = offline.resolve_params(dict(PARAMS, model_path=str(small_checkpoint)))
    with open_bag(demo) as bag:
        # infer-bag also cuts the tick after the last message; online the clock stops before it
        last_window = offline.infer_bag(bag, offline.build_recognizer(params)).results[-2]
    play = tools(*replay_args(demo, ns, '--loop', '--rate', '2'))

    def after_jump():
        stamps = [r['stamp'] for r in sim_cell.results.snapshot()]
        jumps = [i for i in range(1, len(stamps)) if stamps[i] < stamps[i - 1]]
        return jumps and len(stamps) - jumps[0] >= 7
    assert wait_until(after_jump, timeout=40), [r['stamp'] for r in sim_cell.results.results]
    assert play.stop(signal.SIGINT) == 0, play.err
    # Interrupted in a later pass: it says how far it got, not "replayed".
    got = re.search(r'replay interrupted: \S+ played to (\d+\.\d) s of (\d+\.\d) s \(pass '
                    r'(\d+)\)', play.err)
    assert got and float(got[1]) <= float(got[2]) and int(got[3]) >= 2, play.err
    assert 'replayed' not in play.err
    results = sim_cell.settled()
    stamps = [r['stamp'] for r in results]
    jumps = [i for i in range(1, len(stamps)) if stamps[i] < stamps[i - 1]] + [len(stamps)]
    first = {r['stamp']: r for r in results[:jumps[0]]}
    second = results[jumps[0]:jumps[1]]
    # The second pass repeats the first one's windows: window, buffers and timer restart.
    assert len(second) >= 5 and np.all(np.diff([r['stamp'] for r in second]) > 0)
    # ... to the end of the bag: ticks stay on the stride grid after the jump (rclpy re-arms a
    # sim-time timer one period after a backwards jump, which would cut each window late and
    # lose the pass's last one).
    assert second[-1]['stamp'] == last_window['stamp'], [r['stamp'] for r in results]
    matched = [(first[r['stamp']], r) for r in second if r['stamp'] in first]
    assert len(matched) >= 4
    for a, b in matched:
        assert (a['label'], a['frames'], a['window_start']) == (
            b['label'], b['frames'], b['window_start'])
        assert max(abs(a['scores'][k] - b['scores'][k]) for k in a['scores']) < 1e-5
    assert sim_cell.node.inputs.skipped['error'] == 0


def test_a_grid_point_the_clock_passes_before_its_frames_arrive_waits_for_them(
        sim_cell, ros_context):
    # On a loaded machine the tick that sees /clock pass a grid point can run before the
    # callbacks of the frames stamped just before it (another topic): the window must still
    # hold them, as infer-bag's does, or replays of one bag cut different windows.
    ns = sim_cell.node.get_namespace()
    node = rclpy.create_node('clock_first', context=ros_context)
    pub_clock = node.create_publisher(Clock, '/clock', RELIABLE)
    pub_sk = node.create_publisher(PointCloud2, f'{ns}/skeletons', RELIABLE)
    pub_obj = node.create_publisher(PointCloud2, f'{ns}/objects', RELIABLE)
    spin = SpinThread(node)
    rng = np.random.default_rng(0)

    def clock_to(t):
        pub_clock.publish(Clock(clock=Time(sec=int(t), nanosec=round((t % 1) * 1e9))))
        assert wait_until(lambda: sim_cell.node.get_clock().now().nanoseconds * 1e-9
                          >= t - 1e-6)

    def frame(t):
        pub_sk.publish(skeleton_msg(t, rng=rng))
        pub_obj.publish(objects_msg(t, rng=rng))
        assert wait_until(lambda: sim_cell.node.core.window.newest_stamp == pytest.approx(t)
                          and sim_cell.node.core.sync.newest_stamp == pytest.approx(t))

    try:
        assert wait_until(lambda: pub_sk.get_subscription_count() == 1
                          and pub_obj.get_subscription_count() == 1, timeout=20)
        stamps = 1000.0 + 0.04 * np.arange(39)  # 1000.00 .. 1001.52
        for t in stamps[:-3]:  # up to 1001.40, each frame before the clock reaches it
            frame(t)
            clock_to(t + 0.02)
        clock_to(1001.53)  # past 1001.5 while its last two frames are still on their way
        for t in stamps[-3:]:
            frame(t)
        clock_to(1001.56)
        results = sim_cell.settled()
        ends = [r['stamp'] for r in results]
        assert len(ends) >= 2, ends
        assert ends[-1] == pytest.approx(1001.48), ends  # not 1001.40: the window waited
        assert results[-1]['frames'] == results[-2]['frames'] == 26
        assert results[-1]['object_frames'] == 26
    finally:
        spin.stop()
        node.destroy_node()
