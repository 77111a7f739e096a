"""
What every command line of the package shares: its program name as invoked, defaults in --help.

``python -m skobj_ros infer-bag``, ``skobj_ros infer-bag`` and ``ros2 run
skobj_ros infer_bag`` run the same tool; its usage line names the one the
user typed (:func:`program`, told by :mod:`skobj_ros.__main__` through
:func:`invoked_as`), and every option's default is shown by
:class:`HelpFormatter`, so the help never disagrees with the code.
"""

import argparse
import sys

#: How this process was started: the text before the command in a usage line, and whether
#: commands are spelled as ROS executables (underscores).
_INVOKED = {'prefix': 'python -m skobj_ros', 'ros2': False}


def invoked_as(prefix, ros2=False):
    """Record how the process was started (``skobj_ros.__main__`` calls this)."""
    _INVOKED.update(prefix=prefix, ros2=ros2)


def program(command):
    """Return ``command``'s name in a usage line, as the user invoked it."""
    name = command.replace('-', '_') if _INVOKED['ros2'] else command
    return f'{_INVOKED["prefix"]} {name}'


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's defaults formatter, quiet where a default says nothing (None, off flags)."""

    def _get_help_string(self, action):
        text = action.help or ''
        if (action.default is None or action.default is False
                or action.default == argparse.SUPPRESS or '%(default)' in text
                or 'default' in text or isinstance(action, argparse._HelpAction)):
            return text
        return text + ' (default: %(default)s)'


class CommandParser(argparse.ArgumentParser):
    """An ArgumentParser whose options without a help text still show their default."""

    def add_argument(self, *args, **kwargs):
        """Add an option; one with a default and no help gets ``(default: ...)`` as its help."""
        default = kwargs.get('default')
        if not kwargs.get('help') and default is not None and default is not False:
            kwargs['help'] = '(default: %(default)s)'
        return super().add_argument(*args, **kwargs)


def command_parser(command, **kwargs):
    """Return the ArgumentParser of ``command`` (program name as invoked, defaults shown)."""
    kwargs.setdefault('formatter_class', HelpFormatter)
    return CommandParser(prog=program(command), **kwargs)


#: The notes this process has printed: each old spelling is named once, however often used.
_NOTED = set()


def note_once(text):
    """Print ``note: text`` on stderr once per process (an old spelling that still works)."""
    if text not in _NOTED:
        _NOTED.add(text)
        print(f'note: {text}', file=sys.stderr)


def _renamed_note(old, new):
    return f'{old} is now {new}; the old spelling still works for this release only'


class _Renamed(argparse.Action):
    """A flag's old spelling: its value goes where the new flag's goes, with one note."""

    def __init__(self, option_strings, dest, new=None, **kwargs):
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        note_once(_renamed_note(option_string, self.new))
        setattr(namespace, self.dest, self.const if self.nargs == 0 else values)


def renamed(parser, old, new, dest, flag=False, **kwargs):
    """
    Accept ``old`` as a hidden spelling of ``new`` (value to ``dest``) for one release.

    ``flag``: the old spelling takes no value (a switch that stores True).
    Using it prints one note naming the new spelling.
    """
    if flag:
        kwargs.update(nargs=0, const=True)
    parser.add_argument(old, dest=dest, action=_Renamed, new=new, help=argparse.SUPPRESS,
                        **kwargs)


class _FamilyAsModel(argparse.Action):
    """``--model pc3d``, the family under its old name: kept for one release, with a note."""

    def __init__(self, option_strings, dest, names=(), many=False, **kwargs):
        self.names, self.many = tuple(names), many
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        given = [v.strip() for v in values.split(',')] if self.many else [values]
        if not all(v in self.names for v in given):
            parser.error(f'{option_string} {values}: --model is a checkpoint path; the model '
                         f'family is --family ({", ".join(self.names)})')
        note_once(f'--model {values} is now --family {values} (--model names a checkpoint in '
                  'every command); the old spelling still works for this release only')
        setattr(namespace, self.dest, values)


def family_as_model(parser, dest, names, many=False):
    """Accept the old ``--model FAMILY`` of a command whose family is now ``--family``."""
    parser.add_argument('--model', dest=dest, action=_FamilyAsModel, names=names, many=many,
                        help=argparse.SUPPRESS)


def aliased_argument(parser, positional, flag='--out', text=None):
    """
    Add ``flag`` and, hidden from ``--help``, the positional argument it replaced.

    What :func:`positional_alias` resolves after parsing (one release of the
    old spelling; see there).
    """
    parser.add_argument(positional, nargs='?', help=argparse.SUPPRESS)
    parser.add_argument(flag, help=text)


def positional_alias(parser, args, positional, flag='--out', what='output'):
    """
    Resolve a path given positionally (the old way) or as ``flag``; return it.

    The positional spelling is kept for one release with a note; both at
    once must agree.  Neither is a usage error.
    """
    old = getattr(args, positional, None)
    new = getattr(args, flag.lstrip('-').replace('-', '_'), None)
    if old is not None:
        note_once(f'the {what} is {flag} now; the {what} as a positional argument still '
                  'works for this release only')
        if new is not None and new != old:
            parser.error(f'two {what}s: {old} and {flag} {new}')
        new = old
    if new is None:
        parser.error(f'the following arguments are required: {flag}')
    return new
