"""Header stamps: builtin_interfaces/Time <-> float seconds, rejecting unusable ones."""

import math
from typing import Any, Type

from skobj_ros.messages.errors import CloudError, MessageError


def stamp_to_sec(stamp: Any, kind: str = 'stamp',
                 error: Type[MessageError] = CloudError) -> float:
    """
    Return a builtin_interfaces/Time as float seconds, rejecting unrepresentable stamps.

    Negative seconds and nanoseconds outside [0, 1e9) are what an
    uninitialised or mis-converted stamp looks like, and would put the frame
    at a nonsense place on the time axis.  The rejection is an ``error``
    (a :class:`~skobj_ros.messages.errors.MessageError` class) with reason
    ``'stamp'``.
    """
    sec, nanosec = stamp.sec, stamp.nanosec
    if isinstance(sec, float) and not math.isfinite(sec):
        raise error(kind, 'header.stamp.sec', sec, 'stamp', 'not finite')
    if sec < 0:
        raise error(kind, 'header.stamp.sec', sec, 'stamp', 'negative')
    if not 0 <= nanosec < 1_000_000_000:
        raise error(kind, 'header.stamp.nanosec', nanosec, 'stamp', 'outside [0, 1e9)')
    return int(sec) + int(nanosec) * 1e-9


def sec_to_stamp(t: float) -> Any:
    """Return float seconds as a builtin_interfaces/Time (nanosecond rounding)."""
    from builtin_interfaces.msg import Time  # ROS messages only where one is built
    if not math.isfinite(t) or t < 0:
        raise ValueError(f'stamp must be finite and >= 0, got {t!r}')
    sec = math.floor(t)
    nanosec = int(round((t - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=int(sec), nanosec=nanosec)
