"""mypy over the typed packages, as the linters run: clean, with the pinned mypy."""

import hashlib
from pathlib import Path
import subprocess
import sys
import tempfile

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: The packages mypy checks (configuration: mypy.ini); a newly typed package is one line here.
TYPED = (
    'skobj_ros/messages',
    'skobj_ros/families',
    'skobj_ros/networks',
    'skobj_ros/backends',
)


@pytest.mark.linter
def test_mypy():
    # The incremental cache makes a second run take seconds; it lives outside the tree (one per
    # checkout) so that copies of the tree (test_colcon's workspace) do not carry it.
    key = hashlib.sha1(str(ROOT).encode()).hexdigest()[:12]
    cache = Path(tempfile.gettempdir()) / f'skobj_ros_mypy_cache_{key}'
    proc = subprocess.run([sys.executable, '-m', 'mypy', '--config-file', str(ROOT / 'mypy.ini'),
                           '--cache-dir', str(cache), *TYPED], cwd=ROOT,
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=280)
    errors = [line for line in proc.stdout.splitlines() if ': error:' in line]
    assert proc.returncode == 0, '\n'.join(errors or [proc.stdout[-4000:], proc.stderr[-4000:]])
