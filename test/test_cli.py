"""The command line as a user meets it: names, usage lines, defaults in --help, what is on PATH."""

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


def test_progress_bars_go_to_a_terminal_only_and_quiet_turns_them_off(monkeypatch, tmp_path,
                                                                      capsys):
    from skobj_ros.tools import synth as synth_cli
    argv = ['--out', str(tmp_path / 's.pkl'), '--train', '4', '--test', '2']
    terminal = _Terminal()
    monkeypatch.setattr(sys, 'stderr', terminal)
    assert synth_cli.main(argv) == 0
    assert 'synth:' in terminal.text and '/6 ' in terminal.text  # the bar, whatever it reached
    terminal.text = ''
    assert synth_cli.main(argv + ['--quiet']) == 0
    assert terminal.text == ''
    monkeypatch.undo()
    assert synth_cli.main(argv) == 0  # pytest's stderr is no terminal: no bar
    assert 'clip/s' not in capsys.readouterr().err
