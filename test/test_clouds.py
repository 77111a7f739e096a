"""Tests of PointCloud2 <-> frame conversion and of the rejection rules."""

import array
from types import SimpleNamespace

import numpy as np
import pytest

from skobj_ros.messages.clouds import (objects_from_cloud, objects_to_cloud, REASONS,
                                       skeletons_from_cloud, skeletons_to_cloud)
from skobj_ros.messages.errors import CloudError
from skobj_ros.messages.stamps import sec_to_stamp, stamp_to_sec

CODES = {'i1': 1, 'u1': 2, 'i2': 3, 'u2': 4, 'i4': 5, 'u4': 6, 'f4': 7, 'f8': 8}


def make_cloud(columns, order=None, pad=0, bigendian=False, sec=5, nanosec=250_000_000,
               height=1, data_as='bytes', extra=()):
    """
    Build a duck-typed PointCloud2 (what rosbags deserializes) from named columns.

    ``columns`` maps a field name to (numpy type string, values); ``order`` is
    the byte layout order; ``pad`` bytes are appended to each point; ``extra``
    lists (name, type) fields filled with junk.
    """
    names = list(order or columns)
    specs = dict(columns)
    rng = np.random.default_rng(0)
    n = len(next(iter(columns.values()))[1])
    for name, typ in extra:
        specs[name] = (typ, rng.integers(0, 100, n))
        names.insert(len(names) // 2, name)
    offsets, offset = {}, 0
    for name in names:
        offsets[name] = offset
        offset += np.dtype(specs[name][0]).itemsize
    point_step = offset + pad
    endian = '>' if bigendian else '<'
    dtype = np.dtype({'names': names,
                      'formats': [np.dtype(specs[k][0]).newbyteorder(endian) for k in names],
                      'offsets': [offsets[k] for k in names], 'itemsize': point_step})
    points = np.zeros(n, dtype=dtype)
    for name in names:
        points[name] = specs[name][1]
    raw = points.tobytes()
    data = {'bytes': raw, 'bytearray': bytearray(raw), 'array': array.array('B', raw),
            'list': list(raw), 'ndarray': np.frombuffer(raw, np.uint8).copy()}[data_as]
    fields = [SimpleNamespace(name=k, offset=offsets[k], datatype=CODES[specs[k][0]], count=1)
              for k in names]
    return SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec), frame_id='c'),
        height=height, width=n // height, fields=fields, is_bigendian=bigendian,
        point_step=point_step, row_step=point_step * (n // height), data=data, is_dense=True)


def skeleton_columns(persons=(4, 1), joints=17, ftype='f4', itype='i4', seed=1):
    rng = np.random.default_rng(seed)
    p = np.repeat(np.asarray(persons), joints)
    j = np.tile(np.arange(joints), len(persons))
    n = p.size
    return {
        'x': (ftype, rng.uniform(0, 640, n)), 'y': (ftype, rng.uniform(0, 480, n)),
        'score': (ftype, rng.uniform(0, 1, n)), 'person': (itype, p), 'joint': (itype, j),
    }


def object_columns(n=5, ftype='f4', itype='i4'):
    rng = np.random.default_rng(2)
    return {'x': (ftype, rng.uniform(0, 640, n)), 'y': (ftype, rng.uniform(0, 480, n)),
            'score': (ftype, rng.uniform(0, 1, n)), 'class_id': (itype, np.arange(n) % 7)}


def expected(columns, num_joints=17):
    """Return (persons, keypoints, scores) computed the slow, obvious way."""
    persons = sorted({int(v) for v in columns['person'][1]})
    kp = np.zeros((len(persons), num_joints, 2), np.float32)
    sc = np.zeros((len(persons), num_joints), np.float32)
    for i in range(len(columns['x'][1])):
        r = persons.index(int(columns['person'][1][i]))
        j = int(columns['joint'][1][i])
        kp[r, j] = columns['x'][1][i], columns['y'][1][i]
        sc[r, j] = columns['score'][1][i]
    return np.asarray(persons), kp, sc


def check_skeletons(msg, columns):
    got = skeletons_from_cloud(msg)
    persons, kp, sc = expected(columns)
    np.testing.assert_array_equal(got.persons, persons)
    np.testing.assert_allclose(got.keypoints, kp, rtol=1e-6)
    np.testing.assert_allclose(got.scores, sc, rtol=1e-6)
    assert got.keypoints.dtype == np.float32 and got.scores.dtype == np.float32
    assert got.persons.dtype == np.int64
    assert got.stamp == pytest.approx(5.25)
    return got


def test_decodes_rows_sorted_by_person_id():
    cols = skeleton_columns(persons=(9, 2, 5))
    got = check_skeletons(make_cloud(cols), cols)
    assert got.persons.tolist() == [2, 5, 9]
    assert got.keypoints.shape == (3, 17, 2)


@pytest.mark.parametrize('order', [
    ['joint', 'score', 'x', 'person', 'y'],
    ['person', 'y', 'joint', 'x', 'score'],
])
def test_field_order_offsets_padding_and_extra_fields(order):
    cols = skeleton_columns()
    msg = make_cloud(cols, order=order, pad=7, extra=[('rgb', 'u4'), ('id2', 'f8')])
    check_skeletons(msg, cols)


@pytest.mark.parametrize('itype', ['i1', 'u1', 'i2', 'u2', 'i4', 'u4'])
@pytest.mark.parametrize('ftype', ['f4', 'f8'])
def test_every_integer_and_float_datatype(itype, ftype):
    cols = skeleton_columns(persons=(3, 0), itype=itype, ftype=ftype)
    check_skeletons(make_cloud(cols), cols)
    obj = objects_from_cloud(make_cloud(object_columns(ftype=ftype, itype=itype)))
    assert obj.class_ids.tolist() == [0, 1, 2, 3, 4]


@pytest.mark.parametrize('ftype', ['f4', 'f8'])
def test_big_endian_cloud_decodes(ftype):
    cols = skeleton_columns(ftype=ftype, itype='u2')
    msg = make_cloud(cols, bigendian=True, pad=3, order=['y', 'person', 'x', 'joint', 'score'])
    check_skeletons(msg, cols)
    little = skeletons_from_cloud(make_cloud(cols))
    np.testing.assert_array_equal(skeletons_from_cloud(msg).keypoints, little.keypoints)


@pytest.mark.parametrize('data_as', ['bytes', 'bytearray', 'array', 'list', 'ndarray'])
def test_data_containers(data_as):
    cols = skeleton_columns()
    check_skeletons(make_cloud(cols, data_as=data_as), cols)


def test_height_above_one_is_accepted():
    cols = skeleton_columns(persons=(0, 1))
    check_skeletons(make_cloud(cols, height=2), cols)


def test_missing_joints_get_zero_score_and_coords():
    cols = skeleton_columns(persons=(1,))
    keep = np.array([j not in (3, 9) for j in range(17)])
    cols = {k: (t, np.asarray(v)[keep]) for k, (t, v) in cols.items()}
    got = skeletons_from_cloud(make_cloud(cols))
    assert got.scores[0, 3] == 0 and got.scores[0, 9] == 0
    assert np.all(got.keypoints[0, [3, 9]] == 0)
    assert np.all(got.scores[0, keep] > 0)


def test_empty_clouds():
    cols = {k: (t, v[:0]) for k, (t, v) in skeleton_columns().items()}
    got = skeletons_from_cloud(make_cloud(cols))
    assert got.keypoints.shape == (0, 17, 2) and got.scores.shape == (0, 17)
    assert got.num_persons == 0 and got.stamp == pytest.approx(5.25)
    ocols = {k: (t, v[:0]) for k, (t, v) in object_columns().items()}
    obj = objects_from_cloud(make_cloud(ocols))
    assert obj.num_objects == 0 and obj.xy.shape == (0, 2)
    bare = SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=1, nanosec=0)),
                           height=0, width=0, fields=[], is_bigendian=False, point_step=0,
                           row_step=0, data=b'')
    assert skeletons_from_cloud(bare).num_persons == 0
    assert objects_from_cloud(bare).num_objects == 0


def test_round_trip_builders_rclpy():
    pytest.importorskip('sensor_msgs.msg')
    rng = np.random.default_rng(3)
    kp = rng.uniform(0, 1000, (3, 17, 2)).astype(np.float32)
    sc = rng.uniform(0, 1, (3, 17)).astype(np.float32)
    sc[1, 4] = 0.0
    for dtype in (np.float32, np.float64):
        msg = skeletons_to_cloud(kp, sc, 1712.5, persons=[30, 10, 20], dtype=dtype)
        assert msg.width == 51 and msg.is_dense
        got = skeletons_from_cloud(msg, received=9.0)
        assert got.persons.tolist() == [10, 20, 30]
        np.testing.assert_array_equal(got.keypoints, kp[[1, 2, 0]])
        np.testing.assert_array_equal(got.scores, sc[[1, 2, 0]])
        assert got.stamp == pytest.approx(1712.5) and got.received == 9.0
    msg = objects_to_cloud([[1.5, 2.5], [3.0, 4.0]], [0.9, 0.1], [6, 0], sec_to_stamp(2.0))
    obj = objects_from_cloud(msg)
    np.testing.assert_array_equal(obj.xy, [[1.5, 2.5], [3.0, 4.0]])
    np.testing.assert_allclose(obj.scores, [0.9, 0.1], rtol=1e-6)
    assert obj.class_ids.tolist() == [6, 0] and obj.stamp == 2.0


def test_rosbags_deserialized_message():
    serialization = pytest.importorskip('rclpy.serialization')
    typesys = pytest.importorskip('rosbags.typesys')
    store = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
    kp = np.arange(2 * 17 * 2, dtype=np.float32).reshape(2, 17, 2)
    sc = np.full((2, 17), 0.5, np.float32)
    raw = serialization.serialize_message(skeletons_to_cloud(kp, sc, 3.5, persons=[8, 1]))
    msg = store.deserialize_cdr(raw, 'sensor_msgs/msg/PointCloud2')
    assert isinstance(msg.data, np.ndarray)
    got = skeletons_from_cloud(msg)
    assert got.persons.tolist() == [1, 8]
    np.testing.assert_array_equal(got.keypoints, kp[[1, 0]])


def test_stamp_helpers():
    pytest.importorskip('builtin_interfaces.msg')
    for t in (0.0, 1.000000001, 1712345678.123456789, 2.9999999999):
        assert stamp_to_sec(sec_to_stamp(t)) == pytest.approx(t, abs=1e-9 * max(1, t))
    s = sec_to_stamp(2.9999999999)
    assert s.nanosec < 1_000_000_000
    with pytest.raises(ValueError):
        sec_to_stamp(-1.0)


def rejects(reason, field, value_text, fn, msg, **kw):
    with pytest.raises(CloudError) as info:
        fn(msg, **kw)
    err = info.value
    assert isinstance(err, ValueError)
    assert err.reason == reason and err.reason in REASONS
    assert err.field == field
    text = str(err)
    assert f"field '{field}'" in text and value_text in text, text
    return err


def with_value(cols, name, index, value):
    typ, values = cols[name]
    values = np.array(values, dtype=np.float64 if typ[0] == 'f' else np.int64)
    values[index] = value
    return dict(cols, **{name: (typ, values)})


def test_reject_missing_field():
    cols = skeleton_columns()
    del cols['joint']
    rejects('missing_field', 'joint', 'absent', skeletons_from_cloud, make_cloud(cols))
    ocols = object_columns()
    del ocols['class_id']
    rejects('missing_field', 'class_id', 'absent', objects_from_cloud, make_cloud(ocols))


def test_reject_duplicated_field_name_but_not_extra_duplicates():
    msg = make_cloud(skeleton_columns(), extra=[('rgb', 'u4')])
    msg.fields.append(SimpleNamespace(name='score', offset=0, datatype=7, count=1))
    rejects('duplicate', 'score', 'offsets', skeletons_from_cloud, msg)
    msg = make_cloud(skeleton_columns(), extra=[('rgb', 'u4')])
    rgb = [f for f in msg.fields if f.name == 'rgb'][0]
    msg.fields.append(SimpleNamespace(name='rgb', offset=rgb.offset, datatype=6, count=1))
    assert skeletons_from_cloud(msg).num_persons == 2


def test_reject_wrong_datatypes():
    msg = make_cloud(skeleton_columns())
    msg.fields[0].datatype = 42
    rejects('datatype', 'x', '42', skeletons_from_cloud, msg)
    rejects('datatype', 'score', 'int32', skeletons_from_cloud,
            make_cloud(dict(skeleton_columns(), score=('i4', np.zeros(34)))))
    rejects('datatype', 'joint', 'float32', skeletons_from_cloud,
            make_cloud(dict(skeleton_columns(), joint=('f4', np.zeros(34)))))
    rejects('datatype', 'class_id', 'float64', objects_from_cloud,
            make_cloud(dict(object_columns(), class_id=('f8', np.zeros(5)))))
    msg = make_cloud(skeleton_columns())
    msg.fields[1].count = 2
    rejects('datatype', 'y', 'count 2', skeletons_from_cloud, msg)


def test_reject_layout_errors():
    msg = make_cloud(skeleton_columns())
    msg.fields[4].offset = msg.point_step - 2
    rejects('layout', 'joint', f'offset {msg.point_step - 2}', skeletons_from_cloud, msg)
    msg = make_cloud(skeleton_columns())
    msg.fields[1].offset = 2
    rejects('layout', 'y', 'offset 2', skeletons_from_cloud, msg)  # overlaps x
    msg = make_cloud(skeleton_columns())
    msg.point_step = 0
    rejects('layout', 'point_step', '0', skeletons_from_cloud, msg)
    msg = make_cloud(skeleton_columns())
    msg.point_step = 16
    rejects('layout', 'joint', 'offset 16', skeletons_from_cloud, msg)
    msg = make_cloud(skeleton_columns())
    msg.row_step += 1
    rejects('layout', 'row_step', str(msg.row_step), skeletons_from_cloud, msg)
    msg = make_cloud(skeleton_columns(), height=2)
    msg.row_step *= 2
    rejects('layout', 'row_step', str(msg.row_step), skeletons_from_cloud, msg)
    msg = make_cloud(skeleton_columns())
    msg.data = msg.data + b'\0' * msg.point_step
    rejects('layout', 'data', f'{len(msg.data)} bytes', skeletons_from_cloud, msg)
    msg = make_cloud(skeleton_columns(), data_as='list')
    msg.data[0] = 300
    rejects('layout', 'data', 'list', skeletons_from_cloud, msg)


def test_reject_truncated_data():
    msg = make_cloud(skeleton_columns())
    msg.data = msg.data[:-1]
    rejects('truncated', 'data', f'{len(msg.data)} bytes', skeletons_from_cloud, msg)
    msg = make_cloud(object_columns(), data_as='ndarray')
    msg.width += 1
    msg.row_step += msg.point_step
    rejects('truncated', 'data', f'{msg.data.size} bytes', objects_from_cloud, msg)


@pytest.mark.parametrize('field', ['x', 'y', 'score'])
@pytest.mark.parametrize('value', [np.nan, np.inf, -np.inf])
def test_reject_not_finite(field, value):
    cols = with_value(skeleton_columns(), field, 3, value)
    err = rejects('not_finite', field, f'{value!r} at point 3', skeletons_from_cloud,
                  make_cloud(cols))
    assert err.point == 3
    assert str(err).startswith(f"skeletons: field '{field}' = ")
    ocols = with_value(object_columns(), field, 1, value)
    rejects('not_finite', field, 'at point 1', objects_from_cloud, make_cloud(ocols))


def test_reject_float64_overflowing_float32():
    cols = with_value(skeleton_columns(ftype='f8'), 'x', 5, 1e300)
    rejects('not_finite', 'x', '1e+300 at point 5', skeletons_from_cloud, make_cloud(cols))


def test_nan_message_matches_contract_example():
    cols = with_value(skeleton_columns(), 'score', 3, np.nan)
    with pytest.raises(CloudError, match=r"^skeletons: field 'score' = nan at point 3: "
                                         r'not finite$'):
        skeletons_from_cloud(make_cloud(cols))


@pytest.mark.parametrize('value', [-0.01, 1.5])
def test_reject_score_range(value):
    cols = with_value(skeleton_columns(), 'score', 7, value)
    rejects('score_range', 'score', 'at point 7', skeletons_from_cloud, make_cloud(cols))
    ocols = with_value(object_columns(), 'score', 0, value)
    rejects('score_range', 'score', str(value), objects_from_cloud, make_cloud(ocols))


def test_score_bounds_are_inclusive():
    cols = with_value(with_value(skeleton_columns(), 'score', 0, 0.0), 'score', 1, 1.0)
    got = skeletons_from_cloud(make_cloud(cols))
    assert got.scores.min() == 0.0 and got.scores.max() == 1.0


def test_reject_index_range():
    cols = with_value(skeleton_columns(), 'joint', 20, 17)
    rejects('index_range', 'joint', '17 at point 20', skeletons_from_cloud, make_cloud(cols))
    cols = with_value(skeleton_columns(), 'joint', 2, -1)
    rejects('index_range', 'joint', '-1 at point 2', skeletons_from_cloud, make_cloud(cols))
    cols = skeleton_columns(joints=17)
    rejects('index_range', 'joint', '13', skeletons_from_cloud, make_cloud(cols), num_joints=13)
    ocols = with_value(object_columns(), 'class_id', 4, 7)
    rejects('index_range', 'class_id', '7 at point 4', objects_from_cloud, make_cloud(ocols))
    ocols = with_value(object_columns(), 'class_id', 0, -3)
    rejects('index_range', 'class_id', '-3 at point 0', objects_from_cloud, make_cloud(ocols))


def test_reject_duplicated_person_joint_pair():
    cols = with_value(skeleton_columns(persons=(4, 1)), 'joint', 17 + 5, 6)
    err = rejects('duplicate', 'joint', 'person 1 joint 6', skeletons_from_cloud,
                  make_cloud(cols))
    assert err.point in (17 + 5, 17 + 6)


def test_reject_too_many():
    cols = skeleton_columns(persons=tuple(range(5)), joints=2)
    rejects('too_many', 'person', '5 persons', skeletons_from_cloud, make_cloud(cols),
            max_persons=4)
    assert skeletons_from_cloud(make_cloud(cols), max_persons=5).num_persons == 5
    rejects('too_many', 'width', '5 objects', objects_from_cloud,
            make_cloud(object_columns(5)), max_objects=4)
    assert objects_from_cloud(make_cloud(object_columns(5)), max_objects=5).num_objects == 5


def test_reject_off_image():
    size = (640, 480)
    for field, value in (('x', -640.5), ('x', 1280.5), ('y', -481.0), ('y', 961.0)):
        cols = with_value(skeleton_columns(), field, 9, value)
        rejects('off_image', field, f'{value!r} at point 9', skeletons_from_cloud,
                make_cloud(cols), image_size=size)
        assert skeletons_from_cloud(make_cloud(cols)).num_persons == 2  # no size, no check
        ocols = with_value(object_columns(), field, 2, value)
        rejects('off_image', field, 'at point 2', objects_from_cloud, make_cloud(ocols),
                image_size=size)
    edge = with_value(with_value(skeleton_columns(), 'x', 0, -640.0), 'y', 1, 960.0)
    assert skeletons_from_cloud(make_cloud(edge), image_size=size).num_persons == 2


def test_reject_stamp():
    rejects('stamp', 'header.stamp.sec', '-1', skeletons_from_cloud,
            make_cloud(skeleton_columns(), sec=-1))
    rejects('stamp', 'header.stamp.nanosec', '1000000000', objects_from_cloud,
            make_cloud(object_columns(), nanosec=1_000_000_000))
