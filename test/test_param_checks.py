"""
Typos and bad values at start-up and at runtime: named, with the nearest name, before torch.

A misspelled override (``window_secs``) must not leave a default in force
silently; a value outside a declared set (``qos:=fast``) must not start a
node; and the cheap mistakes must be reported before torch is imported.
"""

import json
import os
from pathlib import Path
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray
import pytest
import rclpy
from rclpy.parameter import Parameter
from rosharness import RELIABLE, SpinThread, wait_until
from skobj_ros.core.params import (check_overrides, check_value, default, MASK_CENTERS_PARAMS,
                                   PARAMS, resolve, TABLES, unknown_parameter)

ROOT = Path(__file__).resolve().parent.parent


def test_unknown_names_get_the_nearest_declared_name():
    names = [p.name for p in PARAMS]
    assert unknown_parameter('window_secs', names) == \
        "unknown parameter 'window_secs' (did you mean 'window_sec'?)"
    assert "did you mean 'stride_sec'?" in unknown_parameter('stride', names)
    assert "did you mean 'qos_depth'?" in unknown_parameter(
        'qos_dept', [p.name for p in MASK_CENTERS_PARAMS])
    assert unknown_parameter('zzz', names) == \
        "unknown parameter 'zzz' (not a parameter of this node)"
    # infer-bag's refusal is the same text
    with pytest.raises(ValueError) as err:
        resolve({'window_secs': 3.0})
    assert str(err.value) == unknown_parameter('window_secs', names)


@pytest.mark.parametrize('node', sorted(TABLES))
def test_every_fixed_choice_of_every_node_is_enforced(node):
    table = TABLES[node]
    by_name = {p.name: p for p in table}
    with_choices = [p for p in table if p.choices]
    assert with_choices  # qos at least
    for param in with_choices:
        assert param.default in param.choices, param.name
        reason = check_value(param.name, 'not-a-choice', by_name)
        assert reason and param.name in reason and "'not-a-choice'" in reason
        assert all(repr(c) in reason for c in param.choices), reason
        assert check_overrides({param.name: 'not-a-choice'}, table) == f'bad parameter {reason}'
        for choice in param.choices:
            assert check_value(param.name, choice, by_name) is None


def test_model_path_is_checked_as_a_checkpoint_file(tmp_path, small_checkpoint):
    text = tmp_path / 'notes.safetensors'
    text.write_text('this is a text file, not a model\n' * 3)
    assert 'is not a safetensors file' in check_overrides({'model_path': str(text)})
    assert 'directory' in check_overrides({'model_path': str(tmp_path)})
    assert 'not found' in check_overrides({'model_path': str(tmp_path / 'none.safetensors')})
    assert check_overrides({'model_path': str(small_checkpoint), 'window_secs': 1.0}) is None
    assert check_overrides({'model_path': ''}) is None  # the bundled model


def test_task_model_path_is_checked_as_a_task_model_file(tmp_path):
    assert 'no such task model file' in check_overrides(
        {'task_model_path': str(tmp_path / 'none.task.json')})
    text = tmp_path / 'notes.json'
    text.write_text('[1, 2]')
    assert check_overrides({'task_model_path': str(text)}) == (
        f"bad parameter task_model_path: {text}: schema 'list', expected "
        "'skobj_ros/task_model/1'")
    assert check_overrides({'task_model_path': str(ROOT / 'models/pc3d_synth.task.json')}) is None


def _params_file(tmp_path):
    path = tmp_path / 'shared.yaml'
    path.write_text('/**:\n  ros__parameters:\n    window_secs: 3.0\n    stride: 1\n'
                    '/**/recognizer:\n  ros__parameters:\n    min_frame: 4\n'
                    '/**/mask_centers:\n  ros__parameters:\n    min_aera: 5\n'
                    '/somebody_else:\n  ros__parameters:\n    not_ours: 1\n')
    return path


class Diagnostics:
    """Keep the newest /diagnostics statuses whose name starts with ``prefix``."""

    def __init__(self, node, prefix):
        self.prefix, self.last = prefix, {}
        self.sub = node.create_subscription(DiagnosticArray, '/diagnostics', self._on, RELIABLE)

    def _on(self, msg):
        for status in msg.status:
            if status.name.startswith(self.prefix):
                self.last[status.name] = status


@pytest.mark.ros
def test_recognizer_warns_each_unknown_override_and_reports_them(ros_context, small_checkpoint,
                                                                 tmp_path):
    from skobj_ros.nodes.recognizer_node import RecognizerNode
    node = RecognizerNode(
        context=ros_context, namespace='pc_rec',
        cli_args=['--ros-args', '--params-file', str(_params_file(tmp_path)),
                  '-p', 'qos_dept:=3'],
        parameter_overrides=[Parameter('model_path', value=str(small_checkpoint)),
                             Parameter('warmup', value=False),
                             Parameter('diagnostics_period_sec', value=0.1)])
    client = rclpy.create_node('pc_rec_client', context=ros_context)
    diag = Diagnostics(client, 'pc_rec/recognizer: parameters')
    spin = SpinThread(node, client)
    try:
        assert node.unknown_parameters == [
            "unknown parameter 'min_frame' (did you mean 'min_frames'?)",
            "unknown parameter 'qos_dept' (did you mean 'qos_depth'?)",
            "unknown parameter 'stride' (did you mean 'stride_sec'?)",
            "unknown parameter 'window_secs' (did you mean 'window_sec'?)"]
        # the default, and now we say so
        assert node.get_parameter('window_sec').value == default('window_sec')
        assert wait_until(lambda: diag.last, timeout=20)
        status = next(iter(diag.last.values()))
        assert status.level == b'\x01' and 'window_secs' in status.message
        values = {kv.key: kv.value for kv in status.values}
        assert values['unknown'] == 'min_frame,qos_dept,stride,window_secs'
    finally:
        spin.stop()
        client.destroy_node()
        node.destroy_node()


@pytest.mark.ros
def test_mask_centers_warns_unknown_overrides_and_rejects_bad_runtime_values(ros_context,
                                                                             tmp_path):
    from skobj_ros.nodes.mask_centers_node import MaskCentersNode
    node = MaskCentersNode(
        context=ros_context, namespace='pc_mask',
        cli_args=['--ros-args', '--params-file', str(_params_file(tmp_path))],
        parameter_overrides=[Parameter('diagnostics_period_sec', value=0.1)])
    client = rclpy.create_node('pc_mask_client', context=ros_context)
    diag = Diagnostics(client, 'pc_mask/mask_centers: parameters')
    spin = SpinThread(node, client)
    try:
        assert node.unknown_parameters == [
            "unknown parameter 'min_aera' (did you mean 'min_area'?)",
            "unknown parameter 'stride' (not a parameter of this node)",
            "unknown parameter 'window_secs' (not a parameter of this node)"]
        assert wait_until(lambda: diag.last, timeout=20)
        assert next(iter(diag.last.values())).level == b'\x01'
        for name, value in (('qos', 'fast'), ('qos', 'sensor_data'), ('min_area', -1)):
            result = node.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful and name in result.reason, (name, value)
        assert node.get_parameter('qos').value == 'reliable'
        assert 'restart' in node.set_parameters([Parameter('qos', value='sensor_data')])[0].reason
        assert node.set_parameters([Parameter('min_area', value=7)])[0].successful
    finally:
        spin.stop()
        client.destroy_node()
        node.destroy_node()


@pytest.mark.ros
def test_recognizer_rejects_a_bad_choice_at_runtime_and_keeps_the_value(ros_context,
                                                                        small_checkpoint):
    from skobj_ros.nodes.recognizer_node import RecognizerNode
    node = RecognizerNode(context=ros_context, namespace='pc_run', parameter_overrides=[
        Parameter('model_path', value=str(small_checkpoint)), Parameter('warmup', value=False),
        Parameter('autostart', value=False)])
    try:
        for name in ('object_mode', 'qos', 'backend'):
            before = node.get_parameter(name).value
            result = node.set_parameters([Parameter(name, value='fast')])[0]
            assert not result.successful and f"{name}='fast': must be one of" in result.reason
            assert node.get_parameter(name).value == before
    finally:
        node.destroy_node()


#: A child process runs every cheap mistake through the real entry points and says whether
#: torch was imported meanwhile (it must not be: these answers cost well under a second).
CHEAP = r"""
import contextlib, io, json, sys
from skobj_ros.__main__ import main
cases = json.loads(sys.argv[1])
out = []
for argv in cases:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(argv)
    out.append([code, err.getvalue()])
print(json.dumps({'results': out, 'torch': 'torch' in sys.modules}))
"""


@pytest.mark.ros
def test_cheap_mistakes_exit_2_with_one_line_before_torch_is_imported(tmp_path):
    text = tmp_path / 'notes.txt'
    text.write_text('not a bag and not a model\n' * 4)
    fake = tmp_path / 'fake.mcap'
    fake.write_text('not a bag\n')
    bag = ROOT / 'data' / 'demo.mcap'
    empty = tmp_path / 'empty'
    empty.mkdir()
    cases = {
        'missing bag': (['infer-bag', str(tmp_path / 'missing.mcap')], 'no such bag'),
        'text as bag': (['infer-bag', str(text)], 'not a bag'),
        'text as mcap': (['infer-bag', str(fake)], 'not an MCAP file'),
        'folder as bag': (['infer-bag', str(empty)], 'not a rosbag2 folder'),
        'backend': (['infer-bag', str(bag), '--backend', 'gpu'], "backend='gpu'"),
        'folder as model': (['infer-bag', str(bag), '--model', str(empty)], 'directory'),
        'text as model': (['infer-bag', str(bag), '--model', str(text)],
                          'not a safetensors file'),
        'out suffix': (['infer-bag', str(bag), '--out', str(tmp_path / 'r.mcap')], 'JSON lines'),
        'typo': (['infer-bag', str(bag), '-p', 'window_secs:=3'], "did you mean 'window_sec'"),
        'node backend': (['recognizer', '--ros-args', '-p', 'backend:=gpu'],
                         "recognizer: cannot start: bad parameter backend='gpu'"),
        'node model': (['recognizer', '--ros-args', '-p', f'model_path:={text}'],
                       'not a safetensors file'),
        'node qos': (['recognizer', '--ros-args', '-p', 'qos:=fast'], "qos='fast'"),
        'mask qos': (['mask_centers', '--ros-args', '-p', 'qos:=fast'],
                     "mask_centers: cannot start: bad parameter qos='fast'"),
    }
    proc = subprocess.run([sys.executable, '-c', CHEAP,
                           json.dumps([argv for argv, _ in cases.values()])],
                          cwd=ROOT, env=dict(os.environ), capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.splitlines()[-1])
    for (name, (_, expected)), (code, err) in zip(cases.items(), report['results']):
        lines = [line for line in err.splitlines() if line.strip()]
        assert code == 2 and len(lines) == 1 and expected in lines[0], (name, err)
    assert not report['torch'], 'torch was imported before a cheap error was reported'


def test_the_command_line_reader_finds_what_rcl_would_give_the_node(tmp_path):
    from skobj_ros.core.rosargs import overrides_for, preflight
    path = tmp_path / 'p.yaml'
    path.write_text('/**:\n  ros__parameters:\n    qos: fast\n'
                    '/cam/recognizer:\n  ros__parameters:\n    qos: reliable\n'
                    '/*/recognizer:\n  ros__parameters:\n    backend: gpu\n'
                    '/other:\n  ros__parameters:\n    qos_depth: 0\n')
    argv = ['prog', '--ros-args', '-r', '__ns:=/cam', '--params-file', str(path),
            '-p', 'window_sec:=3', '--', '--ros-args', '-p', 'cameras:=[a, b]']
    assert overrides_for(argv, 'recognizer') == {
        'qos': ['fast', 'reliable'], 'backend': ['gpu'], 'window_sec': [3],
        'cameras': [['a', 'b']]}
    # qos has a good value too (rcl's precedence decides): only backend is surely bad.
    backends = next(p.choices for p in PARAMS if p.name == 'backend')
    assert preflight(argv, 'recognizer', PARAMS) == \
        f"bad parameter backend='gpu': must be one of {backends}"
    assert preflight(['prog', '--ros-args', '-p', 'window_sec:=0'], 'recognizer', PARAMS) \
        == 'bad parameter window_sec=0.0: must be in [0.05, 60.0]'
    assert preflight(['prog', '-p', 'qos:=fast'], 'recognizer', PARAMS) is None  # no --ros-args
    assert overrides_for(['p', '--ros-args', '-r', '__node:=x', '--params-file', str(path)],
                         'recognizer') == {'qos': ['fast']}
