"""The model-family registry is the one place a family's rules live."""

import ast
from pathlib import Path

import numpy as np
import pytest
from skobj_ros import families
from skobj_ros.backends import ENGINES, make_backend
from skobj_ros.datasets.synth import generate_clip
from skobj_ros.encoding import pipeline_for
from skobj_ros.networks.checkpoint import load_checkpoint, ModelMeta
from skobj_ros.tools.make_checkpoint import main as make_checkpoint
from skobj_ros.training.ablation import rows_of
from skobj_ros.training.config import config_from_args, TrainConfig
from skobj_ros.training.loop import make_meta

PACKAGE = Path(families.__file__).resolve().parent.parent
REGISTRY = PACKAGE / 'families'
#: Comparisons with a family's name that are about something else: the bench's section and
#: model names happen to be spelled like the families.
NOT_A_FAMILY_SWITCH = {
    ('bench/runner.py', "'cnn2d' not in skip"),
    ('bench/scaling.py', "'cnn2d' not in paths"),
    ('bench/keys.py', "{'cnn2d': ...}"),
}
#: A small network of each family for the end-to-end check (make-checkpoint flags).
SMALL = {'pc3d': ['--size', '16', '--clip-len', '8', '--base-channels', '4'],
         'cnn2d': ['--size', '32', '--base-channels', '4']}


def _names_in(node):
    """Family names among the string constants of ``node`` (a constant or a literal of them)."""
    values = node.elts if isinstance(node, (ast.Tuple, ast.List, ast.Set)) else [node]
    return {v.value for v in values
            if isinstance(v, ast.Constant) and v.value in families.NAMES}


def _switches(path):
    """Yield ``(line, source)`` of every test of a family name in one module."""
    source = path.read_text()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare):
            operands = [node.left] + node.comparators
            if any(_names_in(o) for o in operands):
                yield node.lineno, ast.get_source_segment(source, node)
        elif isinstance(node, ast.Dict):
            for key in node.keys:
                if key is not None and _names_in(key):
                    yield key.lineno, f'{{{ast.get_source_segment(source, key)}: ...}}'

        elif isinstance(node, ast.match_case):
            if any(isinstance(p, ast.MatchValue) and _names_in(p.value)
                   for p in ast.walk(node.pattern)):
                yield node.pattern.lineno, ast.get_source_segment(source, node.pattern)


def test_no_family_switch_outside_the_registry():
    found = []
    for path in sorted(PACKAGE.rglob('*.py')):
        if REGISTRY in path.parents:
            continue
        rel = path.relative_to(PACKAGE).as_posix()
        found += [f'{rel}:{line}: {text}' for line, text in _switches(path)
                  if (rel, text) not in NOT_A_FAMILY_SWITCH]
    assert not found, ('a model family is tested by name outside skobj_ros/families (read '
                       'it from the family instead):\n' + '\n'.join(found))


def test_the_switch_finder_finds_switches(tmp_path):
    # The test above is only as good as its finder: each way of switching is caught.
    module = tmp_path / 'm.py'
    module.write_text("if meta.model_type == 'cnn2d':\n    pass\n"
                      "x = 1 if 'pc3d' != kind else 2\n"
                      "ok = kind in ('cnn2d', 'other')\n"
                      "table = {'pc3d': 1}\n"
                      "match kind:\n    case 'cnn2d':\n        pass\n"
                      "fine = make(model_type='cnn2d')\n")
    assert sorted(line for line, _ in _switches(module)) == [1, 3, 4, 5, 7]


def _module_of(path):
    rel = path.relative_to(PACKAGE.parent).with_suffix('')
    parts = rel.parts[:-1] if rel.name == '__init__' else rel.parts
    return '.'.join(parts)


def _import_graph():
    """Map each module to the package modules it imports (anywhere in it, lazy ones too)."""
    modules = {_module_of(p): p for p in PACKAGE.rglob('*.py')}
    # Compiled extensions (``backends/_stem``) are modules too, and import nothing.
    extensions = {_module_of(p.with_name(p.name.split('.')[0] + '.py'))
                  for p in PACKAGE.rglob('*.so')}
    graph = {}
    for name, path in modules.items():
        package = name if path.name == '__init__.py' else name.rpartition('.')[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ''
                if node.level:
                    base = '.'.join(package.split('.')[:len(package.split('.')) - node.level + 1]
                                    + ([base] if base else []))
                for alias in node.names:  # ``from a import b``: module a.b if it is one, else a
                    full = f'{base}.{alias.name}'
                    targets.add(full if full in modules or full in extensions else base)
        graph[name] = {t for t in targets if t in modules and t != name}
    return graph


def _cycle(graph, start):
    """Return one import path from ``start`` back to itself, or None."""
    stack, seen = [(start, [start])], set()
    while stack:
        node, path = stack.pop()
        for nxt in graph[node]:
            if nxt == start:
                return path + [start]
            if nxt not in seen:
                seen.add(nxt)
                stack.append((nxt, path + [nxt]))
    return None


@pytest.mark.parametrize('package', ['families', 'networks', 'encoding', 'backends'])
def test_no_import_cycle_through_the_model_layers(package):
    graph = _import_graph()
    prefix = f'skobj_ros.{package}'
    cycles = [c for m in sorted(graph) if m.startswith(prefix) for c in [_cycle(graph, m)] if c]
    assert not cycles, 'import cycle: ' + ' -> '.join(cycles[0])


@pytest.fixture(scope='module')
def clip():
    return generate_clip(0, np.random.default_rng(0))


@pytest.mark.parametrize('name', families.NAMES)
def test_every_family_runs_end_to_end_from_its_registry_entry(name, tmp_path, clip):
    family = families.get(name)
    path = tmp_path / f'{name}.safetensors'
    assert make_checkpoint(['--out', str(path), '--family', name, '--num-classes', '5']
                           + SMALL[name]) == 0
    model, meta, _ = load_checkpoint(path)
    # Network, encoder and backends all come from the family's entry.
    assert meta.family is family and isinstance(model, family.network)
    assert families.of_network(model) is family
    window = pipeline_for(meta)(dict(clip))['imgs']
    assert window.shape == meta.input_shape and window.ndim == family.window_ndim
    eager = make_backend('eager', model)
    assert isinstance(eager, family.eager)
    name_of_input = 'skeleton image' if family.window_ndim == 3 else 'window'
    for kind in ('fp32', 'auto'):
        backend = make_backend(kind, model, meta.input_shape)
        assert backend.engine in family.auto_engines
        np.testing.assert_allclose(backend(window), eager(window), atol=backend.tolerance)
        # A wrong input is refused naming what the family takes, before any engine sees it.
        for bad, why in ((window[None], f'expected one {name_of_input} '),
                         (window[:-1], f'{name_of_input} has {window.shape[0] - 1} channels')):
            with pytest.raises(ValueError, match=why):
                backend(bad)
    # The training encoder is the same family's, with augmentation.
    train_window = pipeline_for(meta, train=True, rng=np.random.default_rng(1))(dict(clip))
    assert train_window['imgs'].shape == meta.input_shape


@pytest.mark.parametrize('name', families.NAMES)
def test_every_family_declares_consistent_rules(name):
    family = families.get(name)
    assert set(family.engines) <= set(ENGINES)
    assert set(family.auto_engines) <= set(family.engines)
    assert set(family.precisions) <= {'bf16', 'fp32'}
    assert family.train_defaults['object_mode'] == family.object_modes[0]
    # Settings are owned by exactly one family; a meta of this family refuses the others'.
    for other in families.FAMILIES.values():
        if other is not family:
            assert not set(other.settings) & set(family.settings)
    meta = ModelMeta(class_names=['a', 'b'], model_type=name, **family.bringup)
    assert meta.input_shape == family.input_shape(meta)
    for preset in family.train_presets:
        args = type('Args', (), {'model': name, 'preset': preset})()
        config = config_from_args(args)
        assert isinstance(config, TrainConfig) and config.model == name
        fitted = dict(family.bringup)
        assert make_meta(config, ['a', 'b'], meta.object_classes, {}, fitted).family is family
    assert rows_of(name) and all(r[1] == 'skeleton' or r[2] in family.object_modes
                                 for r in rows_of(name))


def test_registry_lookups():
    assert families.NAMES == ('pc3d', 'cnn2d') and families.DEFAULT == 'pc3d'
    with pytest.raises(ValueError, match="model_type='rnn': must be one of"):
        families.get('rnn')
    assert families.of_meta(object()) is families.get(families.DEFAULT)
    assert [f.title for f in families.by_paper_column()] == ['2D-CNN', 'PC3D']
