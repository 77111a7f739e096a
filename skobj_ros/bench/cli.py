"""
How long a start-up mistake takes to be reported: the cheap checks run before torch is imported.

Each case is a real command line in a fresh interpreter, as a user types
it (a missing bag, a bad backend, a directory or text file as a model, a
bad ``--out``, a choice typo on a node); the wall time to its exit 2 is
timed. The interpreter's own start (``python -c pass``) is timed in the same
run as the baseline, so the figure reads the same on a loaded machine.
"""

import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time


def _cases(tmp, bag):
    # Without the demo bag, the cases that need a valid bag give exit 2 on the bag instead.
    text = tmp / 'notes.txt'
    text.write_text('not a bag and not a model\n' * 4)
    folder = tmp / 'empty'
    folder.mkdir()
    return {
        'missing_bag': ['infer-bag', str(tmp / 'missing.mcap')],
        'text_as_bag': ['infer-bag', str(text)],
        'bad_backend': ['infer-bag', str(bag), '--backend', 'gpu'],
        'folder_as_model': ['infer-bag', str(bag), '--model', str(folder)],
        'text_as_model': ['infer-bag', str(bag), '--model', str(text)],
        'bad_out_suffix': ['infer-bag', str(bag), '--out', str(tmp / 'r.mcap')],
        'node_backend': ['recognizer', '--ros-args', '-p', 'backend:=gpu'],
        'node_text_model': ['recognizer', '--ros-args', '-p', f'model_path:={text}'],
        'mask_centers_qos': ['mask_centers', '--ros-args', '-p', 'qos:=fast'],
    }


def _time(argv, env, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        proc = subprocess.run(argv, env=env, stdin=subprocess.DEVNULL, capture_output=True,
                              timeout=120)
        times.append(1e3 * (time.perf_counter() - t0))
    return statistics.median(times), proc.returncode


def bench_cli(repeats=3):
    """Return ``cli_error_ms`` (the slowest case's median), its case, and the baseline."""
    from skobj_ros.paths import find_share_file
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    with tempfile.TemporaryDirectory() as tmp:
        env.setdefault('ROS_LOG_DIR', tmp)
        bag = find_share_file(Path('data') / 'demo.mcap') or Path(tmp) / 'demo.mcap'
        base, _ = _time([sys.executable, '-c', 'pass'], env, repeats)
        worst = (0.0, None)
        for name, argv in _cases(Path(tmp), bag).items():
            ms, code = _time([sys.executable, '-m', 'skobj_ros', *argv], env, repeats)
            if code != 2:
                raise RuntimeError(f'cli case {name}: exit {code}, expected 2')
            worst = max(worst, (ms, name))
    return {'cli_error_ms': round(worst[0], 1), 'cli_error_worst': worst[1],
            'cli_error_baseline_ms': round(base, 1),
            'cli_error_ratio': round(worst[0] / base, 2)}
