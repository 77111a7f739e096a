"""
The recognizer's inputs, routed, checked and counted: what the node and ``infer-bag`` share.

A skeleton or object cloud goes to its camera's
:class:`~skobj_ros.core.recognizer.Recognizer` through
:meth:`InputMonitor.receive`: parsed against the topic contract
(:mod:`skobj_ros.messages.clouds`), its stamp checked against the clock,
added under the lock the stride scheduler shares, and counted.  A message
that cannot be used is counted by reason and dropped whole, never raised:
the caller logs the :class:`Arrival` it gets back.  The same counters feed
the node's ``/diagnostics`` (:meth:`InputMonitor.state`) and the report of
``infer-bag``, so both count alike.  No ROS here.

The silent-object rule lives here too (:func:`stream_silent`): objects
count as silent when none was accepted for ``object_timeout_sec``; an
episode starts (once) when that happens while skeletons flow, and ends with
the next accepted object message.  So does the no-input rule
(:meth:`InputMonitor.check_inputs`): a camera none of whose topics brought a
message, good or bad, for ``input_warn_sec`` (a wrong namespace or remap)
starts an episode, once, ended by its next message.
"""

from collections import Counter
from dataclasses import dataclass, field
import threading
from typing import Any, Dict, Optional, Set, Tuple

from skobj_ros.messages.clouds import objects_from_cloud, skeletons_from_cloud
from skobj_ros.messages.errors import CloudError

#: The input streams of a recognizer, per camera.
KINDS = ('skeletons', 'objects')


def stream_silent(age: Any, timeout: float) -> bool:
    """Return whether a stream last heard ``age`` seconds ago (None: never) is silent."""
    return age is None or age > timeout


def check_stamp_ahead(kind: str, stamp: float, now: float, max_ahead: float) -> None:
    """
    Reject a stamp more than ``max_ahead`` seconds ahead of the clock ``now`` (a broken clock).

    Accepting it would jump the window into the future and the next good
    frame would reset it, so one bad stamp would cost every frame held.
    ``max_ahead`` 0 checks nothing, nor does an unset clock (``now`` <= 0:
    sim time before the first /clock).
    """
    if max_ahead and now > 0 and stamp > now + max_ahead:
        raise CloudError(kind, 'header.stamp', f'{stamp:.3f}', 'stamp',
                         f'{stamp - now:.0f} s ahead of the node clock '
                         f'(max_stamp_ahead_sec = {max_ahead:g})')


@dataclass
class NodeState:
    """A consistent copy of the input monitor's counters at one instant (see the report)."""

    received: dict  # topic -> accepted messages
    rejected: dict  # (topic, reason) -> rejected messages
    skipped: dict  # reason -> stride ticks without a window
    windows: int  # windows classified and published
    resets: dict = field(default_factory=dict)  # 'topic/reason' -> buffer resets
    skeleton_age: Optional[float] = None  # seconds since the last accepted skeleton message
    object_age: Optional[float] = None  # seconds since the last accepted object message
    objects_used: bool = True  # the model has object channels
    objects_silent: bool = False  # the node is in a silent-object episode
    silent_episodes: int = 0
    object_timeout_sec: float = 1.0
    object_mode: str = ''
    stride_sec: float = 0.5
    window_sec: float = 2.0
    min_frames: int = 8


@dataclass
class Arrival:
    """What one message did; the caller logs from it."""

    kind: str
    frame: object = None  # the accepted Skeletons / Objects
    error: Optional[Exception] = None  # why it was dropped (None: accepted)
    reason: Optional[str] = None  # the rejection's reason code ('internal': a bug met the message)
    # the window / object buffer was reset: why ('backwards', 'gap', ...)
    reset: Optional[str] = None
    resets: int = 0  # resets of this kind and reason so far
    objects_back: bool = False  # an object message that ended a silent-object episode

    @property
    def accepted(self) -> bool:
        """Return whether the message was used."""
        return self.error is None


class InputMonitor:
    """
    Routes input clouds to their camera's recognizer and counts what happens to them.

    ``cores`` maps a camera name ('' for a single-camera node) to its
    recognizer; the first one's settings and model (joints, object classes,
    image size) apply to all.  ``lock`` is the one the scheduler holds while
    it copies a window out.  The counters are public and only read:
    ``received`` (kind -> accepted), ``rejected`` ((kind, reason) ->
    dropped), ``skipped`` (reason -> ticks without a window), ``resets``
    ('kind/reason' -> buffer resets), ``windows``, ``debug_images``,
    ``silent_episodes`` and ``objects_silent``; :meth:`state` copies them
    consistently.
    """

    def __init__(self, cores: Any, lock: Any = None) -> None:
        self.cores = dict(cores)
        self.first = next(iter(self.cores.values()))
        self.lock = lock or threading.Lock()
        self.received: Counter[str] = Counter()
        self.rejected: Counter[Tuple[str, str]] = Counter()
        self.skipped: Counter[str] = Counter()
        self.resets: Counter[str] = Counter()
        self.windows = self.debug_images = self.silent_episodes = 0
        self.objects_silent = False
        self.last_received = dict.fromkeys(KINDS)  # kind -> steady time of the last accepted
        # camera -> steady time of its last message, accepted or not
        self.last_arrival: Dict[str, float] = {}
        self.deaf: Set[str] = set()  # cameras in a no-input episode (warned about once)

    @property
    def objects_used(self) -> bool:
        """Return whether the model has object channels (else objects are never silent)."""
        return self.first.meta.modality != 'skeleton'

    @property
    def objects_expected(self) -> bool:
        """Return whether a window should wait for its objects (used, and not silent now)."""
        return self.objects_used and not self.objects_silent

    def receive(self, kind: str, msg: Any, camera: str = '', received: float = 0.0,
                now: float = 0.0, max_ahead: float = 0.0) -> Any:
        """
        Parse one ``kind`` cloud of ``camera`` and add it to that camera's recognizer.

        ``received`` is the arrival time (steady clock), ``now`` the clock
        the stamps are checked against with ``max_ahead`` (see
        :func:`check_stamp_ahead`).  Returns an :class:`Arrival`; never raises.
        """
        self.last_arrival[camera] = received
        self.deaf.discard(camera)
        try:
            core = self.cores[camera]
            cfg, meta = self.first.config, self.first.meta
            size = (cfg.image_width, cfg.image_height)
            frame: Any
            if kind == 'skeletons':
                frame = skeletons_from_cloud(msg, num_joints=len(meta.joint_names),
                                             image_size=size, received=received)
            else:
                frame = objects_from_cloud(msg, num_classes=len(meta.object_classes),
                                           image_size=size, received=received)
            check_stamp_ahead(kind, frame.stamp, now, max_ahead)
            with self.lock:
                reset = (core.add_skeletons(frame) if kind == 'skeletons'
                         else core.add_objects(frame))
                self.received[kind] += 1
                self.last_received[kind] = frame.received
        except CloudError as exc:
            return self._reject(kind, exc, exc.reason)
        except Exception as exc:  # noqa: BLE001 - a bug met a message: counted, never raised
            return self._reject(kind, exc, 'internal')
        arrival = Arrival(kind, frame)
        if reset:  # skeletons say why; an object buffer only resets on stamps going back
            arrival.reset = reset if kind == 'skeletons' else 'backwards'
            with self.lock:
                self.resets[f'{kind}/{arrival.reset}'] += 1
                arrival.resets = self.resets[f'{kind}/{arrival.reset}']
        if kind == 'objects' and self.objects_silent:
            self.objects_silent = False
            arrival.objects_back = True
        return arrival

    def _reject(self, kind: str, exc: Any, reason: str) -> Any:
        with self.lock:
            self.rejected[(kind, reason)] += 1
        return Arrival(kind, error=exc, reason=reason)

    def skip(self, reason: str) -> None:
        """Count one stride tick without a window, by reason."""
        with self.lock:
            self.skipped[reason] += 1

    def count_tick(self, snap: Any, why: Any, cameras_skipped: Any = None) -> None:
        """
        Count one stride tick's outcome: no window (``why``), or each camera left out of it.

        ``snap`` and ``why`` are the scheduler's answer (``why`` None: the
        tick was not due); ``cameras_skipped`` ({camera: reason}) names the
        cameras without a window in a tick that cut others'.
        """
        if snap is not None:
            for reason in (cameras_skipped or {}).values():
                self.skip(reason)
        elif why is not None:
            self.skip(why)

    def count_windows(self, n: int = 1) -> None:
        """Count ``n`` windows classified and published."""
        with self.lock:
            self.windows += n

    def count_debug_image(self) -> None:
        """Count one debug picture published."""
        with self.lock:
            self.debug_images += 1

    def check_objects(self, now: float, timeout: float) -> bool:
        """
        Return True when a silent-object episode starts now (the caller warns, once).

        It starts when no object message was accepted for ``timeout``
        seconds (steady clock ``now``) while skeletons have arrived, and
        only for a model that uses objects.
        """
        if not self.objects_used or self.objects_silent or not self.received['skeletons']:
            return False
        last = self.last_received['objects']
        if not stream_silent(None if last is None else now - last, timeout):
            return False
        self.objects_silent = True
        self.silent_episodes += 1
        return True

    def check_inputs(self, now: float, warn_sec: float, since: Any) -> Any:
        """
        Return the cameras whose no-input episode starts now (the caller warns, once each).

        A camera is deaf when none of its topics brought a message, accepted or
        not, for ``warn_sec`` seconds (steady clock ``now``), counted from
        ``since`` (when listening began) until its first message; its next
        message ends the episode. ``warn_sec`` 0 checks nothing.
        """
        if not warn_sec:
            return []
        out = []
        for camera in self.cores:
            if camera not in self.deaf and now - self.last_arrival.get(camera, since) >= warn_sec:
                self.deaf.add(camera)
                out.append(camera)
        return out

    def state(self, now: float, object_timeout_sec: float) -> Any:
        """Return a consistent :class:`NodeState` copy at steady time ``now``."""
        cfg = self.first.config

        def age(kind: str) -> Any:
            last = self.last_received[kind]
            return None if last is None else now - last
        with self.lock:
            return NodeState(
                received=Counter(self.received), rejected=Counter(self.rejected),
                skipped=Counter(self.skipped), windows=self.windows,
                resets=Counter(self.resets), skeleton_age=age('skeletons'),
                object_age=age('objects'), objects_used=self.objects_used,
                objects_silent=self.objects_silent, silent_episodes=self.silent_episodes,
                object_timeout_sec=object_timeout_sec, object_mode=self.first.object_mode,
                stride_sec=cfg.stride_sec, window_sec=cfg.window_sec,
                min_frames=cfg.min_frames)

    def messages(self) -> Any:
        """Return every message seen per kind, accepted or not."""
        seen = Counter(self.received)
        for (kind, _), n in self.rejected.items():
            seen[kind] += n
        return seen
