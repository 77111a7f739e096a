"""
``colcon build`` of the package in a temporary workspace, then ``ros2 run``'s executables.

This is what a ROS install does with the package: build it (plain, not
``--symlink-install``, which runs ``setup.py develop``), source
``install/setup.sh`` and start ``install/skobj_ros/lib/skobj_ros/recognizer``,
which must find the bundled model through the ament index.
"""

import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import threading

import pytest
from skobj_ros.__main__ import COMMANDS, ros2_name

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
COLCON = shutil.which('colcon') or (str(BIN / 'colcon') if (BIN / 'colcon').exists() else None)
# What a source tree may hold that is no part of the package.
IGNORE = shutil.ignore_patterns('.venv', '.git', 'build', 'install', 'log', '__pycache__',
                                '*.egg-info', '*.so', '.pytest_cache', '.mypy_cache')


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    if COLCON is None:
        pytest.skip('colcon is not installed (pip install -r requirements-dev.txt)')
    ws = tmp_path_factory.mktemp('colcon_ws')
    shutil.copytree(ROOT, ws / 'src' / 'skobj_ros', ignore=IGNORE)
    env = dict(os.environ, PATH=f'{BIN}{os.pathsep}{os.environ.get("PATH", "")}')
    env.pop('PYTHONPATH', None)  # the built install must stand on its own
    build = subprocess.run([COLCON, 'build'],
                           cwd=ws, env=env, capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout[-4000:] + build.stderr[-4000:]
    return ws, env


def in_install(ws, env, command, **kwargs):
    """Start ``command`` (a shell line) with ``install/setup.sh`` sourced, as after ``source``."""
    return subprocess.Popen(['sh', '-c', f'. install/setup.sh && exec {command}'], cwd=ws,
                            env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)


def test_every_tool_is_a_ros2_run_executable(workspace):
    ws, _ = workspace
    lib = ws / 'install' / 'skobj_ros' / 'lib' / 'skobj_ros'
    installed = {p.name for p in lib.iterdir() if os.access(p, os.X_OK)}
    assert {ros2_name(name) for name in COMMANDS} | {'skobj_ros'} <= installed
    assert 'infer_bag' in installed and 'make_checkpoint' in installed


def test_installed_tools_run_from_the_install(workspace):
    ws, env = workspace
    probe = in_install(ws, env, f'{sys.executable} -c "from skobj_ros import paths; '
                                'print(paths.__file__); print(paths.default_model_path())"')
    out, err = probe.communicate(timeout=60)
    module, model = out.split()
    install = str(ws / 'install' / 'skobj_ros')
    assert module.startswith(install), out  # the installed copy, not the source tree
    assert model == f'{install}/share/skobj_ros/models/pc3d_synth.safetensors', out
    tool = in_install(ws, env, 'install/skobj_ros/lib/skobj_ros/infer_bag --help')
    out, err = tool.communicate(timeout=60)
    assert tool.returncode == 0 and 'usage' in out.lower(), err


def test_installed_recognizer_finds_its_model_and_stops_cleanly(workspace):
    ws, env = workspace
    proc = in_install(ws, env, 'install/skobj_ros/lib/skobj_ros/recognizer '
                               '--ros-args -r __ns:=/colcon_test -p warmup:=false')
    ready, lines = threading.Event(), []

    def read():
        for line in proc.stderr:
            lines.append(line)
            if re.search(r'\]: model pc3d_synth-\w+ .* backend ', line):
                ready.set()
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert ready.wait(120), ''.join(lines)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(timeout=10)
    err = ''.join(lines)
    assert proc.returncode == 0, err
    assert 'Traceback' not in err
