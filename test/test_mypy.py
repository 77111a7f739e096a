"""mypy over the typed packages, clean with the pinned mypy; their functions annotated."""

import ast
import hashlib
from pathlib import Path
import subprocess
import sys
import tempfile

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: The packages mypy checks (configuration: mypy.ini); a newly typed package is one line here.
TYPED = (
    'skobj_ros/core',
    'skobj_ros/encoding',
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


#: The share of the typed packages' functions (nested ones included) that must be annotated.
MIN_ANNOTATED = 0.9


def _annotated(function):
    """Every parameter but self / cls annotated, and the return (``__init__``: its parameters)."""
    args = function.args
    params = args.posonlyargs + args.args + args.kwonlyargs
    if params and params[0].arg in ('self', 'cls'):
        params = params[1:]
    params += [a for a in (args.vararg, args.kwarg) if a is not None]
    if any(p.annotation is None for p in params):
        return False
    return function.returns is not None or (function.name == '__init__' and bool(params))


@pytest.mark.parametrize('package', TYPED)
def test_the_typed_packages_annotate_their_functions(package):
    functions = [node for path in sorted((ROOT / package).rglob('*.py'))
                 for node in ast.walk(ast.parse(path.read_text()))
                 if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))]
    missing = [f.name for f in functions if not _annotated(f)]
    assert len(functions) > 5
    assert 1 - len(missing) / len(functions) >= MIN_ANNOTATED, missing
