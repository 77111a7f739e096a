"""
``perturb BAG --shift NAME[:VALUE] ... --out OUT``: a bag through a real camera pipeline.

The synthetic bags are clean in ways a real cell is not. This reads a bag's
skeleton and object clouds (through the node's own parsers), turns the
whole recording into one clip dict (:func:`read_stream`: one row per track
id, objects on their own timeline), applies the shifts of
:mod:`skobj_ros.encoding.shifts` in the order given, and writes a new bag
with the same topics, stamps and log times (:func:`write_stream`). The
ground truth and every other topic are copied as they were: the truth is
untouched, so ``infer-bag`` and ``stream-report`` score the shifted bag
against the same labels.

Bad input (an unknown shift, a value out of its range, a bag that cannot
be read, an ``--out`` that exists) is one line and exit code 2, and nothing
is written. The same bag, shifts and ``--seed`` give the same output.
"""

from pathlib import Path

import numpy as np

from skobj_ros.bags.bagio import BagError, BagWriter, open_bag, POINTCLOUD2


def read_stream(bag, roles, image_size=(1920, 1080)):
    """
    Return ``(clip, rejected)``: a bag's skeletons and objects as one stream clip.

    The clip has the encoder's arrays over the whole bag (``keypoint [M, T,
    V, 2]`` with one row per track id, ``object_xy [U, K, 2]`` ...), plus
    ``stamp`` / ``object_stamp`` (seconds from the first skeleton stamp),
    ``stamp_ns`` / ``object_stamp_ns`` (header stamps), ``log_ns`` /
    ``object_log_ns`` and ``person_id``. ``rejected`` counts messages the
    node would reject (they are left out).
    """
    from skobj_ros.layout import IKEA_OBJECT_CLASSES, NUM_JOINTS
    from skobj_ros.messages.clouds import objects_from_cloud, skeletons_from_cloud
    from skobj_ros.messages.errors import CloudError
    frames, objects, rejected = [], [], 0
    frame_id = 'camera'
    topics = [t for t in (roles.skeletons, roles.objects) if t]
    for message, msg in bag.decoded(topics):
        stamp_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        try:
            if message.topic == roles.skeletons:
                sk = skeletons_from_cloud(msg, num_joints=NUM_JOINTS, image_size=image_size)
                frames.append((message.log_ns, stamp_ns, sk))
                frame_id = str(msg.header.frame_id) or frame_id
            else:
                ob = objects_from_cloud(msg, num_classes=len(IKEA_OBJECT_CLASSES),
                                        image_size=image_size)
                objects.append((message.log_ns, stamp_ns, ob))
        except CloudError:
            rejected += 1
    if not frames:
        raise BagError(f'{bag.path}: no valid skeleton message on {roles.skeletons}')
    t = len(frames)
    ids = np.unique(np.concatenate([np.asarray(sk.persons, np.int64) for _, _, sk in frames]))
    kp = np.zeros((len(ids), t, NUM_JOINTS, 2), np.float32)
    score = np.zeros((len(ids), t, NUM_JOINTS), np.float32)
    for i, (_, _, sk) in enumerate(frames):
        rows = np.searchsorted(ids, np.asarray(sk.persons, np.int64))
        kp[rows, i] = sk.keypoints
        score[rows, i] = sk.scores
    k = max([ob.num_objects for _, _, ob in objects] + [0])
    u = len(objects)
    xy = np.zeros((u, k, 2), np.float32)
    obj_score = np.zeros((u, k), np.float32)
    obj_cls = np.full((u, k), -1, np.int64)
    for i, (_, _, ob) in enumerate(objects):
        n = ob.num_objects
        xy[i, :n], obj_score[i, :n], obj_cls[i, :n] = ob.xy, ob.scores, ob.class_ids
    stamp_ns = np.array([s for _, s, _ in frames], np.int64)
    obj_ns = np.array([s for _, s, _ in objects], np.int64)
    origin = int(stamp_ns[0])
    clip = {
        'keypoint': kp, 'keypoint_score': score, 'person_id': ids,
        'object_xy': xy, 'object_score': obj_score, 'object_class': obj_cls,
        'img_shape': (int(image_size[1]), int(image_size[0])), 'total_frames': t,
        'stamp': (stamp_ns - origin) * 1e-9, 'stamp_ns': stamp_ns,
        'log_ns': np.array([lg for lg, _, _ in frames], np.int64),
        'object_stamp': (obj_ns - origin) * 1e-9, 'object_stamp_ns': obj_ns,
        'object_log_ns': np.array([lg for lg, _, _ in objects], np.int64),
        'frame_id': frame_id,
    }
    return clip, rejected


def _time(ns):
    from builtin_interfaces.msg import Time
    return Time(sec=int(ns) // 1_000_000_000, nanosec=int(ns) % 1_000_000_000)


def write_stream(out, bag, roles, clip):
    """
    Write ``clip`` (as :func:`read_stream` returns it, shifted) as a bag at ``out``.

    Skeleton frames keep their stamps and log times, object messages theirs
    plus ``object_delay_s``; every other topic whose layout is ROS 2
    Jazzy's (the ground truth) is copied byte for byte. MCAP with zstd
    chunks; a failure leaves nothing at ``out``. Returns the topics copied
    and the topics left out (not a Jazzy layout).
    """
    from rclpy.serialization import serialize_message
    from skobj_ros.messages.clouds import objects_to_cloud, skeletons_to_cloud
    frame_id = clip.get('frame_id', 'camera')
    kp, score = clip['keypoint'], clip['keypoint_score']
    ids = np.asarray(clip['person_id'], np.int64)
    messages = []
    for t, (log_ns, stamp_ns) in enumerate(zip(clip['log_ns'].tolist(),
                                               clip['stamp_ns'].tolist())):
        who = np.flatnonzero((score[:, t] > 0).any(axis=-1))
        cloud = skeletons_to_cloud(kp[who, t], score[who, t], _time(stamp_ns), frame_id,
                                   persons=ids[who])
        messages.append((log_ns, roles.skeletons, serialize_message(cloud)))
    if roles.objects:
        delay = int(round(float(clip.get('object_delay_s', 0.0)) * 1e9))
        for u, (log_ns, stamp_ns) in enumerate(zip(clip['object_log_ns'].tolist(),
                                                   clip['object_stamp_ns'].tolist())):
            on = clip['object_score'][u] > 0
            cloud = objects_to_cloud(clip['object_xy'][u][on], clip['object_score'][u][on],
                                     clip['object_class'][u][on], _time(stamp_ns), frame_id)
            messages.append((log_ns + delay, roles.objects, serialize_message(cloud)))
    others = [t for t in bag.topics if t not in (roles.skeletons, roles.objects)]
    copied = [t for t in others if bag.layout_is_jazzy(t)]
    left_out = [t for t in others if t not in copied]
    if copied:
        messages += [(m.log_ns, m.topic, m.raw) for m in bag.messages(copied)]
    messages.sort(key=lambda m: m[0])
    with BagWriter(out, storage='mcap', compress=True) as writer:
        for topic in [roles.skeletons] + ([roles.objects] if roles.objects else []):
            writer.add_topic(topic, POINTCLOUD2, bag.topics[topic].qos)
        for topic in copied:
            writer.add_topic(topic, bag.topics[topic].msgtype, bag.topics[topic].qos)
        for log_ns, topic, raw in messages:
            writer.write(topic, log_ns, raw)
    return copied, left_out


def perturb_bag(path, out, shifts, seed=0, roles=None, image_size=(1920, 1080)):
    """
    Apply ``shifts`` (:class:`~skobj_ros.encoding.shifts.Shift`, in order) to bag ``path``.

    Writes ``out``; returns ``(frames written, messages rejected on reading,
    topics left out)``. One generator seeded by ``seed`` draws every shift's
    randomness, so a run is reproducible.
    """
    if Path(out).exists():
        raise BagError(f'{out} exists already; not overwriting it')
    rng = np.random.default_rng(seed)
    with open_bag(path) as bag:
        roles = roles or bag.pick_roles()
        clip, rejected = read_stream(bag, roles, image_size)
        for shift in shifts:
            clip = shift(clip, rng)
        _, left_out = write_stream(out, bag, roles, clip)
    return int(clip['total_frames']), rejected, left_out
