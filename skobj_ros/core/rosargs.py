"""
The parameter overrides a ``--ros-args`` command line gives one node, read without rcl.

Only for the cheap start-up check (:func:`preflight`, before rclpy is imported):
asking rcl means creating a node, and the first node of a process creates
the DDS participant (1.2 s measured on the loaded 2-core machine, more than
all the rest of a refused start). The node itself still declares its
parameters through rcl and checks them again, so anything this reader does
not understand (a node-prefixed ``-p node:name:=v``, an exotic key) only
makes that error come later, never a different one; and a name is refused
early only when every value given for it is bad, whatever rcl's precedence.
"""

import re
from typing import Any, Dict, Iterator, Optional, Sequence

#: --ros-args options that take one argument this reader skips.
_SKIP_ONE = ('-e', '--enclave', '--log-level', '--log-file-name', '--log-config-file')


def _ros_sections(argv: Optional[Sequence[str]]) -> Iterator[Any]:
    """Yield the tokens inside ``--ros-args ... [--]`` sections of ``argv``."""
    inside = False
    for token in argv or ():
        if token == '--ros-args':
            inside = True
        elif token == '--':
            inside = False
        elif inside:
            yield token


def _key_pattern(key: str) -> Any:
    """Return the regex of a params-file node key (``/**``, ``/*/cam``, ``recognizer``)."""
    parts = [p for p in key.strip('/').split('/') if p]
    out = ''.join('(/[^/]+)*' if p == '**' else '/[^/]+' if p == '*' else '/' + re.escape(p)
                  for p in parts)
    return re.compile(f'^{out}$')


def _flatten(entry: Any, prefix: str = '') -> Iterator[Any]:
    for name, value in (entry or {}).items():
        if isinstance(value, dict):
            yield from _flatten(value, f'{prefix}{name}.')
        else:
            yield f'{prefix}{name}', value


def overrides_for(argv: Optional[Sequence[str]], node_name: str, namespace: str = '/') -> Any:
    """
    Return ``{name: [values]}``: every value ``argv``'s ``--ros-args`` give node ``node_name``.

    Reads ``-p`` / ``--param NAME:=VALUE`` (values as YAML, as rcl reads
    them), ``--params-file FILE`` sections whose key matches the node's
    fully qualified name (``/**`` wildcards included) and the ``__node`` /
    ``__ns`` remaps. Unreadable files are left to rcl (it names them).
    """
    import yaml
    tokens = list(_ros_sections(argv))
    files, params = [], []
    it = iter(tokens)
    for token in it:
        arg = next(it, None) if token in ('-p', '--param', '--params-file', '-r', '--remap') \
            + _SKIP_ONE else None
        if token in ('-p', '--param') and arg and ':=' in arg:
            name, _, text = arg.partition(':=')
            if ':' not in name:
                try:
                    params.append((name, yaml.safe_load(text) if text.strip() else ''))
                except yaml.YAMLError:
                    pass
        elif token == '--params-file' and arg:
            files.append(arg)
        elif token in ('-r', '--remap') and arg and ':=' in arg:
            src, _, dst = arg.partition(':=')
            if src in ('__node', '__name'):
                node_name = dst
            elif src == '__ns':
                namespace = dst
    fqn = '/' + '/'.join(p for p in (namespace.strip('/'), node_name) if p)
    found: Dict[str, Any] = {}
    for path in files:
        try:
            with open(path) as f:
                data = yaml.safe_load(f) or {}
        except (OSError, yaml.YAMLError):
            continue
        for key, entry in (data.items() if isinstance(data, dict) else ()):
            if isinstance(entry, dict) and _key_pattern(str(key)).match(fqn):
                for name, value in _flatten(entry.get('ros__parameters')):
                    found.setdefault(name, []).append(value)
    for name, value in params:
        found.setdefault(name, []).append(value)
    return found


def preflight(argv: Optional[Sequence[str]], node_name: str, table: Any) -> Any:
    """
    Return why the command line ``argv`` cannot start node ``node_name`` of ``table``, or None.

    Every value given for a declared parameter, by ``-p`` or a params file
    section that matches the node, is checked against the table (type,
    range, choices, file kind); a name is refused only if all its values
    are bad (which one rcl would pick does not matter then).
    """
    from skobj_ros.core.params import check_overrides
    found = overrides_for(argv, node_name)
    # A node started unconfigured (autostart false) reads its files only when configured,
    # and may be given good ones first: only the values themselves are checked then.
    lifecycle = any(p.name == 'autostart' for p in table)
    files = not lifecycle or not any(v is False for v in found.get('autostart', ()))
    reason = None
    for name, values in found.items():
        reasons = [check_overrides({name: value}, table, files=files) for value in values]
        if all(reasons):
            reason = reason or reasons[-1]
    return reason
