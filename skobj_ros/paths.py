"""
Where the package's own files (config, bundled model, demo data) live.

The same code runs from a source checkout, a ``pip install -e .``, a plain
``pip install .`` (data files under ``<prefix>/share/skobj_ros``) and a
colcon install (found through the ament index). ``pip install -e .`` does
not install data files and nothing sets ``AMENT_PREFIX_PATH`` in a venv, so
the ament index is the last resort, not the first.
"""

from pathlib import Path
import sys

PACKAGE = 'skobj_ros'
DEFAULT_MODEL_NAME = 'pc3d_synth.safetensors'


def share_dirs():
    """Return candidate directories holding config/, models/ and data/, best first."""
    dirs = []
    source_root = Path(__file__).resolve().parent.parent
    if (source_root / 'package.xml').is_file():
        dirs.append(source_root)
    dirs.append(Path(sys.prefix) / 'share' / PACKAGE)
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory(PACKAGE)))
    except Exception:  # noqa: BLE001 - ament index absent or package not registered
        pass
    return dirs


def find_share_file(relative):
    """Return the first existing ``relative`` path among the share dirs, or None."""
    for base in share_dirs():
        candidate = base / relative
        if candidate.exists():
            return candidate
    return None


def default_model_path():
    """Return the bundled default model, or None when this install has none."""
    return find_share_file(Path('models') / DEFAULT_MODEL_NAME)
