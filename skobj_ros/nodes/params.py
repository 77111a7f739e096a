"""
The recognizer's one parameter set: names, defaults, types, ranges, docs.

``config/recognizer.yaml`` repeats these defaults for ``--params-file``
users; a test keeps the two in step. Read-only parameters are fixed at start
(they pick the model, threads and QoS); the others may change at runtime and
are validated by the node's parameter callback.
"""

from dataclasses import dataclass

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.parameter import Parameter


@dataclass(frozen=True)
class Param:
    """One declared parameter."""

    name: str
    default: object
    description: str
    read_only: bool = False
    bounds: tuple = None  # (min, max) for numbers
    choices: tuple = None  # allowed strings


PARAMS = (
    Param('model_path', '', 'PC3D checkpoint (.safetensors); empty = the bundled default model',
          read_only=True),
    Param('backend', 'auto',
          'inference backend: auto (fastest here), eager (reference), fp32, bf16 (AMX / '
          'AVX512-BF16 CPUs)', read_only=True, choices=('auto', 'eager', 'fp32', 'bf16')),
    Param('num_threads', 0, 'torch intra-op threads; 0 = one per core', read_only=True,
          bounds=(0, 256)),
    Param('warmup', True, 'run one inference at start so the first window is not slow',
          read_only=True),
    Param('qos', 'sensor_data',
          'input QoS: sensor_data (best effort; reliable publishers connect too) or reliable',
          read_only=True, choices=('sensor_data', 'reliable')),
    Param('qos_depth', 100, 'input queue depth (messages kept per topic while busy)',
          read_only=True, bounds=(1, 10000)),
    Param('window_sec', 2.0, 'sliding window length, seconds of skeleton frames',
          bounds=(0.05, 60.0)),
    Param('stride_sec', 0.5, 'inference period on the ROS clock (use_sim_time works)',
          bounds=(0.01, 60.0)),
    Param('early_cut', True,
          'live: cut a window as soon as its last frame (with its objects) is in, instead of at '
          'the next stride tick, when that tick comes first (lower latency; off under sim time)'),
    Param('min_frames', 8, 'windows with fewer skeleton frames are skipped', bounds=(1, 10000)),
    Param('sync_slop', 0.05, 'max |stamp difference| pairing a skeleton frame with objects, s',
          bounds=(0.0, 10.0)),
    Param('object_mode', '', "'' = the model's mode, all, or most_relevant",
          choices=('', 'all', 'most_relevant')),
    Param('object_score_threshold', 0.1, 'objects below this score are ignored',
          bounds=(0.0, 1.0)),
    Param('object_timeout_sec', 1.0,
          'no object message for this long = object stream silent (skeleton-only, warned)',
          bounds=(0.01, 3600.0)),
    Param('image_width', 1920, 'camera image width, pixels (off-image points are rejected)',
          bounds=(1, 100000)),
    Param('image_height', 1080, 'camera image height, pixels', bounds=(1, 100000)),
    Param('max_persons', 8, 'persons per window encoded (the most persistent tracks)',
          bounds=(1, 64)),
    Param('expected_classes', [],
          'action class names the checkpoint must have, in order; empty = any', read_only=True),
    Param('expected_object_classes', [],
          'object class names the checkpoint must have, in order; empty = any', read_only=True),
    Param('max_stamp_ahead_sec', 60.0,
          'messages stamped further ahead of the node clock are rejected; 0 = no check',
          bounds=(0.0, 1e9)),
    Param('diagnostics_period_sec', 1.0,
          'period of /diagnostics on the steady clock (published while sim time is paused)',
          read_only=True, bounds=(0.05, 60.0)),
)

PARAMS_BY_NAME = {p.name: p for p in PARAMS}


def declared_default(param):
    """
    Return what to pass to ``declare_parameter`` as the default of ``param``.

    An empty list cannot carry its element type (rclpy would declare a byte
    array), and a params file's ``[]`` arrives as "not set"; string-array
    parameters are therefore declared by type alone, unset meaning empty.
    """
    if isinstance(param.default, list):
        return Parameter.Type.STRING_ARRAY
    return param.default


def read_value(node, param):
    """Return the value of a declared ``param`` on ``node``, an unset string array as []."""
    if isinstance(param.default, list):
        return list(node.get_parameter_or(param.name, Parameter(param.name, value=[])).value
                    or [])
    return node.get_parameter(param.name).value


def descriptor(param):
    """Build the rcl ParameterDescriptor (type, range, description) for ``param``."""
    kind = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
            float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
            list: ParameterType.PARAMETER_STRING_ARRAY}[type(param.default)]
    text = param.description
    if param.choices:
        text += f' (one of: {", ".join(repr(c) for c in param.choices)})'
    desc = ParameterDescriptor(name=param.name, type=kind, description=text,
                               read_only=param.read_only)
    if param.bounds is not None and kind == ParameterType.PARAMETER_INTEGER:
        desc.integer_range = [IntegerRange(from_value=int(param.bounds[0]),
                                           to_value=int(param.bounds[1]), step=0)]
    elif param.bounds is not None and kind == ParameterType.PARAMETER_DOUBLE:
        desc.floating_point_range = [FloatingPointRange(from_value=float(param.bounds[0]),
                                                        to_value=float(param.bounds[1]),
                                                        step=0.0)]
    return desc


def check_value(name, value):
    """Return None if ``value`` is acceptable for ``name``, else the reason it is not."""
    param = PARAMS_BY_NAME.get(name)
    if param is None:
        return None
    expected = type(param.default)
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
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
