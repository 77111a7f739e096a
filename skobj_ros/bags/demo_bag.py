"""
``python -m skobj_ros make-demo-bag``: the synthetic assembly stream written as a bag.

Skeletons, objects and a ground-truth label topic, stamped and logged at
each frame's time, so ``replay`` and ``infer-bag`` line up.
"""

#: Header stamp of the demo bag's first frame (fixed, so the same seed gives the same bag).
DEMO_START_NS = 1_700_000_000 * 1_000_000_000
DEMO_TOPICS = ('/skeletons', '/objects', '/ground_truth')


def write_stream_bag(out, stream, frames, fps, objects=True, start_ns=DEMO_START_NS):
    """
    Write the first ``frames`` frames of a stream dict as a bag; return ``frames``.

    ``stream`` has the layout of :func:`skobj_ros.datasets.synth.generate_stream`
    (``keypoint``, ``keypoint_score``, the object fields, ``label``,
    ``classes``); each frame becomes the messages of
    :func:`skobj_ros.datasets.stream_messages.frame_messages`, stamped and
    logged at ``start_ns + i / fps``.  Without ``objects`` the object topic
    is left out.  MCAP with zstd chunks; a failure leaves nothing at ``out``.
    """
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message
    from skobj_ros.bags.bagio import BagWriter, POINTCLOUD2, STRING
    from skobj_ros.datasets.stream_messages import frame_messages
    if not fps > 0:
        raise ValueError(f'fps must be > 0, got {fps}')
    topics = [(t, kind) for t, kind in zip(DEMO_TOPICS, (POINTCLOUD2, POINTCLOUD2, STRING))
              if objects or t != DEMO_TOPICS[1]]
    with BagWriter(out, storage='mcap', compress=True) as writer:
        for topic, typename in topics:
            writer.add_topic(topic, typename)
        for i in range(frames):
            ns = start_ns + int(round(i * 1e9 / fps))
            stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
            for topic, msg in zip(DEMO_TOPICS, frame_messages(stream, i, stamp)):
                if objects or topic != DEMO_TOPICS[1]:
                    writer.write(topic, ns, serialize_message(msg))
    return frames


#: Speed factors a scene's worker may be given (the generator draws 0.75-1.3).
SPEED_RANGE = (0.4, 2.5)


def scene_subject(seed, speed):
    """
    Return the worker of scene ``seed`` at pace ``speed`` (1 = the generator's middle pace).

    Body and style are drawn from their own seed (``[seed, 1]``), so the same
    scene seed at another speed is the same person working faster or slower.
    """
    import numpy as np
    from skobj_ros.datasets.synth import make_subject
    low, high = SPEED_RANGE
    if not low <= float(speed) <= high:
        raise ValueError(f'speed must be in [{low:g}, {high:g}], got {speed}')
    subject = make_subject(np.random.default_rng([int(seed), 1]), f'scene{int(seed)}')
    subject['speed'] = float(speed)
    return subject


def demo_stream(seconds=60.0, seed=0, views=None, view=None, speed=None):
    """
    Return ``(stream, frames)``: the demo's synthetic stream, at least ``seconds`` long.

    ``views`` (e.g. ``VIEWS``) also films it through those cameras, as
    ``demo --cameras`` does (:func:`~skobj_ros.datasets.synth.generate_stream`);
    ``view`` films it through that one camera instead of a drawn one and
    ``speed`` gives the worker that pace (:func:`scene_subject`; None: the
    stream draws its worker, as the demo does).
    """
    from skobj_ros.datasets.synth import generate_stream
    if not 0 < seconds <= 3600:
        raise ValueError(f'seconds must be in (0, 3600], got {seconds}')
    subject = None if speed is None else scene_subject(seed, speed)
    segments = max(2, int(seconds / 2) + 2)
    while True:
        stream = generate_stream(n_segments=segments, seed=seed, views=views, view=view,
                                 subject=subject)
        n = int(round(seconds * float(stream['fps'])))
        if stream['keypoint'].shape[1] >= n:
            return stream, n
        segments *= 2


def view_stream(stream, view):
    """Return camera ``view`` of a multi-view stream in the layout of a single-view one."""
    return dict(stream['views'][view], classes=stream['classes'], label=stream['label'])


def make_demo_bag(out, seconds=60.0, seed=0, view=None, speed=None):
    """
    Write the demo bag from the synthetic stream; return ``(frames, labels used)``.

    One skeleton cloud, one object cloud (empty when nothing is detected: a
    detector publishes every frame) and one ground-truth label per frame, all
    stamped and logged at the frame's time, so replay and infer-bag line
    up.  MCAP with zstd chunks; 60 s is about 1 MB.  ``view`` (top, front,
    side) writes what that camera of ``demo --num-cameras 3`` sees of the same
    scene instead of the stream's own camera.  ``speed`` writes the scene of
    ``stream-report``'s sets instead: the worker of :func:`scene_subject` at
    that pace, filmed by one camera of kind ``view``.
    """
    from skobj_ros.datasets.synth import VIEWS
    if view is not None and view not in VIEWS:
        raise ValueError(f'view {view!r}: must be one of {", ".join(VIEWS)}')
    if speed is not None:
        if view is None:
            raise ValueError('speed needs a view (the scene sets film each scene with one camera)')
        stream, n = demo_stream(seconds, seed, view=view, speed=speed)
    else:
        stream, n = demo_stream(seconds, seed, VIEWS if view else None)
        stream = view_stream(stream, view) if view else stream
    names = stream['classes']
    write_stream_bag(out, stream, n, float(stream['fps']))
    used = sorted({names[int(x)] for x in stream['label'][:n]})
    return n, used
