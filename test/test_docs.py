"""The user's manual stays true: generated parameter tables, every module named, live links."""

import ast
from pathlib import Path
import re

from skobj_ros.tools import params_doc

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'skobj_ros'
README = ROOT / 'README.md'
ARCHITECTURE = ROOT / 'docs' / 'architecture.md'


def package_modules():
    """
    Return every module of skobj_ros as its path under the package (``core/params.py``).

    A package's ``__init__.py`` counts only when it defines a function or class (re-exports
    and a docstring are the package's line, not a module of their own).
    """
    modules = []
    for path in sorted(PACKAGE.rglob('*.py')):
        rel = path.relative_to(PACKAGE).as_posix()
        if path.name == '__init__.py':
            tree = ast.parse(path.read_text())
            if not any(isinstance(n, (ast.FunctionDef, ast.ClassDef)) for n in tree.body):
                continue
        modules.append(rel)
    return modules


def test_readme_is_a_manual_not_a_notebook():
    assert len(README.read_text().splitlines()) <= 400


def test_readme_parameter_tables_are_the_code_tables():
    text = README.read_text()
    assert params_doc.differences(text) == [], (
        'README parameter table(s) differ from the code; run '
        'python -m skobj_ros.tools.params_doc --write')
    # the check is real: a changed default is caught
    assert params_doc.differences(text.replace('| `window_sec` | `1.5` |',
                                               '| `window_sec` | `3.0` |')) == ['recognizer']


def test_every_parameter_is_in_the_readme_once():
    text = README.read_text()
    for name, params in params_doc.tables().items():
        block = text.split(f'<!-- params:{name} -->')[1].split(f'<!-- /params:{name} -->')[0]
        for p in params:
            assert block.count(f'| `{p.name}` |') == 1, (name, p.name)


def test_architecture_names_every_module():
    text = ARCHITECTURE.read_text()
    modules = package_modules()
    assert len(modules) > 50  # the walk found the package
    missing = [m for m in modules if f'`{m}`' not in text]
    assert not missing, (
        f'docs/architecture.md does not name {len(missing)} module(s) of skobj_ros: '
        + ', '.join(missing) + ' (add one line "- `path` — what it is for" under its package)')


def test_manual_links_point_at_files():
    pages = [README] + sorted((ROOT / 'docs').glob('*.md'))
    broken = []
    for page in pages:
        for target in re.findall(r'\]\(([^)#\s]+)(?:#[^)]*)?\)', page.read_text()):
            if '://' in target:
                continue
            if not (page.parent / target).exists():
                broken.append(f'{page.relative_to(ROOT)} -> {target}')
    assert not broken, 'broken links: ' + ', '.join(broken)
