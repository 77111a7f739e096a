"""
Fuzzing both input topics of the recognizer node with malformed and edge-case clouds.

Messages are real sensor_msgs/PointCloud2 objects handed to the node's
subscription callbacks, the code path DDS delivery ends in (10,000 messages
through DDS would be too slow for CI); a smaller sample goes through DDS too.
Hypothesis draws each message's *recipe* (topic, kind, defect, layout, stamp,
a seed for bulk values); numpy builds it.

What is checked after every message:

* nothing escapes a callback, and no rejection is an internal error;
* exactly one of "received" and "rejected" counts it, a defective message is
  rejected with the reason its defect implies, a good or edge-case one is
  accepted and its frame sits in the window (or object buffer) exactly as
  encoded;
* a rejected message leaves the window and the object buffer untouched.

Every few messages a window is cut and checked for poison: good messages put
their points on x, y = integer + 0.25, defective ones on integer + 0.5, so
any point of a rejected message in a window would show.
"""

import bisect
from collections import Counter
from dataclasses import dataclass
import time

from hypothesis import given, HealthCheck, Phase, settings, strategies as st
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rosharness import RELIABLE, SpinThread, wait_until
from sensor_msgs.msg import PointCloud2, PointField
from skobj_ros.nodes.recognizer_node import RecognizerNode

pytestmark = pytest.mark.ros

W, H, JOINTS, CLASSES = 1920, 1080, 17, 7
DTYPES = {1: 'i1', 2: 'u1', 3: 'i2', 4: 'u2', 5: 'i4', 6: 'u4', 7: 'f4', 8: 'f8'}
INT_CODES, FLOAT_CODES = (1, 2, 3, 4, 5, 6), (7, 8)
EXTRA_NAMES = ('z', 'rgb', 'intensity', 'ring', 'z')
GOOD_FRAC, POISON_FRAC = 0.25, 0.5
SETTINGS = {'deadline': None, 'derandomize': True, 'database': None,
            'phases': (Phase.explicit, Phase.generate),
            'suppress_health_check': list(HealthCheck)}

#: defect -> reason the node must reject it for (both topics unless marked).
DEFECTS = {
    'missing_field': 'missing_field', 'duplicate_field': 'duplicate',
    'float_as_int': 'datatype', 'int_as_float': 'datatype', 'unknown_datatype': 'datatype',
    'count': 'datatype', 'offset_outside': 'layout', 'overlap': 'layout',
    'point_step_zero': 'layout', 'row_step': 'layout', 'truncated': 'truncated',
    'oversized': 'layout', 'nan': 'not_finite', 'inf': 'not_finite',
    'score_negative': 'score_range', 'score_above_one': 'score_range',
    'off_image': 'off_image', 'id_range': 'index_range', 'too_many': 'too_many',
    'nanosec': 'stamp', 'negative_sec': 'stamp', 'far_future': 'stamp',
    'duplicate_joint': 'duplicate',  # skeletons only
}
EDGES = ('empty_default', 'zero_points', 'stamp_zero', 'stamp_back_small', 'stamp_back_big',
         'stamp_ahead', 'stamp_repeat', 'max_count', 'bounds', 'organized', 'nan_in_extra')


@dataclass(frozen=True)
class Recipe:
    """What hypothesis draws for one message."""

    topic: str
    kind: str  # good | edge | bad | chaos
    variant: str  # the edge or defect name, '' for good, mutation count for chaos
    float_code: int
    int_code: int
    shuffle: bool
    gaps: int
    tail: int
    extras: int
    bigendian: bool
    seed: int


TOPICS = st.sampled_from(('skeletons', 'objects'))
EDGE_VARIANTS = st.sampled_from(EDGES)
DEFECT_VARIANTS = {
    'skeletons': st.sampled_from(tuple(DEFECTS)),
    'objects': st.sampled_from(tuple(d for d in DEFECTS if d != 'duplicate_joint'))}
CHAOS_VARIANTS = st.integers(1, 4).map(str)
FLOAT_CODE = st.sampled_from(FLOAT_CODES)
SEEDS = st.integers(0, 2**32 - 1)


@st.composite
def recipe(draw, kinds):
    """Draw topic, kind, variant, float type, byte order; the seed picks the rest."""
    topic = draw(TOPICS)
    kind = draw(kinds)
    variant = {'edge': EDGE_VARIANTS, 'bad': DEFECT_VARIANTS[topic],
               'chaos': CHAOS_VARIANTS}.get(kind)
    variant = draw(variant) if variant is not None else ''
    float_code = draw(FLOAT_CODE)
    bigendian = draw(st.booleans())
    seed = draw(SEEDS)
    rng = np.random.default_rng(seed ^ 0x5EED)
    return Recipe(topic, kind, variant, float_code, int(rng.choice((3, 4, 5, 6))),
                  bool(rng.integers(0, 2)), int(rng.integers(0, 5)), int(rng.integers(0, 9)),
                  int(rng.integers(0, 3)), bigendian, seed)


# --- building clouds --------------------------------------------------------------------------

class Stamps:
    """The good stream's clock: 30 Hz from a base well in the past, plus edge-case stamps."""

    def __init__(self):
        self.base = int(time.time()) - 10_000
        self.seq = 0

    def advance(self):
        self.seq += 1
        return self.at(self.seq / 30)

    def at(self, offset):
        ns = int(round(offset * 1e9))
        return self.base + ns // 1_000_000_000, ns % 1_000_000_000

    def current(self):
        return self.at(self.seq / 30)


def encode(columns, r, rng, height=1):
    """
    Return (PointCloud2 without stamp, point_step) for ``columns`` [(name, code, values)].

    Field order, padding between fields (random garbage bytes), trailing
    padding, extra fields and byte order follow the recipe.
    """
    n = len(columns[0][2])
    order = rng.permutation(len(columns)) if r.shuffle else range(len(columns))
    entries, offset = [], 0
    for i in order:
        offset += int(rng.integers(0, r.gaps + 1))
        entries.append((*columns[i], offset))
        offset += np.dtype(DTYPES[columns[i][1]]).itemsize
    for _ in range(r.extras):
        code = int(rng.choice(list(DTYPES)))
        values = rng.integers(0, 100, n).astype(DTYPES[code])
        if code in FLOAT_CODES and n:
            values[rng.integers(0, n)] = np.nan  # extra fields are never read
        offset += int(rng.integers(0, r.gaps + 1))
        entries.append((str(rng.choice(EXTRA_NAMES)), code, values, offset))
        offset += np.dtype(DTYPES[code]).itemsize
    point_step = offset + r.tail
    order_char = '>' if r.bigendian else '<'
    dtype = np.dtype({'names': [f'f{i}' for i in range(len(entries))],
                      'formats': [np.dtype(DTYPES[e[1]]).newbyteorder(order_char)
                                  for e in entries],
                      'offsets': [e[3] for e in entries], 'itemsize': point_step})
    points = np.frombuffer(rng.bytes(n * point_step), dtype=dtype).copy()
    for i, (_, code, values, _) in enumerate(entries):
        points[f'f{i}'] = values
    if n == 0 or n % height:
        height = 1
    msg = PointCloud2()
    msg.height, msg.width = height, n // height
    fields = [PointField(name=e[0], offset=e[3], datatype=e[1], count=1) for e in entries]
    msg.fields = [fields[i] for i in rng.permutation(len(fields))]
    msg.is_bigendian = r.bigendian
    msg.point_step = point_step
    msg.row_step = point_step * msg.width
    msg.data = points.tobytes()
    msg.is_dense = bool(rng.integers(0, 2))
    return msg


def grid(rng, low, high, n, frac):
    return (rng.integers(low, high, n) + frac).astype(np.float64)


def skeleton_columns(r, rng, persons, frac, ids_from=0, all_joints=False, one_joint=False):
    """Return (columns, expected (ids, keypoints, scores)) of ``persons`` random persons."""
    ids = np.sort(rng.choice(np.arange(ids_from, ids_from + max(1000, 2 * persons)),
                             persons, replace=False))
    kp = np.zeros((persons, JOINTS, 2), np.float32)
    sc = np.zeros((persons, JOINTS), np.float32)
    present = np.ones((persons, JOINTS), bool) if all_joints else \
        rng.random((persons, JOINTS)) < rng.choice((1.0, 0.7, 0.3))
    if one_joint:
        present[:] = False
    present[np.arange(persons), rng.integers(0, JOINTS, persons)] = True  # a person has a point
    p_idx, j_idx = np.nonzero(present)
    n = p_idx.size
    x, y = grid(rng, -W + 1, 2 * W - 1, n, frac), grid(rng, -H + 1, 2 * H - 1, n, frac)
    s = rng.integers(0, 17, n) / 16.0
    kp[p_idx, j_idx, 0], kp[p_idx, j_idx, 1], sc[p_idx, j_idx] = x, y, s
    perm = rng.permutation(n)
    cols = [('x', r.float_code, x[perm]), ('y', r.float_code, y[perm]),
            ('score', r.float_code, s[perm]), ('person', r.int_code, ids[p_idx][perm]),
            ('joint', int(rng.choice(INT_CODES)), j_idx[perm])]
    return cols, (ids, kp, sc)


def object_columns(r, rng, count, frac):
    x, y = grid(rng, -W + 1, 2 * W - 1, count, frac), grid(rng, -H + 1, 2 * H - 1, count, frac)
    s = rng.integers(0, 17, count) / 16.0
    c = rng.integers(0, CLASSES, count)
    cols = [('x', r.float_code, x), ('y', r.float_code, y), ('score', r.float_code, s),
            ('class_id', int(rng.choice(INT_CODES)), c)]
    return cols, (np.stack([x, y], 1).astype(np.float32), s.astype(np.float32), c)


@dataclass
class Expect:
    """What the node must do with one message."""

    accept: object  # True, False, or None (chaos: either, but consistently)
    reason: str = None
    content: tuple = None  # expected parse result of an accepted message


def build_good(r, rng, stamps):
    """Return (msg, Expect) for a good or edge-case message (both must be accepted)."""
    edge = r.variant if r.kind == 'edge' else ''
    sec_ns = stamps.advance()
    if edge == 'stamp_zero':
        sec_ns = (0, 0)
    elif edge == 'stamp_back_small':
        sec_ns = stamps.at(stamps.seq / 30 - 0.2)
    elif edge == 'stamp_back_big':
        sec_ns = stamps.at(stamps.seq / 30 - 5.0)
    elif edge == 'stamp_ahead':
        sec_ns = stamps.at(stamps.seq / 30 + 30.0)
    elif edge == 'stamp_repeat':
        stamps.seq -= 1
        sec_ns = stamps.current()
    if edge == 'empty_default':
        msg = PointCloud2()
        content = ((np.zeros(0, np.int64), np.zeros((0, JOINTS, 2)), np.zeros((0, JOINTS)))
                   if r.topic == 'skeletons' else
                   (np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64)))
    else:
        if r.topic == 'skeletons':
            count = {'zero_points': 0, 'max_count': 64}.get(edge, int(rng.integers(1, 9)))
            cols, content = skeleton_columns(r, rng, count, GOOD_FRAC)
        else:
            count = {'zero_points': 0, 'max_count': 256}.get(edge, int(rng.integers(1, 13)))
            cols, content = object_columns(r, rng, count, GOOD_FRAC)
        if edge == 'bounds' and len(cols[0][2]):
            cols[0][2][0], cols[1][2][0] = -W + GOOD_FRAC, 2 * H - 1 + GOOD_FRAC
            cols[0][2][-1], cols[1][2][-1] = 2 * W - 1 + GOOD_FRAC, -H + GOOD_FRAC
            cols[2][2][0], cols[2][2][-1] = 0.0, 1.0
            content = rebuild_content(r.topic, cols, content)
        if edge == 'nan_in_extra':
            r = Recipe(**{**r.__dict__, 'extras': 2})
        msg = encode(cols, r, rng, height=int(rng.integers(2, 5)) if edge == 'organized' else 1)
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec_ns
    msg.header.frame_id = 'camera'
    return msg, Expect(True, content=content)


def rebuild_content(topic, cols, content):
    """Recompute the expected parse after editing column values in place."""
    if topic == 'objects':
        x, y, s, c = (col[2] for col in cols)
        return np.stack([x, y], 1).astype(np.float32), s.astype(np.float32), c
    ids, kp, sc = content
    x, y, s, person, joint = (col[2] for col in cols)
    rows = np.searchsorted(ids, person)
    kp = kp.copy()
    sc = sc.copy()
    kp[rows, joint, 0], kp[rows, joint, 1], sc[rows, joint] = x, y, s
    return ids, kp, sc


def build_bad(r, rng, stamps):
    """Return (msg, Expect) for a message with exactly one defect (poisoned coordinates)."""
    defect = r.variant
    r = Recipe(**{**r.__dict__, 'int_code': 5})  # poison person ids need 32 bits
    sec_ns = stamps.current()
    if r.topic == 'skeletons':
        persons = int(rng.choice((65, 300, 10_000))) if defect == 'too_many' else \
            int(rng.integers(1, 5))
        cols, _ = skeleton_columns(r, rng, persons, POISON_FRAC, ids_from=1_000_000,
                                   all_joints=True, one_joint=defect == 'too_many')
        idx_col, limit = 4, JOINTS
    else:
        count = int(rng.choice((257, 1000, 5000))) if defect == 'too_many' else \
            int(rng.integers(1, 9))
        cols, _ = object_columns(r, rng, count, POISON_FRAC)
        idx_col, limit = 3, CLASSES
    n = len(cols[0][2])
    i = int(rng.integers(0, n))
    value_defects = {
        'nan': (int(rng.integers(0, 3)), np.nan),
        'inf': (int(rng.integers(0, 3)), float(rng.choice((np.inf, -np.inf)))),
        'score_negative': (2, -float(rng.choice((1e-3, 0.5, 1e6)))),
        'score_above_one': (2, 1 + float(rng.choice((1e-3, 0.5, 1e6)))),
        'off_image': (int(rng.integers(0, 2)), float(rng.choice((-1, 1)))),
    }
    if defect in value_defects:
        col, value = value_defects[defect]
        if defect == 'off_image':
            size = W if col == 0 else H
            value = (2 * size + POISON_FRAC + rng.integers(0, 10**4) if value > 0
                     else -size - POISON_FRAC - rng.integers(0, 10**4))
        cols[col][2][i] = value
    elif defect == 'id_range':
        signed = int(rng.choice((1, 3, 5)))
        cols[idx_col] = (cols[idx_col][0], signed, cols[idx_col][2].copy())
        cols[idx_col][2][i] = int(rng.choice((-1, -100, limit, limit + 1, 127)))
    elif defect == 'duplicate_joint':
        j = (i + 1) % n if n > 1 else i
        cols[4][2][j] = cols[4][2][i]
        cols[3][2][j] = cols[3][2][i]
        if n == 1:  # one point cannot repeat itself: add a twin
            cols = [(name, code, np.concatenate([v, v])) for name, code, v in cols]
    msg = encode(cols, r, rng)
    required = [f for f in msg.fields if f.name in {c[0] for c in cols}]
    target = required[int(rng.integers(0, len(required)))]
    floats = [f for f in required if f.datatype in FLOAT_CODES]
    ints = [f for f in required if f.datatype in INT_CODES]
    if defect == 'missing_field':
        msg.fields = [f for f in msg.fields if f is not target]
    elif defect == 'duplicate_field':
        twin = PointField(name=target.name, offset=max(0, msg.point_step - 1),
                          datatype=2, count=1)
        msg.fields = list(msg.fields) + [twin]
    elif defect == 'float_as_int':
        floats[int(rng.integers(0, len(floats)))].datatype = int(rng.choice(INT_CODES))
    elif defect == 'int_as_float':
        ints[int(rng.integers(0, len(ints)))].datatype = int(rng.choice(FLOAT_CODES))
    elif defect == 'unknown_datatype':
        target.datatype = int(rng.choice((0, 9, 42, 255)))
    elif defect == 'count':
        target.count = int(rng.choice((0, 2, 3, 1000)))
    elif defect == 'offset_outside':
        target.offset = msg.point_step - np.dtype(DTYPES[target.datatype]).itemsize + \
            int(rng.integers(1, 100))
    elif defect == 'overlap':
        other = [f for f in floats if f is not target][0]  # >= 4 bytes: +1 lands inside it
        target.offset = other.offset + 1
    elif defect == 'point_step_zero':
        msg.point_step = 0
    elif defect == 'row_step':
        msg.row_step = msg.row_step + int(rng.choice((-1, 1, msg.point_step, 7)))
    elif defect == 'truncated':
        msg.data = bytes(msg.data[:-int(rng.integers(1, len(msg.data) + 1))])
    elif defect == 'oversized':
        msg.data = bytes(msg.data) + rng.bytes(int(rng.integers(1, 3 * msg.point_step)))
    if defect == 'nanosec':
        sec_ns = (sec_ns[0], int(rng.integers(1_000_000_000, 2**32)))
    elif defect == 'negative_sec':
        sec_ns = (-int(rng.integers(1, 2**31)), sec_ns[1])
    elif defect == 'far_future':
        sec_ns = (int(rng.integers(int(time.time()) + 120, 2**31)), sec_ns[1])
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec_ns
    return msg, Expect(False, reason=DEFECTS[defect])


def build_chaos(r, rng, stamps):
    """Return a good message with 1-4 structural mutations: no expectation but consistency."""
    msg, _ = build_good(Recipe(**{**r.__dict__, 'kind': 'good'}), rng, stamps)
    names = ('x', 'y', 'score', 'person', 'joint', 'class_id', 'z', '')
    for _ in range(int(r.variant)):
        what = int(rng.integers(0, 9))
        fields = list(msg.fields)
        if what == 0:
            msg.is_bigendian = not msg.is_bigendian  # data decoded in the wrong byte order
        elif what == 1 and fields:
            f = fields[int(rng.integers(0, len(fields)))]
            f.name = str(rng.choice(names))
        elif what == 2 and fields:
            f = fields[int(rng.integers(0, len(fields)))]
            f.datatype = int(rng.integers(0, 256))
        elif what == 3 and fields:
            f = fields[int(rng.integers(0, len(fields)))]
            f.offset = int(rng.choice((rng.integers(0, 64), rng.integers(0, 2**32))))
        elif what == 4:
            msg.point_step = int(rng.choice((rng.integers(0, 64), rng.integers(0, 2**31))))
        elif what == 5:
            msg.width = int(rng.choice((rng.integers(0, 64), rng.integers(0, 2**32))))
            msg.height = int(rng.integers(0, 4))
        elif what == 6:
            msg.row_step = int(rng.choice((msg.width * msg.point_step % 2**32,
                                           rng.integers(0, 2**32))))
        elif what == 7:
            data = bytearray(msg.data)
            if data:
                pos = rng.integers(0, len(data), int(rng.integers(1, 9)))
                for p in pos:
                    data[p] = int(rng.integers(0, 256))
            msg.data = bytes(data[:int(rng.integers(0, len(data) + 2))])
        else:
            msg.header.stamp.sec = int(rng.choice((0, 1, -1, 2**31 - 1,
                                                   msg.header.stamp.sec - 3)))
            msg.header.stamp.nanosec = int(rng.choice((0, 999_999_999, 10**9)))
    return msg, Expect(None)


def build(r, stamps):
    rng = np.random.default_rng(r.seed)
    maker = {'good': build_good, 'edge': build_good, 'bad': build_bad,
             'chaos': build_chaos}[r.kind]
    return maker(r, rng, stamps)


# --- checking the node ----------------------------------------------------------------------

class Checker:
    """Feeds messages to a node's callbacks and checks every consequence."""

    def __init__(self, node):
        self.node = node
        self.stamps = Stamps()
        self.stats = Counter()
        self.windows = 0
        self.checks = 0

    def buffers(self):
        core = self.node.core
        return list(core.window._frames), list(core.sync._objects)

    def totals(self, topic):
        node = self.node
        return (node.inputs.received[topic],
                sum(n for (t, _), n in node.inputs.rejected.items() if t == topic))

    def deliver(self, r):
        node = self.node
        msg, expect = build(r, self.stamps)
        before = self.buffers()
        got, bad = self.totals(r.topic)
        reasons = Counter(node.inputs.rejected)
        (node.on_skeletons if r.topic == 'skeletons' else node.on_objects)(msg)
        got2, bad2 = self.totals(r.topic)
        assert (got2 - got, bad2 - bad) in ((1, 0), (0, 1)), r
        accepted = got2 > got
        new_reasons = [k for k in node.inputs.rejected if node.inputs.rejected[k] != reasons[k]]
        assert all(reason != 'internal' for _, reason in new_reasons), (r, new_reasons)
        if expect.accept is not None:
            assert accepted == expect.accept, (r, new_reasons)
        if not accepted:
            assert self.buffers() == before, r  # a rejected message changes nothing
            if expect.reason:
                assert new_reasons == [(r.topic, expect.reason)], (r, new_reasons)
        else:
            self.check_stored(r, msg, expect)
        self.stats[(r.topic, r.kind, 'accepted' if accepted else 'rejected')] += 1

    def check_stored(self, r, msg, expect):
        """Find the accepted message's frame at its stamp and compare it with the encoding."""
        stamp = int(msg.header.stamp.sec) + int(msg.header.stamp.nanosec) * 1e-9
        core = self.node.core
        stamps, items = ((core.window._stamps, core.window._frames) if r.topic == 'skeletons'
                         else (core.sync._stamps, core.sync._objects))
        i = bisect.bisect_left(stamps, stamp)
        assert i < len(stamps) and stamps[i] == stamp, r
        if expect.content is None:
            return
        item = items[i]
        if r.topic == 'skeletons':
            ids, kp, sc = expect.content
            np.testing.assert_array_equal(item.persons, ids)
            np.testing.assert_array_equal(item.keypoints, kp)
            np.testing.assert_array_equal(item.scores, sc)
        else:
            xy, sc, cls = expect.content
            np.testing.assert_array_equal(item.xy, xy)
            np.testing.assert_array_equal(item.scores, sc)
            np.testing.assert_array_equal(item.class_ids, cls)

    def check_window(self, poison=True):
        """Cut a window as the stride timer would and look for points of rejected messages."""
        snap, _ = self.node.core.snapshot()
        if snap is None:
            return
        self.windows += 1
        clip = snap.clip
        joints = clip['keypoint'][clip['keypoint_score'] > 0]
        objs = clip['object_xy'][clip['object_score'] > 0]
        if poison:
            for points in (joints, objs):
                assert np.all(np.mod(points, 1.0) == GOOD_FRAC), points[
                    np.mod(points, 1.0) != GOOD_FRAC][:5]

    def run_window(self):
        """Let the node's own timer callback cut and classify a window."""
        self.node.on_timer()
        assert wait_until(self.node.worker.idle)


@pytest.fixture(scope='module')
def fuzz_node(ros_context, small_checkpoint):
    node = RecognizerNode(context=ros_context, namespace='fuzz', parameter_overrides=[
        Parameter('model_path', value=str(small_checkpoint)), Parameter('warmup', value=False),
        Parameter('min_frames', value=1), Parameter('window_sec', value=1.0),
        Parameter('min_window_fill', value=0.0),  # a window from any one frame on
        Parameter('early_cut', value=False)])  # windows only when the checker asks for one
    yield node
    node.destroy_node()


def run_fuzz(checker, kinds, examples, per_example, poison):
    @settings(max_examples=examples, **SETTINGS)
    @given(st.lists(recipe(st.sampled_from(kinds)), min_size=per_example,
                    max_size=per_example))
    def batch(rs):
        for k, r in enumerate(rs):
            checker.deliver(r)
            if k % 10 == 9:
                checker.checks += 1
                if checker.checks % 40 == 0:
                    checker.run_window()  # now and then, a real classified window
                else:
                    checker.check_window(poison)
    batch()


def test_fuzzed_messages_are_rejected_whole_and_good_ones_all_counted(fuzz_node):
    checker = Checker(fuzz_node)
    # Defects and edge cases, each with a known verdict, interleaved with good messages.
    run_fuzz(checker, ('good', 'good', 'edge', 'bad', 'bad', 'bad'), 140, 50, poison=True)
    # Structural chaos (random field tables, sizes, bytes, byte order): any verdict, but
    # consistent and never an internal error.
    run_fuzz(checker, ('good', 'chaos', 'chaos'), 60, 50, poison=False)
    stats = checker.stats
    total = stats.total()
    print('fuzz', total, 'messages,', checker.windows, 'windows cut,', dict(stats))
    assert total >= 10_000
    for topic in ('skeletons', 'objects'):
        assert stats[(topic, 'bad', 'rejected')] > 1000
        assert stats[(topic, 'good', 'accepted')] > 1000
        assert stats[(topic, 'edge', 'accepted')] > 200
        assert stats[(topic, 'chaos', 'rejected')] > 200
        assert stats[(topic, 'good', 'rejected')] == stats[(topic, 'edge', 'rejected')] == 0
        assert stats[(topic, 'bad', 'accepted')] == 0
    reasons = {reason for (_, reason) in fuzz_node.inputs.rejected}
    assert reasons >= set(DEFECTS.values()) and 'internal' not in reasons
    assert checker.windows > 500 and fuzz_node.inputs.windows >= 5


def test_huge_point_step_is_a_layout_rejection(fuzz_node):
    checker = Checker(fuzz_node)
    msg, _ = build(Recipe('skeletons', 'good', '', 7, 5, False, 0, 0, 0, False, 1),
                   checker.stamps)
    msg.point_step = 2**31
    msg.row_step = 0
    msg.width = msg.height = 0
    msg.data = b''
    before = fuzz_node.inputs.rejected[('skeletons', 'layout')]
    fuzz_node.on_skeletons(msg)
    assert fuzz_node.inputs.rejected[('skeletons', 'layout')] == before + 1


def test_a_fuzzed_sample_over_dds_is_counted_the_same(ros_context, small_checkpoint):
    node = RecognizerNode(context=ros_context, namespace='fuzz_dds', parameter_overrides=[
        Parameter('model_path', value=str(small_checkpoint)), Parameter('warmup', value=False),
        Parameter('min_frames', value=1), Parameter('min_window_fill', value=0.0),
        Parameter('qos', value='reliable'),
        Parameter('qos_depth', value=1000)])
    client = rclpy.create_node('fuzz_dds_client', namespace='fuzz_dds', context=ros_context)
    pubs = {t: client.create_publisher(PointCloud2, t, RELIABLE)
            for t in ('skeletons', 'objects')}
    spin = SpinThread(node, client)
    try:
        assert wait_until(lambda: all(p.get_subscription_count() == 1 for p in pubs.values()))
        stamps = Stamps()
        rng = np.random.default_rng(7)
        expected = Counter()
        sent = 0
        for k in range(400):
            topic = ('skeletons', 'objects')[k % 2]
            kind = ('good', 'edge', 'bad', 'bad')[int(rng.integers(0, 4))]
            names = [d for d in DEFECTS if topic == 'skeletons' or d != 'duplicate_joint']
            variant = {'good': '', 'edge': str(rng.choice(EDGES)),
                       'bad': str(rng.choice(names))}[kind]
            if kind == 'bad' and variant == 'too_many':
                variant = 'truncated'  # keep messages small for DDS
            r = Recipe(topic, kind, variant, int(rng.choice(FLOAT_CODES)), 5, bool(k % 3),
                       int(rng.integers(0, 3)), int(rng.integers(0, 4)), int(k % 3),
                       bool(k % 5 == 0), int(rng.integers(0, 2**32)))
            msg, expect = build(r, stamps)
            expected[(topic, 'accepted' if expect.accept else expect.reason)] += 1
            pubs[topic].publish(msg)
            sent += 1

        inputs = node.inputs

        def counted():
            return sum(inputs.received.values()) + sum(inputs.rejected.values()) == sent
        assert wait_until(counted, timeout=30), (dict(inputs.received), dict(inputs.rejected))
        got = Counter({(t, 'accepted'): n for t, n in inputs.received.items()})
        got.update(inputs.rejected)
        assert got == expected
        snap, _ = node.core.snapshot()
        if snap is not None:
            clip = snap.clip
            for points in (clip['keypoint'][clip['keypoint_score'] > 0],
                           clip['object_xy'][clip['object_score'] > 0]):
                assert np.all(np.mod(points, 1.0) == GOOD_FRAC)  # no point of a rejected one
    finally:
        spin.stop()
        client.destroy_node()
        node.destroy_node()


def test_every_defect_recipe_produces_its_defect(fuzz_node):
    """Each defect builder really yields the rejection it stands for (guards the fuzzer)."""
    checker = Checker(fuzz_node)
    for topic in ('skeletons', 'objects'):
        for defect in DEFECTS:
            if topic == 'objects' and defect == 'duplicate_joint':
                continue
            for seed in range(3):
                r = Recipe(topic, 'bad', defect, 7 + seed % 2, 5, bool(seed % 2), seed, seed,
                           seed % 3, seed == 1, seed)
                checker.deliver(r)  # asserts the rejection reason
    assert checker.stats == Counter({('skeletons', 'bad', 'rejected'): 3 * len(DEFECTS),
                                     ('objects', 'bad', 'rejected'): 3 * (len(DEFECTS) - 1)})
