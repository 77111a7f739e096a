"""
The nodes' parameter tables: name, default (and so type), range or choices, docs.

One table per node: :data:`PARAMS` is the recognizer's,
:data:`MASK_CENTERS_PARAMS` mask_centers' (:data:`TABLES` names both).
Everything else derives from them: the node's rcl descriptors
(``nodes/params.py``), :class:`~skobj_ros.core.recognizer.RecognizerConfig`'s
defaults and validation, ``infer-bag -p NAME:=VALUE`` (:func:`resolve`) and
the test that keeps ``config/recognizer.yaml`` in step. No ROS here, so the
offline tools and the core use it without rclpy.

To add a parameter, add one ``Param(...)`` line below and its line in
``config/recognizer.yaml``, then run ``python -m skobj_ros.tools.params_doc
--write`` for the README's table (``test/test_docs.py`` checks it). The
type is the default's (bool, int, float, str, or a list = string array);
``read_only`` parameters are read by the lifecycle ``configure`` transition
(they pick the model, threads and QoS) and may change only while the node is
unconfigured; the others may change at any time.
"""

from dataclasses import dataclass
import difflib
from pathlib import Path
from typing import Any, Dict, Optional

from skobj_ros.core.persons import PERSON_SELECTION_CHOICES
from skobj_ros.layout import OBJECT_MODES

#: The keypoint score floor's range and default, written once: the node's parameter below,
#: the checkpoint field, training and the encoder's first transform
#: (:class:`~skobj_ros.encoding.pipeline.DropWeakJoints`) read them here. A joint scored below
#: the floor is missing; a checkpoint written before the floor existed means 0.
KEYPOINT_SCORE_RANGE = (0.0, 1.0)
KEYPOINT_SCORE_THRESHOLD = 0.3


@dataclass(frozen=True)
class Param:
    """One declared parameter: its default fixes its type."""

    name: str
    default: object
    description: str
    read_only: bool = False
    bounds: Optional[tuple] = None  # (min, max) for numbers, both inclusive
    choices: Optional[tuple] = None  # allowed strings
    # a path to a file of this kind (FILE_CHECKS), checked before torch loads
    file: Optional[str] = None

    @property
    def kind(self) -> Any:
        """Return the Python type of the value (list = array of strings)."""
        return type(self.default)


PARAMS = (
    Param('autostart', True,
          'configure and activate at start (false: wait unconfigured for lifecycle '
          'transitions on recognizer/change_state)', read_only=True),
    Param('model_path', '',
          'checkpoint (.safetensors), PC3D or 2D-CNN: the family, classes and encoding are read '
          'from it; empty = the bundled default model', read_only=True, file='checkpoint'),
    Param('backend', 'auto',
          'inference backend: auto (the fastest measured here at configure), eager (reference), '
          'fp32, bf16 (AMX / AVX512-BF16 CPUs), onnxruntime, openvino, int8 (OpenVINO on the '
          "checkpoint's .int8.onnx)", read_only=True,
          choices=('auto', 'eager', 'fp32', 'bf16', 'onnxruntime', 'openvino', 'int8')),
    Param('allow_int8', True,
          "auto may pick int8: the checkpoint's NAME.int8.onnx made by quantize (shipped for the "
          'bundled models), only if its held-out top-1 agreement with fp32 is >= 99 %',
          read_only=True),
    Param('num_threads', 0, 'torch intra-op threads; 0 = one per core', read_only=True,
          bounds=(0, 256)),
    Param('warmup', True, 'run one inference at start so the first window is not slow',
          read_only=True),
    Param('qos', 'sensor_data',
          'input QoS: sensor_data (best effort; reliable publishers connect too) or reliable',
          read_only=True, choices=('sensor_data', 'reliable')),
    Param('qos_depth', 100, 'input queue depth (messages kept per topic while busy)',
          read_only=True, bounds=(1, 10000)),
    Param('window_sec', 1.5, 'sliding window length, seconds of skeleton frames',
          bounds=(0.05, 60.0)),
    Param('stride_sec', 0.25, 'inference period on the ROS clock (use_sim_time works)',
          bounds=(0.01, 60.0)),
    Param('early_cut', True,
          'live: cut a window as soon as its last frame (with its objects) is in, instead of at '
          'the next stride tick, when that tick comes first (lower latency; off under sim time)'),
    Param('min_frames', 8, 'windows with fewer skeleton frames are skipped', bounds=(1, 10000)),
    Param('min_window_fill', 0.9,
          'windows whose frames span less than this fraction of window_sec are skipped: after a '
          'start or a reset the first label waits for a nearly full window; 0 = off',
          bounds=(0.0, 1.0)),
    Param('sync_slop', 0.05, 'max |stamp difference| pairing a skeleton frame with objects, s',
          bounds=(0.0, 10.0)),
    Param('object_mode', '', "'' = the model's mode, all, or most_relevant",
          choices=('',) + OBJECT_MODES),
    Param('object_score_threshold', 0.1, 'objects below this score are ignored',
          bounds=(0.0, 1.0)),
    Param('keypoint_score_threshold', KEYPOINT_SCORE_THRESHOLD,
          'joints scored below this are missing (crop box, heatmaps, skeleton image, worker '
          'rule); see README "Topic contract" for your estimator', bounds=KEYPOINT_SCORE_RANGE),
    Param('object_timeout_sec', 1.0,
          'no object message for this long = object stream silent (skeleton-only, warned)',
          bounds=(0.01, 3600.0)),
    Param('input_warn_sec', 5.0,
          'no message on the input topics for this long: one WARN naming the topics listened on '
          'and the nearest topics that have publishers (a wrong namespace or remap); 0 = off',
          bounds=(0.0, 3600.0)),
    Param('image_width', 1920, 'camera image width, pixels (off-image points are rejected)',
          bounds=(1, 100000)),
    Param('image_height', 1080, 'camera image height, pixels', bounds=(1, 100000)),
    Param('max_persons', 8, 'persons per window encoded (the most persistent tracks)',
          bounds=(1, 64)),
    Param('person_selection', 'worker',
          'persons encoded: worker (the track whose wrists are at the parts and move, held over '
          "the window), all (up to max_persons tracks), active (each frame's person nearest the "
          "image centre, IKEA ASM's rule) or auto = what the checkpoint was trained with",
          choices=PERSON_SELECTION_CHOICES),
    Param('smoothing_windows', 3,
          'k: action is decided over the last k windows by smoothing_mode (restarted on a '
          'window reset or a stream gap); 1 = raw labels', bounds=(1, 100)),
    Param('smoothing_mode', 'task',
          "mean: action is the argmax of the last k windows' mean probabilities; agree: it holds "
          'until the newest k windows all name one new class, then switches at once; task: a '
          "forward filter through the station's task model (task_model_path; k unused)",
          choices=('mean', 'agree', 'task')),
    Param('switch_score', 0.6,
          'agree: also switch at once when the newest window alone names a new class with at '
          'least this probability; 1 = off (agreement only)', bounds=(0.0, 1.0)),
    Param('evidence_weight', 3.0,
          "task: exponent on each window's probabilities in the filter (higher = quicker, "
          'more switches)', bounds=(0.1, 100.0)),
    Param('switch_ratio', 1.5,
          "task: action changes only when the new class's belief is at least this many times "
          "the current action's (hysteresis against flicker); 1 = the belief's argmax",
          bounds=(1.0, 100.0)),
    Param('switch_margin', 5.0,
          "task: action changes only when the new class's belief is also at least this many "
          "times every other class's but the current action's (while the belief is split "
          'between two new candidates, the action holds until one of them wins); 1 = off',
          bounds=(1.0, 100.0)),
    Param('task_model_path', '',
          "task: the station's task model (JSON from fit-task-model); empty = the checkpoint's "
          'NAME.task.json if there is one, else any action may follow any',
          read_only=True, file='task_model'),
    Param('min_score', 0.0,
          'a smoothed top-1 probability below this publishes unknown_label on action; 0 = off',
          bounds=(0.0, 1.0)),
    Param('unknown_label', 'unknown', 'what action publishes below min_score'),
    Param('expected_classes', [],
          'action class names the checkpoint must have, in order; empty = any', read_only=True),
    Param('expected_object_classes', [],
          'object class names the checkpoint must have, in order; empty = any', read_only=True),
    Param('max_stamp_ahead_sec', 60.0,
          'messages stamped further ahead of the node clock are rejected; 0 = no check',
          bounds=(0.0, 1e9)),
    Param('debug_image', False,
          'publish debug_image (sensor_msgs/Image, bgr8) after each window: its joint and object '
          'heatmaps as the model sees them, top-3 and frame count (only while subscribed)'),
    Param('cameras', [],
          'camera namespaces (e.g. [top, front, side]): per camera <cam>/skeletons and '
          '<cam>/objects in, <cam>/action and <cam>/action_result out, the windows of one tick '
          'in one batch, late fusion on action_fused / action_result_fused; empty = one stream '
          'on the plain topics', read_only=True),
    Param('diagnostics_period_sec', 1.0,
          'period of /diagnostics on the steady clock (published while sim time is paused)',
          read_only=True, bounds=(0.05, 60.0)),
)

PARAMS_BY_NAME = {p.name: p for p in PARAMS}


#: mask_centers' table (see skobj_ros/nodes/mask_centers_node.py for what it wires).
MASK_CENTERS_PARAMS = (
    Param('qos', 'reliable',
          'input QoS of masks and mask_scores: reliable (delivers full-HD masks with Fast DDS '
          'defaults) or sensor_data (best effort: see README for the transport it needs)',
          read_only=True, choices=('reliable', 'sensor_data')),
    Param('qos_depth', 2, 'input queue depth (masks kept while one is processed)',
          read_only=True, bounds=(1, 100)),
    Param('object_classes', [],
          'class names in class_id order (pixel value = class_id + 1); empty = the 7 IKEA ASM '
          'classes', read_only=True),
    Param('keep_classes', [], 'class names to publish; empty = every class'),
    Param('min_area', 50, 'instances with fewer mask pixels are dropped', bounds=(0, 10 ** 8)),
    Param('default_score', 1.0, 'score of every instance when no mask_scores image pairs',
          bounds=(0.0, 1.0)),
    Param('output_width', 0, "width of the skeleton image centers are given in; 0 = the mask's",
          bounds=(0, 100000)),
    Param('output_height', 0, "height of the skeleton image; 0 = the mask's",
          bounds=(0, 100000)),
    Param('max_objects', 256, 'most instances per cloud (highest score, then largest, first)',
          bounds=(1, 100000)),
    Param('score_timeout_sec', 0.2,
          'a mask waits this long for the mask_scores image of its stamp (while a score '
          'publisher exists), then goes out with default_score', bounds=(0.0, 10.0)),
    Param('diagnostics_period_sec', 1.0, 'period of /diagnostics on the steady clock',
          read_only=True, bounds=(0.05, 60.0)),
)
MASK_CENTERS_PARAMS_BY_NAME = {p.name: p for p in MASK_CENTERS_PARAMS}

#: Node name -> its table (the ``--help`` of each node lists it).
TABLES = {'recognizer': PARAMS, 'mask_centers': MASK_CENTERS_PARAMS}


def unknown_parameter(name: str, known: Any) -> str:
    """
    Return the one line that names an undeclared parameter and the nearest declared one.

    The node's WARN, its ``/diagnostics`` entry and ``infer-bag -p``'s refusal
    all use this text, so a typo reads the same wherever it is made.
    """
    near = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    hint = f"did you mean '{near[0]}'?" if near else 'not a parameter of this node'
    return f"unknown parameter '{name}' ({hint})"


def default(name: str) -> Any:
    """Return the default of parameter ``name`` (a fresh list for string arrays)."""
    value = PARAMS_BY_NAME[name].default
    return list(value) if isinstance(value, list) else value


def defaults() -> Dict[str, Any]:
    """Return ``{name: default}`` for every parameter."""
    return {p.name: default(p.name) for p in PARAMS}


def coerce(name: str, value: Any) -> Any:
    """Return ``value`` as its parameter stores it: an int literal is a fine float."""
    param = PARAMS_BY_NAME.get(name)
    if (param is not None and param.kind is float and isinstance(value, int)
            and not isinstance(value, bool)):
        return float(value)
    return value


def check_value(name: str, value: Any, table: Any = None) -> Optional[str]:
    """
    Return None if ``value`` is acceptable for ``name``, else the reason it is not.

    ``table`` (name -> Param) defaults to the recognizer's; other nodes pass theirs.
    """
    param = (PARAMS_BY_NAME if table is None else table).get(name)
    if param is None:
        return None
    if param.kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    expected = param.kind
    if expected is list:
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            return f'{name} must be a list of strings, got {type(value).__name__} {value!r}'
        return None
    if not isinstance(value, expected) or (expected is int and isinstance(value, bool)):
        return f'{name} must be {expected.__name__}, got {type(value).__name__} {value!r}'
    if param.choices is not None and value not in param.choices:
        return f'{name}={value!r}: must be one of {param.choices}'
    if param.bounds is not None and not (param.bounds[0] <= value <= param.bounds[1]):
        return f'{name}={value!r}: must be in [{param.bounds[0]}, {param.bounds[1]}]'
    return None


def validate(values: Any) -> None:
    """Raise ValueError naming the first of ``values`` (name -> value) that is not acceptable."""
    for name, value in values.items():
        reason = check_value(name, value)
        if reason:
            raise ValueError(reason)


def resolve(overrides: Any = None, ignore: Any = ('use_sim_time',)) -> Any:
    """
    Return every parameter: the defaults updated by ``overrides``, checked.

    Offline tools take the node's parameters through here (``-p NAME:=VALUE``
    and params files), so they mean what they mean to the node. Unknown names
    and bad values raise ValueError with the node's wording; ``None`` (a
    params file's empty value) is an empty string or list.
    """
    values = defaults()
    for name, value in (overrides or {}).items():
        if name in ignore:
            continue
        param = PARAMS_BY_NAME.get(name)
        if param is None:
            raise ValueError(unknown_parameter(name, PARAMS_BY_NAME))
        if value is None and param.kind in (list, str):
            value = param.kind()
        value = coerce(name, value)
        reason = check_value(name, value)
        if reason:
            raise ValueError(reason)
        values[name] = value
    return values


def _check_checkpoint(path: Any) -> None:
    from skobj_ros.networks.checkfile import check_file  # stdlib only: no torch
    check_file(path)


#: Param.file -> a function raising ValueError (one line) when the path is no such file.
def _check_task_model(path: Any) -> None:
    from skobj_ros.core.task_model import load
    load(path)


FILE_CHECKS = {'checkpoint': _check_checkpoint, 'task_model': _check_task_model}


def check_overrides(overrides: Any, table: Any = PARAMS, files: bool = True) -> Optional[str]:
    """
    Return the first reason ``overrides`` (name -> value) cannot start a ``table`` node, or None.

    The cheap part of start-up, run before the heavy imports (torch): each
    override of a declared parameter is checked for type, range and choices,
    and (``files``) each non-empty file parameter for being such a file.
    Unknown names are not reasons (the node warns about them and starts).
    """
    by_name = {p.name: p for p in table}
    for name, value in overrides.items():
        param = by_name.get(name)
        if param is None or value is None:
            continue
        if param.kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        reason = check_value(name, value, by_name)
        if reason:
            return f'bad parameter {reason}'
        if files and param.file and value:
            try:
                FILE_CHECKS[param.file](value)
            except ValueError as exc:
                return f'bad parameter {name}: {exc}'
    return None


def parse_assignments(pairs: Any) -> Any:
    """Return ``{name: value}`` from ``name:=value`` strings, values read as YAML scalars."""
    import yaml
    out: Dict[str, Any] = {}
    for pair in pairs or ():
        name, sep, text = pair.partition(':=')
        if not sep or not name:
            raise ValueError(f'-p {pair!r}: expected NAME:=VALUE')
        out[name.strip()] = yaml.safe_load(text) if text.strip() else ''
    return out


def command_overrides(params_file: Any = None, assignments: Any = (), **named: Any) -> Any:
    """
    Return the parameter overrides of a command line: params file, then ``-p``, then named flags.

    ``named`` are flags such as ``--model`` (``model_path=...``); a None or
    empty value is not given.  One order for every command that runs the core.
    """
    out = read_params_file(params_file) if params_file else {}
    out.update(parse_assignments(assignments))
    out.update({name: value for name, value in named.items() if value})
    return out


def read_params_file(path: Any) -> Any:
    """
    Return the recognizer parameters of a ROS 2 params file (``/**`` or ``recognizer`` entries).

    The node-specific entry wins over ``/**``, as in ROS.
    """
    import yaml
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f'params file {path}: {exc}') from None
    out: Dict[str, Any] = {}
    for key in ('/**', 'recognizer', '/recognizer'):
        entry = data.get(key) if isinstance(data, dict) else None
        if isinstance(entry, dict):
            out.update(entry.get('ros__parameters') or {})
    return out
