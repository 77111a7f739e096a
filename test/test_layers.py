"""
The package's import graph keeps its layers: commands on top, libraries below, no circles.

Walked from the source (ast), every ``import`` anywhere in a module, lazy
ones inside functions included; imports under ``if TYPE_CHECKING:`` are
types only and never run, so they are not edges.  An edge goes to the
module named (``from a.b import c`` is ``a.b``, or ``a.b.c`` when that is a
module), as import-linter counts them; a package's ``__init__`` is not
counted as imported by every import of its submodules.

Layers, bottom to top (a module may import its own layer and those below):

0. the package's leaf modules: ``errors``, ``layout``, ``paths``, ``progress``;
1. the libraries the node runs on: ``messages``, ``core``, ``encoding``,
   ``networks``, ``families``, ``backends``;
2. the offline libraries: ``bags``, ``datasets``, ``training``, ``bench``;
3. what a process starts: ``nodes``, ``tools`` (one module per command),
   ``cli`` (what the command lines share) and ``__main__``.
"""

import ast
from pathlib import Path
import sys

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / 'skobj_ros'
LAYERS = {
    0: ('__init__', 'errors', 'layout', 'paths', 'progress'),
    1: ('messages', 'core', 'encoding', 'networks', 'families', 'backends'),
    2: ('bags', 'datasets', 'training', 'bench'),
    3: ('nodes', 'tools', 'cli', '__main__'),
}
LAYER_OF = {part: level for level, parts in LAYERS.items() for part in parts}
COMMAND_LAYER = 3
#: The issue's bound on imports from a lower layer up to a higher one.
MAX_UPWARD = 2


def module_name(path):
    parts = list(path.relative_to(PACKAGE.parent).with_suffix('').parts)
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob('*.py'))}


def layer(module):
    parts = module.split('.')
    return LAYER_OF[parts[1] if len(parts) > 1 else '__init__']


def _type_checking_nodes(tree):
    """Return the ids of the nodes under ``if TYPE_CHECKING:`` blocks (types only)."""
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and 'TYPE_CHECKING' in ast.unparse(node.test):
            skip |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return skip


def _absolute(module, node, is_package):
    if not node.level:
        return node.module or ''
    base = module.split('.') if is_package else module.split('.')[:-1]
    base = base[:len(base) - node.level + 1]
    return '.'.join(base + ([node.module] if node.module else []))


def imports_of(module):
    """Return ``[(target module, imported name or None)]`` of every import in ``module``."""
    path = MODULES[module]
    tree = ast.parse(path.read_text())
    skip = _type_checking_nodes(tree)
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out += [(alias.name, None) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            source = _absolute(module, node, path.name == '__init__.py')
            for alias in node.names:
                full = f'{source}.{alias.name}'
                out.append((full, None) if full in MODULES else (source, alias.name))
    return out


def graph():
    """Return ``{module: {package module it imports}}`` (a C extension is a leaf of its own)."""
    return {m: {t for t, _ in imports_of(m) if t.startswith('skobj_ros') and t != m}
            for m in MODULES}


def cycles(edges):
    """Return the strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(edges)))
    try:
        for v in sorted(edges):
            if v not in index:
                visit(v)
    finally:
        sys.setrecursionlimit(limit)
    return found


def upward_imports(edges):
    return sorted((a, b) for a, targets in edges.items() for b in targets
                  if b in MODULES and layer(b) > layer(a))


def test_every_module_has_a_layer():
    assert all(layer(m) in LAYERS for m in MODULES)


def test_no_import_cycle():
    assert cycles(graph()) == []


def test_at_most_two_imports_go_up_a_layer():
    up = upward_imports(graph())
    assert len(up) <= MAX_UPWARD, '\n'.join(f'{a} -> {b}' for a, b in up)


def test_no_module_imports_another_modules_private_name():
    private = [(m, f'{t}.{name}') for m in MODULES for t, name in imports_of(m)
               if name and name.startswith('_') and not name.startswith('__')
               and t.startswith('skobj_ros') and t != m]
    assert private == []


def _defines_main(path):
    return any(isinstance(n, ast.FunctionDef) and n.name == 'main'
               for n in ast.parse(path.read_text()).body)


@pytest.mark.parametrize('level', range(COMMAND_LAYER))
def test_no_command_line_below_the_command_layer(level):
    offenders = {}
    for m, path in MODULES.items():
        if layer(m) != level:
            continue
        why = [t for t, _ in imports_of(m) if t in ('argparse', 'skobj_ros.cli')]
        why += ['def main'] if _defines_main(path) else []
        if why:
            offenders[m] = why
    assert offenders == {}


def test_every_command_lives_in_the_command_layer():
    from skobj_ros.__main__ import COMMANDS
    assert {m for m, _, _ in COMMANDS.values() if layer(m) != COMMAND_LAYER} == set()


def test_the_engines_never_import_the_data_sets():
    edges = graph()
    assert {m: sorted(t for t in targets if t.startswith('skobj_ros.datasets'))
            for m, targets in edges.items() if m.startswith('skobj_ros.backends')
            and any(t.startswith('skobj_ros.datasets') for t in targets)} == {}


def test_the_clouds_stand_on_numpy_alone():
    assert {t for t in graph()['skobj_ros.messages.clouds'] if not t.startswith(
        'skobj_ros.messages')} <= {'skobj_ros.errors', 'skobj_ros.layout'}
