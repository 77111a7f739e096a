"""
Reliability of the recognizer node: clock jumps, silent streams, model files, memory, lifecycle.

Most tests call the node's callbacks and its stride-timer callback directly
(the code path the executor runs) with a fake steady clock, so time-based
behaviour is checked without waiting for it.  Start-up refusals run the
real ``main`` in-process and, for a few, as OS processes; the soak's message
count is ``SKOBJ_SOAK_MESSAGES`` (CI default 20000; docs/performance.md reports a
100000-message run).
"""

import gc
import json
import os
from pathlib import Path
import pickle
import re
import signal
import subprocess
import sys
import threading
import time
import zipfile

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosharness import skeleton_msg, SpinThread, wait_until
import safetensors.torch
from skobj_ros.messages.clouds import _LAYOUT_CACHE, objects_to_cloud, REASONS
from skobj_ros.networks.checkpoint import METADATA_KEY, read_checkpoint_meta
from skobj_ros.nodes import recognizer_node
from skobj_ros.nodes.recognizer_node import RecognizerNode

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent
SOAK_MESSAGES = int(os.environ.get('SKOBJ_SOAK_MESSAGES', '20000'))


class FakeClock:
    """Stands in for the node's steady clock; tests move it by hand."""

    def __init__(self, t=5000.0):
        self.t = t

    def __call__(self):
        return self.t


class LogRecorder:
    """Replaces a node's logger and keeps every call (level, text)."""

    def __init__(self):
        self.lines = []

    def _log(self, level, text):
        self.lines.append((level, text))

    def debug(self, text, **_):
        self._log('debug', text)

    def info(self, text, **_):
        self._log('info', text)

    def warning(self, text, **_):
        self._log('warning', text)

    def error(self, text, **_):
        self._log('error', text)

    def having(self, level, words):
        return [t for lvl, t in self.lines if lvl == level and words in t]


class Sink:
    """Stands in for a publisher and keeps what the node publishes."""

    def __init__(self):
        self.messages = []

    def publish(self, msg):
        self.messages.append(msg)


@pytest.fixture
def make_node(ros_context, small_checkpoint, request):
    made = []

    def make(**params):
        # These tests drive the callbacks by hand on a fake clock, while the (unspun) stride
        # timer keeps real time: early cuts would come at random, so they are off but where
        # a test turns them on. They feed a few frames at a time: a window from the first
        # frames on (min_window_fill 0; test_recognizer checks the fill rule).
        params = {'model_path': str(small_checkpoint), 'stride_sec': 0.2, 'window_sec': 1.0,
                  'min_frames': 5, 'warmup': False, 'object_timeout_sec': 0.5,
                  'early_cut': False, 'min_window_fill': 0.0, **params}
        node = RecognizerNode(
            context=ros_context, namespace=f'rel_{request.node.name[5:30]}_{len(made)}',
            parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        made.append(node)
        node.clock = FakeClock()
        node.steady = node.clock
        node.log = LogRecorder()
        node.get_logger = lambda: node.log
        node.publishers_by_camera[''] = (Sink(), Sink())  # (action, action_result)
        return node
    yield make
    for node in made:
        node.destroy_node()


def tick(node):
    """Run the stride timer's callback once and wait until its window (if any) is published."""
    node.on_timer()
    assert wait_until(node.worker.idle)


def results(node):
    return [json.loads(m.data) for m in node.publishers_by_camera[''][1].messages]


def skeletons(stamp, x):
    """One person centred at ``x`` (a marker: every joint lies within 60 px of it)."""
    return skeleton_msg(stamp, center=(x, 500.0))


def objects(stamp, x, cls=0):
    return objects_to_cloud([[x, 520.0]], [0.9], [cls], stamp)


def feed(node, stamp, x, obj_x=None, objects_first=False):
    """Deliver one camera frame: skeletons at ``x`` and (optionally) an object at ``obj_x``."""
    node.clock.t += 1 / 30
    if obj_x is not None and objects_first:
        node.on_objects(objects(stamp, obj_x))
    node.on_skeletons(skeletons(stamp, x))
    if obj_x is not None and not objects_first:
        node.on_objects(objects(stamp, obj_x))


def window_xs(node):
    """Return the x of every joint (score > 0) and object (score > 0) of a fresh snapshot."""
    snap, why = node.core.snapshot()
    assert snap is not None, why
    clip = snap.clip
    joints = clip['keypoint'][..., 0][clip['keypoint_score'] > 0]
    objs = clip['object_xy'][..., 0][clip['object_score'] > 0]
    return snap, joints, objs


# --- clock and time -------------------------------------------------------------------------

@pytest.mark.parametrize('objects_first', [False, True])
def test_stamps_going_back_reset_the_window_once_and_log_it(make_node, objects_first):
    node = make_node()
    for i in range(45):  # first pass: skeletons near x=300, objects at x=310
        feed(node, 1000 + i / 30, 300.0, 310.0, objects_first)
    _, joints, objs = window_xs(node)
    assert np.all(np.abs(joints - 300) < 60) and np.all(objs == 310)
    for i in range(45):  # the bag loops: the same stamps again, now near x=1300 / 1310
        feed(node, 1000 + i / 30, 1300.0, 1310.0, objects_first)
        if i == 9:
            assert len(node.core.window) == 10  # only the new pass
    assert node.inputs.resets['skeletons/backwards'] == 1
    assert node.inputs.resets['objects/backwards'] == (1 if objects_first else 0)
    logged = node.log.having('info', 'stamps went back')
    assert len(logged) == 1 + objects_first
    assert sum('window reset' in line for line in logged) == 1
    snap, joints, objs = window_xs(node)
    # Nothing of the first pass survives: not its frames, not its objects.
    assert np.all(np.abs(joints - 1300) < 60)
    assert objs.size and np.all(objs == 1310)
    assert snap.object_frames == snap.frames
    assert all(f.stamp <= 1000 + 44 / 30 + 1e-9 for f in node.core.window.frames())


def test_gap_longer_than_the_window_empties_it(make_node):
    node = make_node(window_sec=1.0)
    for i in range(30):
        feed(node, 2000 + i / 30, 300.0)
    tick(node)
    assert node.inputs.windows == 1
    for i in range(6):  # the detector comes back 9 s later
        feed(node, 2010 + i / 30, 1300.0)
        if i == 0:
            assert len(node.core.window) == 1
            assert node.inputs.resets['skeletons/gap'] == 1
            tick(node)  # one fresh frame only: no window of old ones
            assert node.inputs.skipped['too_few_frames'] == 1 and node.inputs.windows == 1
    tick(node)
    assert node.inputs.windows == 2
    last = results(node)[-1]
    assert last['window_start'] >= 2010 and last['frames'] == 6


def test_no_label_without_fresh_skeletons(make_node):
    node = make_node()
    for i in range(60):
        feed(node, 3000 + i / 30, 300.0, 310.0)
        if i % 6 == 5:
            tick(node)
    published = len(node.publishers_by_camera[''][0].messages)
    assert published == node.inputs.windows >= 8
    for i in range(60, 120):  # skeleton detector stops, objects keep coming
        node.on_objects(objects(3000 + i / 30, 310.0))
        node.clock.t += 1 / 30
        if i % 6 == 5:
            tick(node)
    assert len(node.publishers_by_camera[''][0].messages) == published == node.inputs.windows
    assert node.inputs.skipped['no_fresh_skeletons'] == 10


def test_stamps_far_ahead_of_the_clock_are_rejected_and_zero_is_a_time(make_node):
    node = make_node()
    now = time.time()
    for i in range(10):
        feed(node, now + i / 30, 300.0)
    held = node.core.window.frames()
    node.on_skeletons(skeletons(now + 3600, 300.0))  # a producer with a broken clock
    node.on_objects(objects(now + 3600, 310.0))
    assert node.inputs.rejected[('skeletons', 'stamp')] == 1
    assert node.inputs.rejected[('objects', 'stamp')] == 1
    assert node.core.window.frames() == held and len(node.core.sync) == 0
    assert any('ahead of the node clock' in t for _, t in node.log.lines)
    node.on_skeletons(skeletons(0.0, 300.0))  # stamp zero is a time (sim time starts there)
    assert node.inputs.received['skeletons'] == 11
    assert node.inputs.resets['skeletons/backwards'] == 1


# --- silent object stream -------------------------------------------------------------------

def object_channels(node, snap):
    imgs = node.core.pipeline(dict(snap.clip))['imgs']
    return float(imgs[len(node.core.meta.joint_names):].max())


def test_silent_object_stream_warns_once_per_episode_and_recovers(make_node):
    node = make_node(object_timeout_sec=0.5, window_sec=1.0)
    stamp = 4000.0

    def run(seconds, with_objects):
        nonlocal stamp
        for i in range(int(seconds * 30)):
            feed(node, stamp, 300.0, 310.0 if with_objects else None)
            stamp += 1 / 30
            if i % 6 == 5:
                tick(node)

    run(1.0, True)
    assert results(node)[-1]['object_frames'] > 0
    run(2.0, False)  # objects stop: skeleton-only recognition goes on
    warnings = node.log.having('warning', 'object stream silent')
    assert len(warnings) == 1 and node.inputs.silent_episodes == 1
    silent = results(node)[-3:]
    assert all(r['object_frames'] == 0 for r in silent)
    assert node.inputs.windows == len(results(node)) >= 13
    run(1 / 30, False)  # one frame newer than the last window
    snap, _, _ = window_xs(node)
    assert object_channels(node, snap) == 0.0

    run(0.5, True)  # objects are back, and so are the object channels
    assert node.log.having('info', 'object stream is back')
    assert results(node)[-1]['object_frames'] > 0
    run(1 / 30, True)
    snap, _, _ = window_xs(node)
    assert object_channels(node, snap) > 0.5

    run(1.5, False)  # a second episode warns again, once
    assert len(node.log.having('warning', 'object stream silent')) == 2
    assert node.inputs.silent_episodes == 2


def test_a_window_goes_out_when_its_last_frame_is_in_not_at_the_next_tick(make_node):
    node = make_node(early_cut=True)
    until_tick = {'s': 0.5}
    node.timer.time_until_next_call = lambda: int(until_tick['s'] * 1e9)
    stamp = 100.0
    for i in range(10):  # the next tick is further away than the next frame: nothing yet
        feed(node, stamp + i / 30, 300.0, 310.0)
    assert node.inputs.windows == 0 and not node.scheduler.early_pending
    until_tick['s'] = 0.01  # now the tick comes before the next frame would
    node.clock.t += 1 / 30
    node.on_skeletons(skeletons(stamp + 10 / 30, 300.0))
    assert not node.scheduler.early_pending  # its objects are not in yet: the window waits
    node.on_objects(objects(stamp + 10 / 30, 310.0))
    assert wait_until(node.worker.idle) and node.inputs.windows == 1
    r = results(node)[-1]
    assert r['stamp'] == pytest.approx(stamp + 10 / 30) and r['object_frames'] == r['frames']
    node.on_timer()  # the tick whose window that was: passes, counts nothing
    assert node.inputs.windows == 1 and not node.inputs.skipped
    assert not node.scheduler.early_pending
    until_tick['s'] = -0.05  # an overdue tick is about to run: it cuts, as without early cuts
    feed(node, stamp + 11 / 30, 300.0, 310.0)
    assert not node.scheduler.early_pending
    tick(node)
    assert node.inputs.windows == 2
    node.set_parameters([Parameter('early_cut', value=False)])  # off: the tick cuts
    until_tick['s'] = 0.01
    feed(node, stamp + 12 / 30, 300.0, 310.0)
    assert not node.scheduler.early_pending and node.inputs.windows == 2
    tick(node)
    assert node.inputs.windows == 3


# --- runtime parameters ---------------------------------------------------------------------

def test_rejected_runtime_parameters_keep_the_old_value_and_say_why(make_node):
    node = make_node()
    period = node.timer.timer_period_ns
    config = dict(vars(node.core.config))
    cases = [
        ([Parameter('stride_sec', value=-1.0)], 'stride_sec'),
        ([Parameter('window_sec', value='long')], "expected 'Type.DOUBLE'"),  # rclpy's words
        ([Parameter('object_mode', value='nearest')], 'object_mode'),
        ([Parameter('model_path', value='/tmp/other.safetensors')], 'model_path'),
        ([Parameter('expected_classes', value=['a'])], 'expected_classes'),
        ([Parameter('max_persons', value=0)], 'max_persons'),
    ]
    for params, words in cases:
        result = node.set_parameters_atomically(params)
        assert not result.successful, words
        assert words in result.reason, result.reason
    # One bad value in an atomic change rejects the good one with it.
    result = node.set_parameters_atomically([Parameter('window_sec', value=1.5),
                                             Parameter('min_frames', value=0)])
    assert not result.successful and 'min_frames' in result.reason
    assert node.get_parameter('window_sec').value == 1.0
    assert node.get_parameter('stride_sec').value == 0.2
    assert vars(node.core.config) == config
    assert node.timer.timer_period_ns == period
    # An accepted change takes effect at once.
    assert node.set_parameters([Parameter('max_stamp_ahead_sec', value=5.0)])[0].successful
    node.on_skeletons(skeletons(time.time() + 10, 300.0))
    assert node.inputs.rejected[('skeletons', 'stamp')] == 1


# --- model files ----------------------------------------------------------------------------

class Plant:
    """Unpickling this creates ``path``: proof that something was unpickled."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, 'w'))


def model_cases(tmp_path, checkpoint):
    """Return {case: (model path, extra ros args, words the one line must contain)}."""
    good = Path(checkpoint)
    data = good.read_bytes()
    meta = read_checkpoint_meta(good)[0].to_dict()
    tensors = safetensors.torch.load_file(str(good))
    marker = tmp_path / 'UNPICKLED'
    payload = pickle.dumps({'state_dict': Plant(marker)})

    def write(name, content):
        path = tmp_path / name
        path.write_bytes(content)
        return path

    def with_meta(name, tensors, **changes):
        path = tmp_path / name
        safetensors.torch.save_file(tensors, str(path), metadata={
            METADATA_KEY: json.dumps({**meta, **changes})})
        return path

    first = next(k for k, v in tensors.items() if v.dim() == 5)  # a convolution kernel
    reshaped = dict(tensors, **{first: tensors[first][..., :1].clone()})
    archive = tmp_path / 'model.pt'
    with zipfile.ZipFile(archive, 'w') as z:
        z.writestr('archive/data.pkl', payload)
        z.writestr('archive/version', '3\n')
    return marker, {
        'missing': (tmp_path / 'absent.safetensors', [], ['not found']),
        'empty': (write('empty.safetensors', b''), [], ['empty']),
        'truncated': (write('cut.safetensors', data[:len(data) // 2]), [], ['truncated']),
        'tensor_shape': (with_meta('shape.safetensors', reshaped), [],
                         [repr(first), 'has shape']),
        'num_classes': (with_meta('classes.safetensors', tensors,
                                  class_names=meta['class_names'] + ['extra']), [],
                        ['6 classes']),
        'num_channels': (with_meta('channels.safetensors', tensors, modality='skeleton',
                                   in_channels=17), [], ['17 input channels']),
        'expected_classes': (good, ['-p', 'expected_classes:=[pick, place]'],
                             ['class_names', 'expected_classes', "'pick'"]),
        'expected_object_classes': (good, ['-p', 'expected_object_classes:=[leg, top]'],
                                    ['object_classes', 'expected_object_classes']),
        'pickle_renamed': (write('model.safetensors', payload), [], ['pickle']),
        'torch_zip': (archive, [], ['.pt', 'pickle']),
        'pth_pickle': (write('model.pth', payload), [], ['.pth', 'pickle']),
        'directory': (tmp_path, [], ['directory']),
    }


def test_bad_model_files_refuse_to_start_in_one_line_and_nothing_is_unpickled(
        ros_context, tmp_path, small_checkpoint, capfd):
    marker, cases = model_cases(tmp_path, small_checkpoint)
    for case, (path, extra, words) in cases.items():
        rc = recognizer_node.main(['recognizer', '--ros-args', '-r', f'__ns:=/model_{case}',
                                   '-p', f'model_path:={path}', *extra])
        err = capfd.readouterr().err
        lines = [line for line in err.splitlines() if line.strip()]
        assert rc == 2, (case, err)
        assert len(lines) == 1 and lines[0].startswith('recognizer: cannot start: '), (case, err)
        for word in words:
            assert word in lines[0], (case, lines[0])
    assert not marker.exists()
    # A good file whose metadata matches the expectations starts: the checks refuse only lies.
    meta = read_checkpoint_meta(small_checkpoint)[0]
    node = RecognizerNode(context=ros_context, namespace='model_ok', parameter_overrides=[
        Parameter('model_path', value=str(small_checkpoint)), Parameter('warmup', value=False),
        Parameter('expected_classes', value=list(meta.class_names)),
        Parameter('expected_object_classes', value=list(meta.object_classes))])
    node.destroy_node()


def child_env(offset):
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(100 + (os.getpid() + offset) % 100)  # one domain per child
    return env


def start(ros_args, offset):
    cmd = [sys.executable, '-m', 'skobj_ros', 'recognizer', '--ros-args', *ros_args]
    return subprocess.Popen(cmd, cwd=ROOT, env=child_env(offset), stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_bad_model_processes_exit_nonzero_without_traceback(tmp_path, small_checkpoint):
    marker, cases = model_cases(tmp_path, small_checkpoint)
    chosen = ('pth_pickle', 'pickle_renamed', 'num_channels', 'expected_classes')
    procs = {case: start(['-p', f'model_path:={cases[case][0]}', *cases[case][1]], i)
             for i, case in enumerate(chosen)}
    for case, proc in procs.items():
        _, err = proc.communicate(timeout=120)
        lines = [line for line in err.splitlines() if line.strip()]
        assert proc.returncode == 2, (case, err)
        assert 'Traceback' not in err and len(lines) == 1, (case, err)
        assert all(word in lines[0] for word in cases[case][2]), (case, lines[0])
    assert not marker.exists()


# --- lifecycle ------------------------------------------------------------------------------

class StderrReader:
    """Read a child's stderr in a thread; ``ready`` is set once start-up has finished."""

    READY = re.compile(r'\]: model .* backend ')

    def __init__(self, proc):
        self.lines = []
        self.ready = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(proc,), daemon=True)
        self._thread.start()

    def _run(self, proc):
        for line in proc.stderr:
            self.lines.append(line)
            if self.READY.search(line):
                self.ready.set()

    def text(self):
        self._thread.join(timeout=10)
        return ''.join(self.lines)


def test_sigint_and_sigterm_stop_the_process_cleanly_without_traceback(small_checkpoint):
    sigs = (signal.SIGINT, signal.SIGTERM)
    procs = [start(['-p', f'model_path:={small_checkpoint}', '-p', 'stride_sec:=0.05'], 50 + i)
             for i in range(len(sigs))]
    readers = [StderrReader(p) for p in procs]
    try:
        for sig, proc, reader in zip(sigs, procs, readers):
            assert reader.ready.wait(60), reader.text()
        stopped = []
        for sig, proc in zip(sigs, procs):
            t = time.monotonic()
            proc.send_signal(sig)
            proc.wait(timeout=30)
            stopped.append(time.monotonic() - t)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    for sig, proc, reader, took in zip(sigs, procs, readers, stopped):
        err = reader.text()
        assert proc.returncode == 0, (sig, err)
        assert 'Traceback' not in err, err
    print('stop seconds', {s.name: round(t, 3) for s, t in zip(sigs, stopped)})


# --- bounded resources ----------------------------------------------------------------------

def rss_bytes():
    with open('/proc/self/statm') as f:
        return int(f.read().split()[1]) * os.sysconf('SC_PAGE_SIZE')


def soak_pool(rng):
    """Pre-built messages (stamps are rewritten per use): good, bad, varied layouts."""
    good_sk = [skeleton_msg(1.0, center=(400.0 + 50 * k, 500.0), persons=1 + k % 3, rng=rng)
               for k in range(8)]
    good_obj = [objects_to_cloud(rng.uniform((700, 400), (1100, 700), (n, 2)),
                                 rng.uniform(0.2, 1, n), rng.integers(0, 7, n), 1.0)
                for n in (0, 1, 3, 6)]
    bad_sk = []
    for k in range(4):
        m = skeleton_msg(1.0, rng=rng)
        if k == 0:
            m.data = bytes(m.data[:-5])  # truncated
        elif k == 1:
            m.fields = m.fields[1:]  # missing field
        elif k == 2:
            m.point_step += 3  # layout
            m.row_step = m.point_step * m.width
        else:
            m.is_bigendian = True  # everything decodes as garbage
        bad_sk.append(m)
    bad_obj = [objects_to_cloud([[900, 500]], [1.5], [0], 1.0),
               objects_to_cloud([[900, 500]], [0.5], [12], 1.0),
               objects_to_cloud([[np.nan, 500]], [0.5], [1], 1.0)]
    return good_sk, good_obj, bad_sk, bad_obj


def test_soak_keeps_memory_and_every_queue_bounded(ros_context, small_checkpoint):
    node = RecognizerNode(context=ros_context, namespace='soak', parameter_overrides=[
        Parameter('model_path', value=str(small_checkpoint)), Parameter('stride_sec', value=0.1),
        Parameter('window_sec', value=2.0), Parameter('min_frames', value=8)])
    spin = SpinThread(node)  # stride timer, inference thread and diagnostics all running
    good_sk, good_obj, bad_sk, bad_obj = soak_pool(np.random.default_rng(0))
    n = SOAK_MESSAGES
    warmup = max(n // 5, 10000)  # long enough to fill the window and object buffers
    base = time.time() - n * 0.001
    expect = {'skeletons': 0, 'objects': 0, 'bad': 0}
    rss = []
    try:
        t0 = time.perf_counter()
        for i in range(n):
            # 1 kHz of stamps: more frames than the window and the object buffer may hold.
            stamp = base + i * 0.001
            kind = i % 10
            if kind < 5:
                msg, call, key = good_sk[i % 8], node.on_skeletons, 'skeletons'
            elif kind < 8:
                msg, call, key = good_obj[i % 4], node.on_objects, 'objects'
            elif kind == 8:
                msg, call, key = bad_sk[i % 4], node.on_skeletons, 'bad'
            else:
                msg, call, key = bad_obj[i % 3], node.on_objects, 'bad'
            msg.header.stamp.sec = int(stamp)
            msg.header.stamp.nanosec = int((stamp % 1) * 1e9)
            call(msg)
            expect[key] += 1
            if i + 1 == warmup:
                gc.collect()
                rss.append(rss_bytes())
                t_warm = time.perf_counter()
        elapsed = time.perf_counter() - t0
        rate = (n - warmup) / (time.perf_counter() - t_warm)
        gc.collect()
        rss.append(rss_bytes())
    finally:
        spin.stop()
    try:
        assert wait_until(lambda: node.worker.idle() and node.worker.queued() == 0)
        growth = (rss[1] - rss[0]) / rss[0]
        report = {'messages': n, 'warmup': warmup, 'seconds': round(elapsed, 2),
                  'messages_per_s': round(rate), 'rss_after_warmup_mb': round(rss[0] / 2**20, 1),
                  'rss_end_mb': round(rss[1] / 2**20, 1), 'growth_pct': round(100 * growth, 2),
                  'windows': node.inputs.windows, 'skipped': dict(node.inputs.skipped),
                  'window_frames': len(node.core.window), 'sync_messages': len(node.core.sync)}
        print('soak', json.dumps(report))
        assert growth < 0.05, report
        assert node.inputs.received['skeletons'] == expect['skeletons']
        assert node.inputs.received['objects'] == expect['objects']
        assert sum(node.inputs.rejected.values()) == expect['bad']
        assert not any(reason == 'internal' for _, reason in node.inputs.rejected)
        assert node.inputs.windows >= 5  # inference really ran during the soak
        # Every buffer sits at (not beyond) its bound.
        assert len(node.core.window) == node.core.window.max_frames == 512
        assert len(node.core.sync) == node.core.sync.max_messages == 2048
        assert node.worker.capacity == 1
        assert len(node.diagnostics.inference) <= node.diagnostics.inference.size == 200
        assert len(_LAYOUT_CACHE) <= 64
        assert len(node.inputs.rejected) <= 2 * (len(REASONS) + 1)
        skeletons, objects = node.subscriptions_by_camera['']
        assert skeletons.qos_profile.depth == objects.qos_profile.depth == 100
    finally:
        node.destroy_node()
