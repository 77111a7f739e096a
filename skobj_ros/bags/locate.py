"""
Which file of a bag path rosbags should open, found without rosbags (errors before heavy imports).

``infer-bag missing.mcap`` must answer in a fraction of a second, so the
path rules (a rosbag2 folder, or one ``.mcap`` / ``.db3`` file, judged by
its magic bytes) live here, free of rosbags, numpy and torch;
:mod:`skobj_ros.bags.bagio` opens bags through :func:`resolve_bag_path`.
"""

from pathlib import Path

#: Storage file suffix -> the bytes every such file starts with.
MAGIC = {'.mcap': b'\x89MCAP0\r\n', '.db3': b'SQLite format 3\x00'}


class BagError(RuntimeError):
    """A bag cannot be used as asked; ``str(e)`` is one line meant for users."""


def resolve_bag_path(path):
    """Return the path rosbags should open, or raise BagError saying why there is none."""
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such bag (neither a rosbag2 folder nor an .mcap/.db3 file)')
    if path.is_dir():
        if (path / 'metadata.yaml').is_file():
            return path
        files = sorted(list(path.glob('*.mcap')) + list(path.glob('*.db3')))
        if len(files) != 1:
            raise BagError(f'{path}: not a rosbag2 folder (no metadata.yaml'
                           f'{"" if not files else ", several storage files"})')
        # A recording cut off before its metadata was written: its one storage file
        # still describes itself (schemas and channels), as `ros2 bag reindex` relies on.
        path = files[0]
    if path.suffix not in MAGIC:
        raise BagError(f'{path}: not a bag: expected a rosbag2 folder or an .mcap/.db3 file')
    magic = MAGIC[path.suffix]
    try:
        with open(path, 'rb') as f:
            head = f.read(len(magic))
    except OSError as exc:
        raise BagError(f'{path}: cannot read: {exc.strerror or exc}') from None
    if head != magic:
        kind = 'MCAP' if path.suffix == '.mcap' else 'SQLite'
        raise BagError(f'{path}: corrupt or truncated bag (not an {kind} file: it does not '
                       f'start with the {kind} magic bytes)')
    return path
