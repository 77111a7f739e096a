"""
QoS by name: the one spelling of a profile for parameters, bag metadata and rclpy.

A :class:`QosSpec` holds the settings that decide whether a publisher and a
subscriber match, as lower-case names of the policies' enum members
(``'best_effort'`` is ``BEST_EFFORT``).  rclpy and ``rosbags`` number their
enums as the RMW does and name the members alike, so one spec converts to
both, and :func:`spec_of` reads a profile of either library.  rclpy is
imported only where a profile is built, so bags stay ROS-free.
"""

from dataclasses import dataclass
from enum import Enum
from typing import Any, Dict, Type, TypeVar

E = TypeVar('E', bound=Enum)

#: The names each policy takes in a QosSpec; the first is what any other value reads as.
POLICIES = {
    'reliability': ('reliable', 'best_effort'),
    'durability': ('volatile', 'transient_local'),
    'history': ('keep_last', 'keep_all'),
}

#: Input QoS parameter value -> reliability (``qos`` of the recognizer and mask_centers).
INPUT_QOS = {'sensor_data': 'best_effort', 'reliable': 'reliable'}


@dataclass(frozen=True)
class QosSpec:
    """The QoS settings of a topic that matter for matching publishers and subscribers."""

    reliability: str = 'reliable'      # 'reliable' | 'best_effort'
    durability: str = 'volatile'       # 'volatile' | 'transient_local'
    history: str = 'keep_last'         # 'keep_last' | 'keep_all'
    depth: int = 100

    def __post_init__(self) -> None:
        for policy, names in POLICIES.items():
            if getattr(self, policy) not in names:
                raise ValueError(f'QoS {policy} must be one of {", ".join(names)}, '
                                 f'got {getattr(self, policy)!r}')


#: What a replay uses for a topic whose bag recorded no QoS (rosbag2's default is the same).
DEFAULT_QOS = QosSpec()


def member(enum: Type[E], spec: QosSpec, policy: str) -> E:
    """Return the member of ``enum`` (rclpy's or rosbags') that ``spec.<policy>`` names."""
    return enum[getattr(spec, policy).upper()]


def spec_of(profile: Any) -> QosSpec:
    """Return an rclpy QoSProfile or a rosbags Qos as a QosSpec (unknown values: the default)."""
    names: Dict[str, str] = {}
    for policy, allowed in POLICIES.items():
        name = getattr(getattr(profile, policy), 'name', '').lower()
        names[policy] = name if name in allowed else allowed[0]
    return QosSpec(depth=int(profile.depth), **names)


def rclpy_profile(spec: QosSpec) -> Any:
    """Return the rclpy QoSProfile of a QosSpec (depth at least 1, as rclpy requires)."""
    # rclpy only where a profile is built: bags read and write QoS without ROS.
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=member(HistoryPolicy, spec, 'history'),
                      depth=max(1, int(spec.depth)),
                      reliability=member(ReliabilityPolicy, spec, 'reliability'),
                      durability=member(DurabilityPolicy, spec, 'durability'))


def input_profile(name: str, depth: int) -> Any:
    """Return the rclpy profile of an input ``qos`` parameter value (see :data:`INPUT_QOS`)."""
    if name not in INPUT_QOS:
        raise ValueError(f'qos must be one of {", ".join(INPUT_QOS)}, got {name!r}')
    return rclpy_profile(QosSpec(reliability=INPUT_QOS[name], depth=depth))
