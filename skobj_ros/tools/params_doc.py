"""
The README's parameter tables, rendered from the parameter tables themselves.

The recognizer's parameters live in one table (:data:`skobj_ros.core.params.PARAMS`)
and ``mask_centers``' in its own; the README shows both between marker
comments (``<!-- params:recognizer -->`` ... ``<!-- /params:recognizer -->``)
whose content this module writes. ``test/test_docs.py`` fails when the
README and the tables differ, so a parameter is documented by adding its
``Param(...)`` line and running::

    python -m skobj_ros.tools.params_doc --write

(``--check`` exits 1 naming the table that differs; no option prints them).
"""

import argparse
from pathlib import Path
import re
import sys

#: The README of the source tree this module belongs to.
README = Path(__file__).resolve().parents[2] / 'README.md'


def tables():
    """Return ``{table name: params}`` for every table the README shows."""
    from skobj_ros.core.params import PARAMS
    from skobj_ros.nodes.mask_centers_node import PARAMS as MASK_PARAMS
    return {'recognizer': PARAMS, 'mask_centers': MASK_PARAMS}


def _value(value):
    if isinstance(value, bool):
        return '`true`' if value else '`false`'
    if isinstance(value, str):
        return f'`{value}`' if value else '`""`'
    if isinstance(value, (list, tuple)):
        return '`[' + ', '.join(value) + ']`'
    if isinstance(value, float) and abs(value) >= 1e6:
        return f'`{value:g}`'
    return f'`{value!r}`'


def _range(param):
    if param.choices is not None:
        return ', '.join(_value(c) for c in param.choices)
    if param.bounds is not None:
        lo, hi = param.bounds
        return f'{_value(lo)} .. {_value(hi)}'
    return ''


def render_table(params):
    """Return the markdown table of ``params``: one row per parameter, in table order."""
    rows = ['| name | default | runtime | range | meaning |', '|---|---|---|---|---|']
    for p in params:
        meaning = p.description.replace('|', '\\|')
        rows.append(f'| `{p.name}` | {_value(p.default)} | {"no" if p.read_only else "yes"} | '
                    f'{_range(p)} | {meaning} |')
    return '\n'.join(rows)


def _block(name):
    return re.compile(rf'(<!-- params:{name} -->\n)(.*?)(<!-- /params:{name} -->)', re.S)


def differences(text):
    """Return the names of the tables whose block in ``text`` is missing or differs."""
    wrong = []
    for name, params in tables().items():
        match = _block(name).search(text)
        if match is None or match.group(2).strip() != render_table(params):
            wrong.append(name)
    return wrong


def rewrite(text):
    """Return ``text`` with every table block replaced by its rendered table."""
    for name, params in tables().items():
        block = _block(name)
        if block.search(text) is None:
            raise ValueError(f'README has no <!-- params:{name} --> ... <!-- /params:{name} --> '
                             'block')
        text = block.sub(lambda m: m.group(1) + render_table(params) + '\n' + m.group(3), text)
    return text


def main(argv=None):
    """Print the tables, or check / rewrite the README's blocks (exit 1 / 2 on failure)."""
    parser = argparse.ArgumentParser(
        prog='python -m skobj_ros.tools.params_doc',
        description="Render the README's parameter tables from the parameter tables.")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument('--check', action='store_true',
                      help='exit 1 when a README table differs from its parameter table')
    mode.add_argument('--write', action='store_true', help="rewrite the README's table blocks")
    parser.add_argument('--readme', default=str(README), help='default: %(default)s')
    args = parser.parse_args(argv)
    if not (args.check or args.write):
        for name, params in tables().items():
            print(f'<!-- params:{name} -->\n{render_table(params)}\n<!-- /params:{name} -->\n')
        return 0
    path = Path(args.readme)
    text = path.read_text()
    if args.check:
        wrong = differences(text)
        for name in wrong:
            print(f'{path}: the {name} parameter table differs from the code; run '
                  'python -m skobj_ros.tools.params_doc --write', file=sys.stderr)
        return 1 if wrong else 0
    try:
        path.write_text(rewrite(text))
    except ValueError as exc:
        print(f'params_doc: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
