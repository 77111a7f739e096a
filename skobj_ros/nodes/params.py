"""
The recognizer's parameters as rclpy sees them: descriptors, declaration, reading.

The table itself (names, defaults, ranges, docs) is ROS-free and lives in
:mod:`skobj_ros.core.params`; this module only turns it into rcl types.
"""

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.exceptions import ParameterException
from rclpy.lifecycle import LifecycleNode
from rclpy.parameter import Parameter
from skobj_ros.core.params import (check_value, PARAMS,  # noqa: F401 - re-exported
                                   PARAMS_BY_NAME, unknown_parameter)

_KINDS = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
          list: ParameterType.PARAMETER_STRING_ARRAY}


def fixed_now(name, configured, table=None, lifecycle=True):
    """
    Return why ``name`` cannot change now (a configure-time parameter while configured).

    ``table`` (name -> Param) defaults to the recognizer's. A plain node
    (``lifecycle`` false) reads its ``read_only`` parameters once, at start:
    for it ``configured`` is always true.
    """
    param = (PARAMS_BY_NAME if table is None else table).get(name)
    if configured and param is not None and param.read_only:
        if not lifecycle:
            return f'{name} is read at start: restart the node to change it'
        return (f'{name} is read when the node is configured: deactivate and clean up, '
                'set it, then configure again')
    return None


def check_changes(params, validate, configured=True, table=None, lifecycle=True):
    """
    Answer an ``on_set_parameters`` request: each change alone, then all together.

    Each parameter must be changeable now (:func:`fixed_now`) and in its
    range (``check_value``); then ``validate(params)`` checks the changes
    together with the values in force and raises ValueError to reject them.
    A rejected request leaves every old value in force.
    """
    for param in params:
        reason = (fixed_now(param.name, configured, table, lifecycle)
                  or check_value(param.name, param.value, table))
        if reason:
            return SetParametersResult(successful=False, reason=reason)
    try:
        validate(params)
    except ValueError as exc:
        return SetParametersResult(successful=False, reason=str(exc))
    return SetParametersResult(successful=True)


def is_integer(value):
    """Return whether ``value`` is an int (not a bool): what a DOUBLE parameter takes as float."""
    return isinstance(value, int) and not isinstance(value, bool)


def integers_as_doubles(changes, doubles):
    """Return ``changes`` (Parameters) with integer values of the ``doubles`` names as floats."""
    return [Parameter(c.name, value=float(c.value)) if c.name in doubles and is_integer(c.value)
            else c for c in changes]


def uses_sim_time(node):
    """Return whether ``node`` runs on /clock (its ``use_sim_time`` parameter)."""
    return bool(node.get_parameter('use_sim_time').value)


def declared_default(param):
    """
    Return what to pass to ``declare_parameter`` as the default of ``param``.

    An empty list cannot carry its element type (rclpy would declare a byte
    array), and a params file's ``[]`` arrives as "not set"; string-array
    parameters are therefore declared by type alone, unset meaning empty.
    """
    if param.kind is list:
        return Parameter.Type.STRING_ARRAY
    return param.default


def read_value(node, param):
    """Return the value of a declared ``param`` on ``node``, an unset string array as []."""
    if param.kind is list:
        return list(node.get_parameter_or(param.name, Parameter(param.name, value=[])).value
                    or [])
    return node.get_parameter(param.name).value


def descriptor(param, lifecycle=True):
    """Build the rcl ParameterDescriptor (type, range, description) for ``param``."""
    kind = _KINDS[param.kind]
    text = param.description
    if param.choices:
        text += f' (one of: {", ".join(repr(c) for c in param.choices)})'
    if param.read_only:
        # Not rcl's read_only: a lifecycle node takes a new model etc. while unconfigured.
        text += (' [read by configure: change it only while unconfigured]' if lifecycle
                 else ' [read at start]')
    desc = ParameterDescriptor(name=param.name, type=kind, description=text)
    if param.bounds is not None and kind == ParameterType.PARAMETER_INTEGER:
        desc.integer_range = [IntegerRange(from_value=int(param.bounds[0]),
                                           to_value=int(param.bounds[1]), step=0)]
    elif param.bounds is not None and kind == ParameterType.PARAMETER_DOUBLE:
        desc.floating_point_range = [FloatingPointRange(from_value=float(param.bounds[0]),
                                                        to_value=float(param.bounds[1]),
                                                        step=0.0)]
    return desc


def declare_all(node, params=PARAMS):
    """
    Declare every parameter of the table on ``node``; return their values by name.

    ``params`` defaults to the recognizer's table; other nodes pass theirs.
    Raises ValueError naming the parameter, its value and what it must be
    when an override has the wrong type, is out of range (rclpy checks the
    descriptors) or is not one of the declared choices (rcl descriptors carry
    no choices: the table is checked here). An integer for a DOUBLE parameter
    (``-p window_sec:=2``, a params file's ``2``, a runtime ``set_parameters``)
    is taken as that double, as the offline tools take it; rcl would refuse
    it. Overrides the node does not declare are warned about, one line each
    (:func:`unknown_overrides`), and kept on ``node.unknown_parameters`` for
    its ``/diagnostics``.
    """
    lifecycle = isinstance(node, LifecycleNode)
    doubles = {p.name for p in params if p.kind is float}
    overrides = getattr(node, '_parameter_overrides', None)
    if overrides:  # -p window_sec:=2, or `window_sec: 2` in a params file
        overrides.update({name: Parameter(name, value=float(value))
                          for name, value in ((n, o.value) for n, o in overrides.items())
                          if name in doubles and is_integer(value)})
    node.add_pre_set_parameters_callback(lambda changes: integers_as_doubles(changes, doubles))
    try:
        for param in params:
            node.declare_parameter(param.name, declared_default(param),
                                   descriptor(param, lifecycle))
    except ParameterException as exc:
        raise ValueError(f'bad parameter: {exc}') from None
    values = read_all(node, params)
    table = {p.name: p for p in params}
    for name, value in values.items():
        reason = check_value(name, value, table)
        if reason:
            raise ValueError(f'bad parameter {reason}')
    node.unknown_parameters = unknown_overrides(node)
    for line in node.unknown_parameters:
        node.get_logger().warning(line)
    return values


def unknown_overrides(node):
    """
    Return one line per parameter override (``-p``, params file, ``/**``) ``node`` never declared.

    rclpy keeps such overrides without a word (a shared params file is normal
    in ROS, so the node still starts); a typo like ``window_secs`` would
    otherwise leave the default in force silently. Call after declaring.
    rclpy has no public accessor for the overrides: ``_parameter_overrides``
    holds them (command line, params files and the constructor's) since
    Foxy.
    """
    overrides = getattr(node, '_parameter_overrides', None) or {}
    declared = node.list_parameters([], 0).names
    return [unknown_parameter(name, declared)
            for name in sorted(overrides) if not node.has_parameter(name)]


def read_all(node, params=PARAMS):
    """Return ``{name: value}`` of every declared parameter of the table."""
    return {param.name: read_value(node, param) for param in params}
