"""
Conversion between sensor_msgs/PointCloud2 and the frame containers.

This is the only module that knows the topic schema.  Skeletons travel as one
point per keypoint with fields ``x``, ``y``, ``score`` (float), ``person`` and
``joint`` (integer); objects as one point per instance with ``x``, ``y``,
``score`` and ``class_id``.  Fields are found by name, so their order, offsets,
padding and any extra fields are up to the producer.

Parsing only reads attributes, so messages from rclpy and messages
deserialized by the ``rosbags`` library both work, and nothing ROS is
imported unless a cloud is built.  A message that breaks the contract is
rejected whole with a :class:`CloudError` naming the field, the value and a
short reason code: a half-used message would feed the recognizer a frame that
looks plausible but is not what the camera saw.

Decisions worth knowing:

* ``data`` must be exactly ``height * row_step`` bytes.  Shorter is
  ``'truncated'``; longer is rejected too (``'layout'``), because the only way
  to get surplus bytes is a width or row_step that disagrees with the data,
  and decoding the prefix would silently drop persons.
* A cloud with no points is a frame with no persons / no objects.  If it also
  has no fields (a default-constructed message) its layout is not checked;
  otherwise the fields are checked as for any other cloud, so a broken schema
  is caught even while nothing is detected.
* Only the required field names must be unique; duplicated extra fields are
  ignored like every other extra field.
"""

from typing import Any, Dict, List, Literal, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import ArrayLike, DTypeLike
from skobj_ros.messages.errors import CloudError
from skobj_ros.messages.frames import Objects, Skeletons
from skobj_ros.messages.stamps import sec_to_stamp, stamp_to_sec

#: Stable short codes in :attr:`CloudError.reason`, for counting rejections.
REASONS = (
    'missing_field',  # a required field is not in ``fields``
    'datatype',       # unknown datatype code, float/integer mismatch, count != 1
    'layout',         # point_step, row_step, height, offsets or data length inconsistent
    'truncated',      # data shorter than height * row_step
    'not_finite',     # NaN or inf in x, y or score
    'score_range',    # score outside [0, 1]
    'index_range',    # joint or class_id outside [0, num)
    'duplicate',      # a required field name twice, or a (person, joint) pair twice
    'too_many',       # more persons / objects than allowed
    'off_image',      # a point farther than one image size outside the image
    'stamp',          # negative sec or nanosec outside [0, 1e9)
)

#: PointField datatype codes and the numpy type each one stores.
_DATATYPES: Dict[int, np.dtype] = {
    1: np.dtype('i1'), 2: np.dtype('u1'), 3: np.dtype('i2'), 4: np.dtype('u2'),
    5: np.dtype('i4'), 6: np.dtype('u4'), 7: np.dtype('f4'), 8: np.dtype('f8'),
}
_FLOAT_CODES = frozenset((7, 8))
_INT_CODES = frozenset((1, 2, 3, 4, 5, 6))
_FLOAT32, _FLOAT64, _INT32 = 7, 8, 5

#: A required field: (name, 'float' | 'int').
FieldSpec = Tuple[Tuple[str, str], ...]
#: A message's fields as (name, offset, datatype, count).
Fields = Tuple[Tuple[str, int, int, int], ...]

_SKELETON_FIELDS: FieldSpec = (('x', 'float'), ('y', 'float'), ('score', 'float'),
                               ('person', 'int'), ('joint', 'int'))
_OBJECT_FIELDS: FieldSpec = (('x', 'float'), ('y', 'float'), ('score', 'float'),
                             ('class_id', 'int'))

# Validated layouts keyed by their fields' description: a stream keeps one
# layout, so the checks and the dtype construction run once per stream.
_LAYOUT_CACHE: Dict[Tuple[str, FieldSpec, Fields, int, bool], np.dtype] = {}
_LAYOUT_CACHE_MAX = 64


def _data_bytes(kind: str, data: Any) -> np.ndarray:
    """Return the message data as a 1-D uint8 array without copying when possible."""
    if isinstance(data, np.ndarray):
        if data.dtype.itemsize != 1:
            raise CloudError(kind, 'data', str(data.dtype), 'layout',
                             'array data must have 1-byte elements')
        return np.ascontiguousarray(data).reshape(-1).view(np.uint8)
    if isinstance(data, (list, tuple)):
        try:
            return np.array(data, dtype=np.uint8)
        except (OverflowError, ValueError, TypeError) as err:
            raise CloudError(kind, 'data', type(data).__name__, 'layout',
                             f'not a list of bytes ({err})') from None
    try:
        return np.frombuffer(data, dtype=np.uint8)
    except (TypeError, ValueError) as err:
        raise CloudError(kind, 'data', type(data).__name__, 'layout',
                         f'not a byte buffer ({err})') from None


#: Largest point_step accepted: far above any real layout, well below numpy's dtype limit
#: (2**31), which would otherwise fail with a ValueError instead of a rejection.
MAX_POINT_STEP = 65536


def _layout(kind: str, spec: FieldSpec, fields: Fields, point_step: int,
            bigendian: bool) -> np.dtype:
    """Check the required fields against point_step and return the structured dtype."""
    key = (kind, spec, fields, point_step, bigendian)
    cached = _LAYOUT_CACHE.get(key)
    if cached is not None:
        return cached
    if point_step <= 0:
        raise CloudError(kind, 'point_step', point_step, 'layout', 'must be > 0')
    if point_step > MAX_POINT_STEP:
        raise CloudError(kind, 'point_step', point_step, 'layout',
                         f'must be at most {MAX_POINT_STEP} bytes')
    found: Dict[str, Tuple[int, int, int]] = {}
    for name, offset, datatype, count in fields:
        if name in found and any(name == req for req, _ in spec):
            raise CloudError(kind, name, f'offsets {found[name][0]} and {offset}',
                             'duplicate', 'field name appears twice')
        found.setdefault(name, (offset, datatype, count))
    names, formats, offsets = [], [], []
    order: Literal['>', '<'] = '>' if bigendian else '<'
    spans: List[Tuple[int, int, str]] = []
    for name, family in spec:
        if name not in found:
            raise CloudError(kind, name, 'absent', 'missing_field', 'required field is missing')
        offset, datatype, count = found[name]
        if datatype not in _DATATYPES:
            raise CloudError(kind, name, datatype, 'datatype', 'unknown PointField datatype')
        codes = _FLOAT_CODES if family == 'float' else _INT_CODES
        if datatype not in codes:
            raise CloudError(kind, name, f'{_DATATYPES[datatype]} ({datatype})', 'datatype',
                             'must be a FLOAT32/FLOAT64' if family == 'float'
                             else 'must be an integer PointField type')
        if count != 1:
            raise CloudError(kind, name, f'count {count}', 'datatype', 'count must be 1')
        size = _DATATYPES[datatype].itemsize
        if offset < 0 or offset + size > point_step:
            raise CloudError(kind, name, f'offset {offset}', 'layout',
                             f'{size}-byte field does not fit point_step {point_step}')
        spans.append((offset, offset + size, name))
        names.append(name)
        formats.append(_DATATYPES[datatype].newbyteorder(order))
        offsets.append(offset)
    spans.sort()
    for (_, end, first), (start, _, second) in zip(spans, spans[1:]):
        if start < end:
            raise CloudError(kind, second, f'offset {start}', 'layout',
                             f'overlaps field {first!r}')
    dtype = np.dtype({'names': names, 'formats': formats, 'offsets': offsets,
                      'itemsize': point_step})
    if len(_LAYOUT_CACHE) >= _LAYOUT_CACHE_MAX:
        _LAYOUT_CACHE.clear()
    _LAYOUT_CACHE[key] = dtype
    return dtype


def _decode(kind: str, msg: Any, spec: FieldSpec) -> Tuple[float, Optional[np.ndarray]]:
    """Return the stamp and the structured point array of a cloud (possibly empty)."""
    stamp = stamp_to_sec(msg.header.stamp, kind)
    height, width = int(msg.height), int(msg.width)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    if height < 0 or width < 0:
        raise CloudError(kind, 'height' if height < 0 else 'width',
                         min(height, width), 'layout', 'negative')
    fields = tuple((f.name, int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields)
    data = _data_bytes(kind, msg.data)
    count = height * width
    if count == 0 and not fields:
        if data.size:
            raise CloudError(kind, 'data', f'{data.size} bytes', 'layout',
                             'a cloud without fields or points must have no data')
        return stamp, None
    dtype = _layout(kind, spec, fields, point_step, bool(msg.is_bigendian))
    if row_step != width * point_step:
        raise CloudError(kind, 'row_step', row_step, 'layout',
                         f'must be width * point_step = {width * point_step}')
    need = height * row_step
    if data.size < need:
        raise CloudError(kind, 'data', f'{data.size} bytes', 'truncated',
                         f'height * row_step needs {need}')
    if data.size > need:
        raise CloudError(kind, 'data', f'{data.size} bytes', 'layout',
                         f'longer than height * row_step = {need}')
    return stamp, np.frombuffer(data, dtype=dtype, count=count)


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _shown(value: Any) -> float:
    """Return a float as the shortest decimal its stored precision gives (float32: -0.01)."""
    return float(str(value))


def _floats(kind: str, points: np.ndarray, image_size: Optional[Sequence[float]]
            ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return validated float32 x, y and score columns."""
    cols = {name: points[name] for name in ('x', 'y', 'score')}
    with np.errstate(over='ignore'):  # float64 beyond float32 range becomes inf: rejected
        out = {name: col.astype(np.float32) for name, col in cols.items()}
    for name, col in out.items():
        bad = ~np.isfinite(col)
        if bad.any():
            i = _first(bad)
            raise CloudError(kind, name, _shown(cols[name][i]), 'not_finite', 'not finite',
                             point=i)
    score = out['score']
    bad = (score < 0) | (score > 1)
    if bad.any():
        i = _first(bad)
        raise CloudError(kind, 'score', _shown(cols['score'][i]), 'score_range',
                         'outside [0, 1]', point=i)
    if image_size is not None:
        for name, size in (('x', float(image_size[0])), ('y', float(image_size[1]))):
            col = out[name]
            bad = (col < -size) | (col > 2 * size)
            if bad.any():
                i = _first(bad)
                raise CloudError(kind, name, _shown(cols[name][i]), 'off_image',
                                 f'outside [{-size:g}, {2 * size:g}] for image size '
                                 f'{tuple(image_size)}', point=i)
    return out['x'], out['y'], score


def _index(kind: str, points: np.ndarray, name: str, limit: int) -> np.ndarray:
    """Return an integer column as int64 after checking it lies in [0, limit)."""
    col = points[name].astype(np.int64)
    bad = (col < 0) | (col >= limit)
    if bad.any():
        i = _first(bad)
        raise CloudError(kind, name, int(col[i]), 'index_range', f'outside [0, {limit})',
                         point=i)
    return col


def skeletons_from_cloud(msg: Any, num_joints: int = 17, max_persons: int = 64,
                         image_size: Optional[Sequence[float]] = None,
                         received: float = 0.0) -> Skeletons:
    """
    Return the persons of a skeleton cloud, rows sorted by person id.

    Joints a person's points do not mention get score 0 and coordinates 0,
    which is how every consumer recognizes a missing joint.  ``image_size``
    is ``(w, h)``; with it, points far outside the image are rejected.
    """
    kind = 'skeletons'
    stamp, points = _decode(kind, msg, _SKELETON_FIELDS)
    if points is None or points.size == 0:
        return Skeletons(stamp=stamp,
                         keypoints=np.zeros((0, num_joints, 2), np.float32),
                         scores=np.zeros((0, num_joints), np.float32),
                         persons=np.zeros((0,), np.int64), received=received)
    x, y, score = _floats(kind, points, image_size)
    joint = _index(kind, points, 'joint', num_joints)
    person_col = points['person'].astype(np.int64)
    persons, rows = np.unique(person_col, return_inverse=True)
    if persons.size > max_persons:
        raise CloudError(kind, 'person', f'{persons.size} persons', 'too_many',
                         f'more than max_persons = {max_persons}')
    slot = rows * num_joints + joint
    order = np.argsort(slot, kind='stable')
    same = slot[order[1:]] == slot[order[:-1]]
    if same.any():
        i = int(order[1:][_first(same)])
        raise CloudError(kind, 'joint', f'person {int(person_col[i])} joint {int(joint[i])}',
                         'duplicate', 'joint appears twice for this person', point=i)
    m = persons.size
    keypoints = np.zeros((m * num_joints, 2), np.float32)
    scores = np.zeros(m * num_joints, np.float32)
    keypoints[slot, 0] = x
    keypoints[slot, 1] = y
    scores[slot] = score
    return Skeletons(stamp=stamp, keypoints=keypoints.reshape(m, num_joints, 2),
                     scores=scores.reshape(m, num_joints), persons=persons,
                     received=received)


def objects_from_cloud(msg: Any, num_classes: int = 7, max_objects: int = 256,
                       image_size: Optional[Sequence[float]] = None,
                       received: float = 0.0) -> Objects:
    """Return the object instances of an object cloud, in message order."""
    kind = 'objects'
    stamp, points = _decode(kind, msg, _OBJECT_FIELDS)
    if points is None or points.size == 0:
        return Objects(stamp=stamp, xy=np.zeros((0, 2), np.float32),
                       scores=np.zeros((0,), np.float32),
                       class_ids=np.zeros((0,), np.int64), received=received)
    if points.size > max_objects:
        raise CloudError(kind, 'width', f'{points.size} objects', 'too_many',
                         f'more than max_objects = {max_objects}')
    x, y, score = _floats(kind, points, image_size)
    class_ids = _index(kind, points, 'class_id', num_classes)
    return Objects(stamp=stamp, xy=np.stack([x, y], axis=1), scores=score,
                   class_ids=class_ids, received=received)


def _cloud(stamp: Union[float, Any], frame_id: str,
           columns: Sequence[Tuple[str, int, np.ndarray]]) -> Any:
    """Return a one-row PointCloud2 with the given (name, datatype code, array) columns."""
    # The ROS message classes load only where a cloud is built: parsing stays ROS-free.
    from sensor_msgs.msg import PointCloud2, PointField
    from std_msgs.msg import Header
    n = len(columns[0][2])
    offsets, offset = [], 0
    for _, code, _ in columns:
        offsets.append(offset)
        offset += _DATATYPES[code].itemsize
    dtype = np.dtype({'names': [c[0] for c in columns],
                      'formats': [_DATATYPES[c[1]].newbyteorder('<') for c in columns],
                      'offsets': offsets, 'itemsize': offset})
    points = np.zeros(n, dtype=dtype)
    for name, _, values in columns:
        points[name] = values
    if not hasattr(stamp, 'sec'):
        stamp = sec_to_stamp(float(stamp))
    msg = PointCloud2()
    msg.header = Header(stamp=stamp, frame_id=frame_id)
    msg.height = 1
    msg.width = n
    msg.fields = [PointField(name=c[0], offset=o, datatype=c[1], count=1)
                  for c, o in zip(columns, offsets)]
    msg.is_bigendian = False
    msg.point_step = offset
    msg.row_step = offset * n
    msg.data = points.tobytes()
    msg.is_dense = True
    return msg


def skeletons_to_cloud(keypoints: ArrayLike, scores: ArrayLike, stamp: Union[float, Any],
                       frame_id: str = 'camera', persons: Optional[ArrayLike] = None,
                       dtype: DTypeLike = np.float32) -> Any:
    """
    Return a skeleton PointCloud2 (for tests, demos and bag writers).

    Every joint given is emitted, score-0 ones included, so a round trip
    through :func:`skeletons_from_cloud` is exact.  ``stamp`` is float seconds
    or a builtin_interfaces/Time; ``persons`` defaults to 0..M-1; ``dtype``
    (float32 or float64) picks FLOAT32 or FLOAT64 for x, y and score.
    person and joint are INT32.
    """
    keypoints = np.asarray(keypoints)
    scores = np.asarray(scores)
    if keypoints.ndim != 3 or keypoints.shape[2] != 2 or scores.shape != keypoints.shape[:2]:
        raise ValueError(f'need keypoints [M, V, 2] and scores [M, V], got '
                         f'{keypoints.shape} and {scores.shape}')
    m, v = scores.shape
    persons = np.arange(m) if persons is None else np.asarray(persons)
    if persons.shape != (m,):
        raise ValueError(f'persons must have shape ({m},), got {persons.shape}')
    code = {np.dtype(np.float32): _FLOAT32, np.dtype(np.float64): _FLOAT64}[np.dtype(dtype)]
    return _cloud(stamp, frame_id, [
        ('x', code, keypoints[..., 0].reshape(-1)),
        ('y', code, keypoints[..., 1].reshape(-1)),
        ('score', code, scores.reshape(-1)),
        ('person', _INT32, np.repeat(persons, v)),
        ('joint', _INT32, np.tile(np.arange(v), m)),
    ])


def objects_to_cloud(xy: ArrayLike, scores: ArrayLike, class_ids: ArrayLike,
                     stamp: Union[float, Any], frame_id: str = 'camera') -> Any:
    """Return an object PointCloud2: FLOAT32 x, y, score and INT32 class_id."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    scores = np.asarray(scores).reshape(-1)
    class_ids = np.asarray(class_ids).reshape(-1)
    if not len(xy) == len(scores) == len(class_ids):
        raise ValueError(f'need equal lengths, got {len(xy)}, {len(scores)}, {len(class_ids)}')
    return _cloud(stamp, frame_id, [
        ('x', _FLOAT32, xy[:, 0]), ('y', _FLOAT32, xy[:, 1]),
        ('score', _FLOAT32, scores), ('class_id', _INT32, class_ids),
    ])
