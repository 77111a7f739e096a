"""
Replaying a bag without ROS: when each message goes out, and as which message class.

:func:`play` holds the timing of ``replay`` (no ROS in it: a publish and a
clock callback do the sending), so it is tested on a fake clock;
:func:`message_class` and :func:`to_rclpy` find the installed message class
of a recorded type (``replay`` publishes it, ``record`` subscribes to it)
and convert a bag message whose layout differs from the installed one.
Message packages are imported only when a type is looked up.
"""

import importlib
import threading
import time

from skobj_ros.bags.bagio import BagError, CLOCK_LAG_SEC


def message_class(typename):
    """Return the installed rclpy message class of ``pkg/msg/Type``, or raise BagError."""
    try:
        pkg, kind, name = typename.split('/')
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ValueError, ImportError, AttributeError):
        raise BagError(f'message type {typename} is not installed here; cannot publish it') \
            from None


def to_rclpy(src, cls):
    """
    Return a decoded bag message as an instance of the rclpy class ``cls``, field by field.

    For bags whose layout of a type differs from the installed one (another
    distribution, another tool): fields are matched by name, fields the bag
    lacks keep their defaults, fields only the bag has are dropped.
    """
    msg = cls()
    for name, spec in cls.get_fields_and_field_types().items():
        if not hasattr(src, name):
            continue
        value = getattr(src, name)
        current = getattr(msg, name)
        if hasattr(current, 'get_fields_and_field_types'):
            value = to_rclpy(value, type(current))
        elif _element_type(spec) is not None:
            item_cls = message_class(_element_type(spec))
            value = [to_rclpy(v, item_cls) for v in value]
        elif hasattr(value, 'tolist'):
            value = value.tolist()
        setattr(msg, name, value)
    return msg


def _element_type(spec):
    """Return ``pkg/msg/Type`` for a field spec holding messages (sequence or array), else None."""
    if not (spec.startswith('sequence<') or '[' in spec):
        return None
    inner = spec[len('sequence<'):-1].split(',')[0] if spec.startswith('sequence<') else spec
    inner = inner.split('[')[0].strip()
    if '/' not in inner:
        return None
    parts = inner.split('/')
    return f'{parts[0]}/msg/{parts[-1]}'


def play(bag, publish, topics=None, rate=1.0, loop=False, clock=None, clock_hz=100.0,
         lag=CLOCK_LAG_SEC, stop=None, now=time.monotonic):
    """
    Publish a bag's messages at their relative log times; return the number of passes made.

    ``publish(message)`` sends one :class:`~skobj_ros.bags.bagio.Message`;
    ``clock(ns)`` (optional) sends a clock value.  Before a clock value ``c``
    goes out, every message logged up to ``c + lag`` has been published, and
    the clock runs on until it reaches the last message's log time.
    ``stop`` (a threading.Event) ends playback early.
    """
    if rate <= 0:
        raise ValueError(f'rate must be > 0, got {rate}')
    stop = stop or threading.Event()
    start, end = bag.start_ns, bag.end_ns
    if start is None:
        return 0
    lag_ns = int(round(lag * 1e9))
    period = 1.0 / clock_hz
    passes = 0
    while not stop.is_set():
        passes += 1
        wall0 = now()
        messages = bag.messages(topics)
        pending = next(messages, None)
        next_clock = wall0
        while not stop.is_set():
            wall = now()
            position = start + round((wall - wall0) * rate * 1e9)
            while pending is not None and pending.log_ns <= position:
                publish(pending)
                pending = next(messages, None)
            if clock is not None and wall >= next_clock:
                clock(min(position, end + lag_ns) - lag_ns)
                next_clock = max(next_clock + period, wall)
            clock_done = clock is None or position >= end + lag_ns
            if pending is None and clock_done:
                break
            due = [next_clock] if clock is not None and not clock_done else []
            if pending is not None:
                due.append(wall0 + (pending.log_ns - start) * 1e-9 / rate)
            delay = min(due) - now()
            if delay > 0:
                stop.wait(delay)
        if not loop:
            break
    return passes
