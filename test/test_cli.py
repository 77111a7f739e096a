"""The command line as a user meets it: names, usage lines, defaults in --help, what is on PATH."""

import argparse
import importlib
import sys

import pytest
from skobj_ros.__main__ import canonical, COMMANDS, console_scripts, main, ROS_NODES, run_tool
from skobj_ros.core.params import TABLES


def help_of(argv, capsys):
    """Return what ``--help`` of ``argv`` prints (argparse exits 0, the nodes return 0)."""
    try:
        code = main(argv + ['--help'])
    except SystemExit as exc:
        code = exc.code
    assert code == 0, argv
    return capsys.readouterr().out


def test_every_command_is_dashed_and_found_with_underscores_too(capsys):
    assert all('_' not in name for name in COMMANDS)
    for name in COMMANDS:
        assert canonical(name) == name and canonical(name.replace('-', '_')) == name
    assert 'usage: python -m skobj_ros mask-centers' in help_of(['mask-centers'], capsys)
    assert 'usage: python -m skobj_ros mask-centers' in help_of(['mask_centers'], capsys)
    assert 'usage: python -m skobj_ros infer-bag' in help_of(['infer_bag'], capsys)
    assert main(['no-such-tool']) == 2


def test_usage_names_the_program_as_invoked(monkeypatch, capsys):
    monkeypatch.setattr(sys, 'argv', ['/ws/install/skobj_ros/lib/skobj_ros/infer_bag', '--help'])
    with pytest.raises(SystemExit):
        run_tool()
    assert 'usage: ros2 run skobj_ros infer_bag' in capsys.readouterr().out
    monkeypatch.setattr(sys, 'argv', ['/venv/bin/skobj_ros'])
    assert 'usage: skobj_ros render' in help_of(['render'], capsys)
    monkeypatch.setattr(sys, 'argv', ['/src/skobj_ros/__main__.py'])
    assert 'usage: python -m skobj_ros render' in help_of(['render'], capsys)


@pytest.mark.parametrize('command', sorted(set(COMMANDS) - set(ROS_NODES)))
def test_every_help_shows_its_defaults(command, capsys):
    text = help_of([command], capsys)
    assert f'usage: python -m skobj_ros {command}' in text
    assert 'default' in text, text


def test_defaults_come_from_the_parser(capsys):
    text = ' '.join(help_of(['synth'], capsys).split())
    assert '(default: 1400)' in text and '(default: data/synth.pkl)' in text
    assert 'master seed (default: 0)' in text  # 0 is a default too
    text = ' '.join(help_of(['demo'], capsys).split())
    assert '(default: 60.0)' in text


@pytest.mark.parametrize('command', sorted(ROS_NODES))
def test_node_help_lists_every_parameter_of_its_table(command, capsys):
    text = help_of([command], capsys)
    table = TABLES[ROS_NODES[command]]
    for param in table:
        line = next(x for x in text.splitlines() if x.startswith(f'  {param.name} ('))
        assert f'default {param.default!r}' in line
        for choice in param.choices or ():
            assert repr(choice) in line
    assert 'config/' not in text  # no path an install lacks


def test_a_pip_install_puts_only_skobj_ros_on_path():
    assert console_scripts(ros_executables=False) == ['skobj_ros = skobj_ros.__main__:main']
    names = {line.split(' = ')[0] for line in console_scripts()}
    assert names == {name.replace('-', '_') for name in COMMANDS} | {'skobj_ros'}


class _Terminal:
    """A stderr that says it is a terminal, keeping what is written."""

    def __init__(self):
        self.text = ''

    def write(self, text):
        self.text += text

    def flush(self):
        pass

    def isatty(self):
        return True


def test_progress_bars_go_to_a_terminal_only_and_no_progress_turns_them_off(monkeypatch,
                                                                            tmp_path, capsys):
    from skobj_ros.tools import synth as synth_cli
    argv = ['--out', str(tmp_path / 's.pkl'), '--train', '4', '--test', '2']
    terminal = _Terminal()
    monkeypatch.setattr(sys, 'stderr', terminal)
    assert synth_cli.main(argv) == 0
    assert 'synth:' in terminal.text and '/6 ' in terminal.text  # the bar, whatever it reached
    terminal.text = ''
    assert synth_cli.main(argv + ['--no-progress']) == 0
    assert terminal.text == ''
    assert synth_cli.main(argv + ['--quiet']) == 0  # the old spelling, kept
    assert terminal.text == ''
    monkeypatch.undo()
    assert synth_cli.main(argv) == 0  # pytest's stderr is no terminal: no bar
    assert 'clip/s' not in capsys.readouterr().err


def parsers():
    """Return ``{command: its ArgumentParser}`` of every command but the nodes (none is run)."""
    class Built(Exception):
        """Carries the parser a command built, before it parses anything."""

    def stop(self, args=None, namespace=None):
        raise Built(self)
    found = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(argparse.ArgumentParser, 'parse_args', stop)
        mp.setattr(argparse.ArgumentParser, 'parse_known_args', stop)
        for name, (module, function, _) in COMMANDS.items():
            if name in ROS_NODES:
                continue
            with pytest.raises(Built) as built:
                getattr(importlib.import_module(module), function)([])
            found[name] = built.value.args[0]
    return found


def _kind(action):
    """Return what a flag's value is: a switch, a number, a word from a list, or free text."""
    if action.nargs == 0:
        return 'switch'
    if action.type in (int, float):
        return 'number'
    return 'choice' if action.choices else 'text'


def _value(action):
    """Return the coarse kind (a word, listed or not, is text) two commands must agree on."""
    kind = _kind(action)
    return 'text' if kind == 'choice' else kind


#: Flags whose one meaning is spelled out: each is checked in every command that has it.
MEANINGS = {
    '--model': 'text',     # a checkpoint path (the model family is --family)
    '--out': 'text',       # the output path
    '--windows': 'number',  # a count of windows
    '--cameras': 'text',   # camera names (demo: --num-cameras N)
    '--classes': 'text',   # a class names file (make-checkpoint: --num-classes N)
    '--objects': 'text',   # the object topic (demo: --object-source)
    '--segments': 'text',  # a segments file (demo-source: --actions N)
    '--size': 'number',    # the network's input size (render: --frame-size WxH)
    '--labels': 'choice',  # the label set, actions or verbs (fit-task-model: --segments CSV)
}


def test_no_flag_name_has_two_meanings_across_the_commands():
    kinds, detail = {}, {}
    for command, parser in parsers().items():
        for action in parser._actions:
            if action.help == argparse.SUPPRESS:
                continue  # an old spelling, kept for one release
            for flag in action.option_strings:
                kinds.setdefault(flag, {}).setdefault(_value(action), []).append(command)
                detail.setdefault(flag, set()).add(_kind(action))
    clashes = {flag: by for flag, by in kinds.items() if len(by) > 1}
    assert clashes == {}
    wrong = {flag: kind for flag, kind in detail.items()
             if flag in MEANINGS and kind != {MEANINGS[flag]}}
    assert wrong == {}
    family_commands = ('train', 'ablation', 'make-checkpoint')
    assert not set(kinds['--model']['text']) & set(family_commands)


def test_every_output_is_out(capsys):
    for command, parser in parsers().items():
        positional = [a.dest for a in parser._actions if not a.option_strings
                      and a.help != argparse.SUPPRESS]
        assert not [d for d in positional if d in ('out', 'path')], command


def test_the_old_spellings_still_work_with_one_note(tmp_path, capsys):
    from skobj_ros.cli import _NOTED
    from skobj_ros.tools import make_checkpoint
    _NOTED.clear()
    old = tmp_path / 'old.safetensors'
    new = tmp_path / 'new.safetensors'
    args = ['--base-channels', '4', '--size', '16', '--clip-len', '8']
    assert make_checkpoint.main([str(old), '--model', 'pc3d', '--classes', '5'] + args) == 0
    err = capsys.readouterr().err
    assert '--model pc3d is now --family pc3d' in err and '--classes is now --num-classes' in err
    assert 'the output is --out now' in err
    assert make_checkpoint.main(['--out', str(new), '--family', 'pc3d', '--num-classes', '5']
                                + args) == 0
    assert old.read_bytes() == new.read_bytes()  # the same file either way
    assert capsys.readouterr().err == ''
    with pytest.raises(SystemExit) as exc:  # a checkpoint is never a family
        make_checkpoint.main(['--out', str(new), '--model', str(old)])
    assert exc.value.code == 2
    assert '--model is a checkpoint path; the model family is --family' in capsys.readouterr().err
