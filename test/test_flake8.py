"""ROS's flake8 rules (ament_flake8) over the package, tests and benchmarks."""

import json
import os
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: ament_flake8 in an interpreter of its own: flake8 forks a worker per core, and a fork of this
#: test process (torch and rclpy threads running) can crash in the child's garbage collector.
RUN = """
import json, sys
from ament_flake8.main import main_with_errors
rc, errors = main_with_errors(argv=sys.argv[1:])
print('\\nERRORS ' + json.dumps([rc, errors]))
"""


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    paths = [str(ROOT / p) for p in ('skobj_ros', 'test', 'bench', 'setup.py')
             if (ROOT / p).exists()]
    proc = subprocess.run([sys.executable, '-c', RUN, *paths], cwd=ROOT, env=dict(os.environ),
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=280)
    assert proc.returncode == 0 and '\nERRORS ' in proc.stdout, proc.stdout[-4000:] + proc.stderr
    rc, errors = json.loads(proc.stdout.rsplit('\nERRORS ', 1)[1])
    assert rc == 0, f'Found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)
