"""
``python -m skobj_ros``: the one command-line entry for every tool of the package.

Commands are spelled with dashes (``infer-bag``, ``mask-centers``) and are
also found with underscores (``infer_bag``), the spelling ROS executables
need. :data:`COMMANDS` is also the table of ``ros2 run skobj_ros <tool>``
executables: under colcon, setup.py installs one console script per
command into ``lib/skobj_ros`` (``infer-bag`` -> ``infer_bag``), each
running :func:`run_tool`; a pip install puts only ``skobj_ros`` on PATH.
A new tool is one line in COMMANDS.
"""

import importlib
import os
import sys

#: subcommand -> (module, function, one-line help). Modules are imported only when used,
#: so ``--help`` and light tools do not pay for torch or rclpy.
COMMANDS = {
    'recognizer': ('skobj_ros.nodes.entry', 'recognizer',
                   'run the online recognizer node (takes --ros-args ...)'),
    'make-checkpoint': ('skobj_ros.tools.make_checkpoint', 'main',
                        'write a checkpoint with deterministic random weights (bring-up, tests)'),
    'synth': ('skobj_ros.tools.synth', 'main',
              'generate a synthetic assembly data set (pickle)'),
    'stream-windows': ('skobj_ros.tools.stream_windows', 'main',
                       'append windows cut from synthetic continuous streams to a data set'),
    'import-ikea-asm': ('skobj_ros.tools.import_ikea_asm', 'main',
                        'import the IKEA ASM release (annotation pickle, or one scan as a bag)'),
    'make-dataset': ('skobj_ros.tools.make_dataset', 'main',
                     'bags of your own cell + their labels (CSV or topic) -> annotation pickle'),
    'train': ('skobj_ros.tools.train', 'main',
              'train a model (PC3D or 2D-CNN) on an annotation pickle'),
    'evaluate': ('skobj_ros.tools.evaluate', 'main',
                 'mAcc / top-1 / confusion matrix of a model'),
    'ablation': ('skobj_ros.tools.ablation', 'main',
                 "train and evaluate the paper's ablation rows"),
    'demo': ('skobj_ros.tools.demo', 'main', 'live demo: recognizer vs a synthetic cell over DDS'),
    'demo-source': ('skobj_ros.tools.demo_source', 'main',
                    'publish a scripted synthetic assembly stream in real time'),
    'record': ('skobj_ros.nodes.recorder_node', 'main', 'record topics into a bag (MCAP/sqlite3)'),
    'replay': ('skobj_ros.nodes.replayer_node', 'main',
               'replay a bag (--rate, --loop, --clock for use_sim_time)'),
    'infer-bag': ('skobj_ros.tools.infer_bag', 'main',
                  'recognize a bag offline (JSON lines; top-1/mAcc with ground truth)'),
    'perturb': ('skobj_ros.tools.perturb', 'main',
                'a bag through a real camera pipeline: noise, bystanders, lost objects, fps'),
    'stream-report': ('skobj_ros.tools.stream_report', 'main',
                      'stream scores per bag and pooled: top-1, segment F1, delay, switches'),
    'fit-task-model': ('skobj_ros.tools.fit_task_model', 'main',
                       "the station's task model (next action, durations) from labelled bags"),
    'make-demo-bag': ('skobj_ros.tools.make_demo_bag', 'main',
                      'write the synthetic demo bag (skeletons, objects, ground truth)'),
    'export-onnx': ('skobj_ros.tools.export_onnx', 'main',
                    'export a checkpoint to ONNX (opset 17, dynamic batch, metadata), checked'),
    'quantize': ('skobj_ros.tools.quantize', 'main',
                 'int8 post-training quantization of a checkpoint (CHECKPOINT.int8.onnx)'),
    'bench': ('skobj_ros.tools.bench', 'main',
              'benchmark backends, encoder, online node, infer-bag (--json, --quick)'),
    'mask-centers': ('skobj_ros.nodes.entry', 'mask_centers',
                     'run the mask -> object centers node (takes --ros-args ...)'),
    'render': ('skobj_ros.tools.render', 'main',
               'render a bag to a video: skeletons, objects, recognized and true labels'),
}

#: Commands that are rclpy nodes -> their node name (and parameter table in
#: ``core.params.TABLES``): they take ``--ros-args`` and get argv[0] prepended.
ROS_NODES = {'recognizer': 'recognizer', 'mask-centers': 'mask_centers'}


def ros2_name(command):
    """Return the ``ros2 run`` executable name of ``command`` (ROS names take no dashes)."""
    return command.replace('-', '_')


def canonical(name):
    """Return the COMMANDS key ``name`` means (``infer_bag`` and ``infer-bag`` alike), or None."""
    name = name.replace('_', '-')
    return name if name in COMMANDS else None


def console_scripts(ros_executables=True):
    """
    Return setup.py's console_scripts: ``skobj_ros``, and with ``ros_executables`` every tool.

    The per-tool scripts are what ``ros2 run skobj_ros <tool>`` starts
    (``lib/skobj_ros`` under colcon); on a pip install they would put
    generic names (``train``, ``demo``, ``record``) on PATH, so there only
    ``skobj_ros`` is installed.
    """
    tools = [f'{ros2_name(name)} = skobj_ros.__main__:run_tool' for name in COMMANDS]
    return (tools if ros_executables else []) + ['skobj_ros = skobj_ros.__main__:main']


def run_tool():
    """Run the command named by this executable (``lib/skobj_ros/infer_bag`` = infer-bag)."""
    from skobj_ros.cli import invoked_as
    invoked_as('ros2 run skobj_ros', ros2=True)
    try:
        name = canonical(os.path.basename(sys.argv[0]))
        return main([name or os.path.basename(sys.argv[0])] + sys.argv[1:], _invoked=True)
    finally:
        invoked_as('python -m skobj_ros')  # a test calling this leaves no trace


def node_help(command):
    """Return ``command``'s --help: its usage and every parameter of its table."""
    import textwrap
    from skobj_ros.cli import program
    from skobj_ros.core.params import TABLES
    node = ROS_NODES[command]
    lines = [f'usage: {program(command)} [--ros-args -p NAME:=VALUE --params-file FILE '
             '-r FROM:=TO ...]', '',
             f'Runs the {node} node; parameters (-p NAME:=VALUE or a params file; '
             '"start" = read when configured/started, not changeable while running):', '']
    for p in TABLES[node]:
        kind = 'string[]' if p.kind is list else p.kind.__name__
        facts = [kind, f'default {p.default!r}']
        if p.choices:
            facts.append('one of ' + ', '.join(repr(c) for c in p.choices))
        if p.bounds:
            facts.append(f'range [{p.bounds[0]}, {p.bounds[1]}]')
        if p.read_only:
            facts.append('start')
        lines.append(f'  {p.name} ({"; ".join(facts)})')
        lines += textwrap.wrap(p.description, 92, initial_indent=' ' * 6,
                               subsequent_indent=' ' * 6)
    return '\n'.join(lines)


def print_help(stream=sys.stdout):
    """Print the list of subcommands."""
    from skobj_ros.cli import program
    print(f'usage: {program("COMMAND")} [ARGS...]   ({program("COMMAND")} --help)', file=stream)
    print('\ncommands:', file=stream)
    for name, (_, _, text) in COMMANDS.items():
        print(f'  {name:<16} {text}', file=stream)


def _invocation():
    """Tell skobj_ros.cli how this process was started (``python -m`` or the script)."""
    from skobj_ros.cli import invoked_as
    script = os.path.basename(sys.argv[0]) == 'skobj_ros'  # the console script
    invoked_as('skobj_ros' if script else 'python -m skobj_ros')


def main(argv=None, _invoked=False):
    """Run the subcommand named first in ``argv``; return its exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not _invoked:
        _invocation()
    if not argv or argv[0] in ('-h', '--help', 'help'):
        print_help()
        return 0
    name, rest = canonical(argv[0]), argv[1:]
    if name is None:
        print(f'skobj_ros: unknown command {argv[0]!r}', file=sys.stderr)
        print_help(sys.stderr)
        return 2
    module, func, _ = COMMANDS[name]
    if name in ROS_NODES:
        if rest and rest[0] in ('-h', '--help'):
            print(node_help(name))
            return 0
        rest = [sys.argv[0]] + rest  # rclpy expects argv[0]
    try:
        code = getattr(importlib.import_module(module), func)(rest)
    except KeyboardInterrupt:  # Ctrl-C before a tool installed its own handling (imports)
        return 130
    return int(code or 0)


if __name__ == '__main__':
    sys.exit(main())
