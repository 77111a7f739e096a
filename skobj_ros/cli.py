"""
What every command line of the package shares: its program name as invoked, defaults in --help.

``python -m skobj_ros infer-bag``, ``skobj_ros infer-bag`` and ``ros2 run
skobj_ros infer_bag`` run the same tool; its usage line names the one the
user typed (:func:`program`, told by :mod:`skobj_ros.__main__` through
:func:`invoked_as`), and every option's default is shown by
:class:`HelpFormatter`, so the help never disagrees with the code.
"""

import argparse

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
