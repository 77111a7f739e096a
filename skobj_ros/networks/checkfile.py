"""
The checkpoint file's framing, checked without torch: a start-up error in a fraction of a second.

A text file, a directory, a pickle or a torch zip given as a model is
reported here by every tool before torch is imported (several seconds on a
small CPU); :mod:`skobj_ros.networks.checkpoint` loads the weights through
the same functions, so the message is the same whichever finds it first.
"""

import json
import os
from pathlib import Path
import tempfile
from typing import Any, Dict, Union

from skobj_ros.networks.metafields import CheckpointError, is_int  # noqa: F401 (stdlib only)

SUFFIX = '.safetensors'
#: Suffixes of pickle-based formats, refused before the file is opened.
PICKLE_SUFFIXES = ('.pt', '.pth', '.pkl', '.pickle', '.ckpt')
#: safetensors' own header limit (100 MB); anything larger is not a header.
MAX_HEADER_BYTES = 100_000_000


def check_file(path: Union[str, Path]) -> None:
    """Raise CheckpointError unless ``path`` is a readable, well-framed safetensors file."""
    parse_header(path, read_file(path))


def read_file(path: Union[str, Path]) -> bytes:
    """Return the bytes of the checkpoint at ``path``; CheckpointError if it is not a file."""
    path = Path(path)
    if path.suffix.lower() in PICKLE_SUFFIXES:
        raise CheckpointError(
            f'refusing {path}: {path.suffix} files are pickle/torch archives, which can run '
            f'code when loaded; only {SUFFIX} checkpoints are loaded')
    if not path.exists():
        raise CheckpointError(f'checkpoint not found: {path}')
    if path.is_dir():
        raise CheckpointError(f'checkpoint path is a directory, not a file: {path}')
    try:
        return path.read_bytes()
    except OSError as e:
        raise CheckpointError(f'cannot read checkpoint {path}: {e.strerror or e}')


def parse_header(path: Union[str, Path], data: bytes) -> Dict[str, Any]:
    """
    Validate the safetensors framing by hand and return the header dict.

    Done before safetensors sees the bytes so that pickles and torch archives
    get a message saying what they are, and truncation is named as such.
    """
    if not data:
        raise CheckpointError(f'checkpoint file is empty: {path}')
    # A header length whose low byte is 0x80 also starts with 0x80: safetensors framing first.
    framed = (len(data) >= 9 and 2 <= int.from_bytes(data[:8], 'little') <= MAX_HEADER_BYTES
              and data[8:9] == b'{')
    if data[:1] == b'\x80' and not framed:
        raise CheckpointError(
            f'{path} is a pickle file, not safetensors; pickles can run code and will not '
            'be loaded')
    if data[:2] == b'PK':
        raise CheckpointError(
            f'{path} is a zip archive (torch.save .pt/.pth format, which holds a pickle), '
            'not safetensors; it will not be loaded')
    if len(data) < 8:
        raise CheckpointError(f'checkpoint file is truncated ({len(data)} bytes): {path}')
    size = int.from_bytes(data[:8], 'little')
    if size < 2 or size > MAX_HEADER_BYTES or data[8:9] != b'{':
        raise CheckpointError(
            f'{path} is not a safetensors file (no safetensors header); pickle/torch '
            'archives will not be loaded')
    if 8 + size > len(data):
        raise CheckpointError(
            f'checkpoint file is truncated (header needs {size} bytes, '
            f'{len(data) - 8} present): {path}')
    try:
        header = json.loads(data[8:8 + size].decode('utf-8'))
    except (UnicodeDecodeError, ValueError):
        header = None
    if not isinstance(header, dict):
        raise CheckpointError(f'{path} is not a safetensors file (header is not a JSON object)')
    payload = len(data) - 8 - size
    ends = [entry['data_offsets'][1] for key, entry in header.items()
            if key != '__metadata__' and isinstance(entry, dict)
            and isinstance(entry.get('data_offsets'), list) and len(entry['data_offsets']) == 2
            and is_int(entry['data_offsets'][1])]
    if ends and max(ends) > payload:
        raise CheckpointError(
            f'checkpoint file is truncated (tensor data needs {max(ends)} bytes, '
            f'{payload} present): {path}')
    return header


def beside(checkpoint_path: Union[str, Path], suffix: str) -> Path:
    """
    Return the file a checkpoint carries beside it: ``<stem><suffix>`` in its folder.

    The one naming rule for a checkpoint's companions (its ``.int8.onnx``,
    its ``.task.json``), so the tools that write them and the node that
    finds them agree.
    """
    path = Path(checkpoint_path)
    stem = path.name[:-len(path.suffix)] if path.suffix else path.name
    return path.with_name(stem + suffix)


def write_atomic(path: Union[str, Path], data: bytes) -> None:
    """
    Write ``data`` to ``path`` through a temporary file and a rename: never half-written.

    Models (checkpoints, ONNX exports) are read by running nodes; a reader
    sees the old file or the new one. mkstemp makes 0600; a model is a
    shareable file, so it gets the usual umask-based mode.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        with os.fdopen(fd, 'wb') as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
