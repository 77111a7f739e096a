"""
``python -m skobj_ros``: the one command-line entry for every tool of the package.

:data:`COMMANDS` is also the table of ``ros2 run skobj_ros <tool>`` executables:
setup.py installs one console script per command into ``lib/skobj_ros``,
named with underscores (``infer-bag`` -> ``infer_bag``), each running
:func:`run_tool`. A new tool is one line in COMMANDS.
"""

import importlib
import os
import sys

#: subcommand -> (module, function, one-line help). Modules are imported only when used,
#: so ``--help`` and light tools do not pay for torch or rclpy.
COMMANDS = {
    'recognizer': ('skobj_ros.nodes.recognizer_node', 'main',
                   'run the online recognizer node (takes --ros-args ...)'),
    'make-checkpoint': ('skobj_ros.networks.checkpoint', 'main',
                        'write a checkpoint with deterministic random weights (bring-up, tests)'),
    'synth': ('skobj_ros.datasets.synth', 'main',
              'generate a synthetic assembly data set (pickle)'),
    'import-ikea-asm': ('skobj_ros.datasets.ikea_asm', 'main',
                        'import the IKEA ASM release (annotation pickle, or one scan as a bag)'),
    'make-dataset': ('skobj_ros.datasets.make_dataset', 'main',
                     'bags of your own cell + their labels (CSV or topic) -> annotation pickle'),
    'train': ('skobj_ros.training.train', 'main', 'train PC3D on an annotation pickle'),
    'evaluate': ('skobj_ros.training.evaluate', 'main',
                 'mAcc / top-1 / confusion matrix of a model'),
    'ablation': ('skobj_ros.training.ablation', 'main',
                 "train and evaluate the paper's ablation rows"),
    'demo': ('skobj_ros.tools.demo', 'main', 'live demo: recognizer vs a synthetic cell over DDS'),
    'demo-source': ('skobj_ros.tools.demo', 'source_main',
                    'publish a scripted synthetic assembly stream in real time'),
    'record': ('skobj_ros.nodes.recorder_node', 'main', 'record topics into a bag (MCAP/sqlite3)'),
    'replay': ('skobj_ros.nodes.replayer_node', 'main',
               'replay a bag (--rate, --loop, --clock for use_sim_time)'),
    'infer-bag': ('skobj_ros.bags.infer_cli', 'main',
                  'recognize a bag offline (JSON lines; top-1/mAcc with ground truth)'),
    'stream-report': ('skobj_ros.tools.stream_report', 'main',
                      'stream scores per bag and pooled: top-1, segment F1, delay, switches'),
    'make-demo-bag': ('skobj_ros.bags.demo_bag', 'main',
                      'write the synthetic demo bag (skeletons, objects, ground truth)'),
    'bench': ('skobj_ros.bench', 'main',
              'benchmark backends, encoder, online node, infer-bag (--json, --quick)'),
    'mask_centers': ('skobj_ros.nodes.mask_centers_node', 'main',
                     'run the mask -> object centers node (takes --ros-args ...)'),
    'render': ('skobj_ros.tools.render', 'main',
               'render a bag to a video: skeletons, objects, recognized and true labels'),
}

#: Commands that are rclpy nodes: they take ``--ros-args`` and get argv[0] prepended.
ROS_NODES = ('recognizer', 'mask_centers')

USAGE = 'usage: python -m skobj_ros COMMAND [ARGS...]   (python -m skobj_ros COMMAND --help)'


def ros2_name(command):
    """Return the ``ros2 run`` executable name of ``command`` (ROS names take no dashes)."""
    return command.replace('-', '_')


def console_scripts():
    """Return setup.py's console_scripts: one per command, plus ``skobj_ros`` itself."""
    return ([f'{ros2_name(name)} = skobj_ros.__main__:run_tool' for name in COMMANDS]
            + ['skobj_ros = skobj_ros.__main__:main'])


def run_tool():
    """Run the command named by this executable (``lib/skobj_ros/infer_bag`` = infer-bag)."""
    base = os.path.basename(sys.argv[0])
    name = base if base in COMMANDS else base.replace('_', '-')  # mask_centers is itself
    return main([name] + sys.argv[1:])


def print_help(stream=sys.stdout):
    """Print the list of subcommands."""
    print(USAGE, file=stream)
    print('\ncommands:', file=stream)
    for name, (_, _, text) in COMMANDS.items():
        print(f'  {name:<16} {text}', file=stream)


def main(argv=None):
    """Run the subcommand named first in ``argv``; return its exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ('-h', '--help', 'help'):
        print_help()
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f'skobj_ros: unknown command {name!r}', file=sys.stderr)
        print_help(sys.stderr)
        return 2
    module, func, _ = COMMANDS[name]
    if name in ROS_NODES:
        if rest and rest[0] in ('-h', '--help'):
            print(f'usage: python -m skobj_ros {name} [--ros-args -p NAME:=VALUE '
                  f'--params-file FILE -r FROM:=TO ...]\nParameters: see config/{name}.yaml '
                  'and README.')
            return 0
        rest = [sys.argv[0]] + rest  # rclpy expects argv[0]
    try:
        code = getattr(importlib.import_module(module), func)(rest)
    except KeyboardInterrupt:  # Ctrl-C before a tool installed its own handling (imports)
        return 130
    return int(code or 0)


if __name__ == '__main__':
    sys.exit(main())
