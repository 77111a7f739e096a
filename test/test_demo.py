"""The README's main command, `python -m skobj_ros demo`, end to end over DDS (shortened)."""

import os
from pathlib import Path
import re
import subprocess
import sys

import pytest
from skobj_ros.networks.checkpoint import read_checkpoint_meta
from skobj_ros.paths import default_model_path
from skobj_ros.tools.demo import label_at_end, next_text, stream_summary

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent


def test_a_window_is_scored_by_the_action_at_its_end_as_on_every_stream():
    truth = [(0.0, 'a'), (0.1, 'a'), (0.2, 'b'), (0.3, 'b'), (0.4, 'b'), (1.0, 'c'), (1.4, 'c')]
    results = [{'stamp': 0.15, 'label': 'a', 'smoothed_label': 'a'},
               {'stamp': 0.25, 'label': 'b', 'smoothed_label': 'a'},  # b began at 0.2
               {'stamp': 0.75, 'label': 'b', 'smoothed_label': 'b'},
               {'stamp': 1.25, 'label': 'b', 'smoothed_label': 'b'}]
    assert label_at_end(truth, results) == [('a', 'a'), ('b', 'b'), ('b', 'b'), ('c', 'b')]
    assert label_at_end(truth, results, 'smoothed_label')[1] == ('b', 'a')
    top1, stream = stream_summary(truth, results, 0.5)
    assert top1.startswith('accuracy 75.0% over 4 windows (') and top1.endswith(
        'smoothed, as published on action: 50.0%)')
    # published: b first named at 0.75 (0.55 s late), c never named
    assert 'delay to a new action 0.55 s median' in stream and 'missed 1 of 2 actions' in stream


def test_the_next_line_names_what_follows_the_published_action():
    r = {'label': 'spin leg', 'smoothed_label': 'spin leg', 'next_source': 'task_model',
         'next_actions': [{'label': 'tighten leg', 'probability': 0.9}], 'next_in_s': 1.26}
    assert next_text(r) == 'next: tighten leg in 1.3 s'
    # the window already reads the next action; what comes next is still after the published
    assert next_text(dict(r, label='tighten leg')) == 'next: tighten leg in 1.3 s (after spin leg)'
    assert next_text(dict(r, next_actions=[], next_in_s=None, next_source='none')) == (
        'next: (no task model)')
    assert next_text({'label': 'spin leg', 'scores': {}}) == ''  # a fused result


#: The bundled model is right on about three of four windows of the demo's default seed; chance is
#: about 7 %. The floor leaves room for a loaded CI machine (busy ticks skipped, windows cut short)
#: but fails a broken model.
ACCURACY_FLOOR = 50.0


def test_demo_runs_headless_and_the_bundled_model_beats_the_floor(small_checkpoint):
    bundled = default_model_path()
    model = [] if bundled else ['--model', str(small_checkpoint)]
    proc = subprocess.run(
        [sys.executable, '-m', 'skobj_ros', 'demo', '--seconds', '30' if bundled else '4',
         '--stride', '0.5', *model],
        cwd=ROOT, env=dict(os.environ), stdin=subprocess.DEVNULL, capture_output=True, text=True,
        timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    found = re.search(r'^accuracy (\d+\.\d)% over (\d+) windows \(.*; smoothed, as published '
                      r'on action: (\d+\.\d)%\)$', proc.stdout, re.M)
    assert found, proc.stdout
    assert 'Traceback' not in proc.stderr
    if bundled:  # a random small checkpoint only has to run
        assert int(found[2]) >= 10, proc.stdout
        assert float(found[1]) >= ACCURACY_FLOOR, proc.stdout
        # beside each label, what the bundled task model expects next and when
        nexts = re.findall(r' (?:ok|--)  next: (.+?) in (\d+\.\d) s(?: \(after .+\))?$',
                           proc.stdout, re.M)
        assert len(nexts) >= 10, proc.stdout
        classes = read_checkpoint_meta(bundled)[0].class_names
        assert all(label in classes and float(s) >= 0 for label, s in nexts), nexts


def test_demo_with_masks_runs_segmenter_masks_through_mask_centers(small_checkpoint):
    proc = subprocess.run(
        [sys.executable, '-m', 'skobj_ros', 'demo', '--seconds', '4', '--stride', '0.5',
         '--model', str(small_checkpoint), '--object-source', 'masks'],
        cwd=ROOT, env=dict(os.environ), stdin=subprocess.DEVNULL, capture_output=True, text=True,
        timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    found = re.search(r'^objects in (\d+) of (\d+) windows \(masks\)$', proc.stdout, re.M)
    assert found and int(found.group(1)) > 0, proc.stdout
    assert re.search(r'^accuracy \d+\.\d% over \d+ windows \(.*; smoothed, as published on '
                     r'action: \d+\.\d%\)$', proc.stdout, re.M), proc.stdout
    assert re.search(r'^on the stream \(published label\): F1@25 ', proc.stdout, re.M)


def test_demo_fails_when_the_recognizer_cannot_start(tmp_path):
    proc = subprocess.run(
        [sys.executable, '-m', 'skobj_ros', 'demo', '--seconds', '2',
         '--model', str(tmp_path / 'missing.safetensors')],
        cwd=ROOT, env=dict(os.environ), stdin=subprocess.DEVNULL, capture_output=True, text=True,
        timeout=180)
    assert proc.returncode != 0
    assert 'missing.safetensors' in proc.stderr


@pytest.mark.parametrize('truth_listener', [False, True], ids=['recognizer', 'with-scorer'])
def test_demo_source_waits_for_the_perception_topics_only_and_says_so_once(ros_context,
                                                                           truth_listener):
    """Beside a recognizer (nobody on ground_truth) it starts; a truth listener gets each label."""
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from rosharness import RELIABLE, SpinThread, wait_until
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import String
    ns = f'/dsrc_{int(truth_listener)}'
    node = rclpy.create_node('perception', namespace=ns, context=ros_context)
    got = {'skeletons': 0, 'objects': 0, 'ground_truth': []}

    def count(kind):
        def on(msg):
            got[kind] += 1
        return on
    for kind in ('skeletons', 'objects'):
        node.create_subscription(PointCloud2, kind, count(kind), qos_profile_sensor_data)
    if truth_listener:
        node.create_subscription(String, 'ground_truth',
                                 lambda m: got['ground_truth'].append(m.data), RELIABLE)
    spin = SpinThread(node)
    src = subprocess.Popen([sys.executable, '-m', 'skobj_ros', 'demo-source', '--seconds', '2',
                            '--wait', '600', '--ros-args', '-r', f'__ns:={ns}'], cwd=ROOT,
                           env=dict(os.environ), stdin=subprocess.DEVNULL,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # Well before --wait ends: the source does not wait for a ground_truth subscriber.
        assert wait_until(lambda: got['skeletons'] and got['objects'], timeout=120)
        _, err = src.communicate(timeout=120)
    finally:
        if src.poll() is None:
            src.kill()
            src.communicate()
        spin.stop()
        node.destroy_node()
    assert src.returncode == 0, err
    waits = [line for line in err.splitlines() if line.startswith('demo-source:')]
    assert waits == [f'demo-source: waiting up to 600 s for a subscriber on {ns}/skeletons, '
                     f'{ns}/objects'], err
    if truth_listener:  # a listener in the graph is matched first: it misses no label
        from skobj_ros.datasets.synth.common import FPS
        assert len(got['ground_truth']) == 2 * FPS  # one label per frame of the 2 s
