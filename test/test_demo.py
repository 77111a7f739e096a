"""The README's main command, `python -m skobj_ros demo`, end to end over DDS (shortened)."""

import os
from pathlib import Path
import re
import subprocess
import sys

import pytest
from skobj_ros.tools.demo import window_truth

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent


def test_window_truth_is_the_majority_label_inside_the_window():
    truth = [(0.0, 'a'), (0.1, 'a'), (0.2, 'b'), (0.3, 'b'), (0.4, 'b')]
    assert window_truth(truth, 0.0, 0.4) == 'b'
    assert window_truth(truth, 0.0, 0.15) == 'a'
    assert window_truth(truth, 5.0, 6.0) is None


def test_demo_runs_headless_and_reports_accuracy(small_checkpoint):
    proc = subprocess.run(
        [sys.executable, '-m', 'skobj_ros', 'demo', '--seconds', '4', '--stride', '0.5',
         '--model', str(small_checkpoint)],
        cwd=ROOT, env=dict(os.environ), stdin=subprocess.DEVNULL, capture_output=True, text=True,
        timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert re.search(r'^accuracy \d+\.\d% over \d+ windows$', proc.stdout, re.M), proc.stdout
    assert 'Traceback' not in proc.stderr


def test_demo_fails_when_the_recognizer_cannot_start(tmp_path):
    proc = subprocess.run(
        [sys.executable, '-m', 'skobj_ros', 'demo', '--seconds', '2',
         '--model', str(tmp_path / 'missing.safetensors')],
        cwd=ROOT, env=dict(os.environ), stdin=subprocess.DEVNULL, capture_output=True, text=True,
        timeout=180)
    assert proc.returncode != 0
    assert 'missing.safetensors' in proc.stderr
