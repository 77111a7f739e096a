"""
sensor_msgs/Image <-> numpy: the encodings of masks, score images and debug pictures.

Decoding reads attributes only (rclpy messages and ``rosbags``-decoded ones
both work); ``step`` padding is skipped and big-endian images are
byte-swapped.  An image that cannot be read is rejected whole with an
:class:`~skobj_ros.messages.errors.ImageError` naming the field, the value
and a reason code from :data:`REASONS`.  The mask encodings and what their
pixels mean are described in :mod:`skobj_ros.core.masks`.
"""

from typing import Any, Mapping, Tuple, Union

import cv2
import numpy as np

from skobj_ros.messages.errors import ImageError
from skobj_ros.messages.stamps import sec_to_stamp, stamp_to_sec

#: Stable short codes in :attr:`ImageError.reason`, for counting rejections.
REASONS = (
    'encoding',    # not one of the accepted encodings for this topic
    'size',        # zero (or negative) width or height, or a size the pair disagrees on
    'step',        # step smaller than width x bytes per pixel
    'truncated',   # data shorter than step x height
    'layout',      # data longer than step x height, or not a byte buffer
    'not_finite',  # NaN or inf in a score image
    'score_range',  # a score pixel outside [0, 1]
    'stamp',       # negative sec or nanosec outside [0, 1e9)
)

#: Encodings a topic accepts: encoding -> (numpy dtype code, channels).
Encodings = Mapping[str, Tuple[str, int]]

#: Class-map encodings: encoding -> (numpy dtype, channels).
CLASS_MAP_ENCODINGS = {'mono8': ('u1', 1), '8UC1': ('u1', 1),
                       'mono16': ('u2', 1), '16UC1': ('u2', 1)}
#: Class + instance map encodings.
INSTANCE_MAP_ENCODINGS = {'8UC2': ('u1', 2), '16UC2': ('u2', 2)}
MASK_ENCODINGS = {**CLASS_MAP_ENCODINGS, **INSTANCE_MAP_ENCODINGS}
#: The score image's one encoding: mean of an instance's pixels = its score.
SCORE_ENCODINGS = {'32FC1': ('f4', 1)}
#: Pictures for people (the recognizer's debug image).
PICTURE_ENCODINGS = {'bgr8': ('u1', 3)}


def image_stamp(msg: Any, kind: str = 'masks') -> float:
    """Return an Image's header stamp as float seconds, as an ImageError when unusable."""
    return stamp_to_sec(msg.header.stamp, kind, ImageError)


def decode_image(msg: Any, encodings: Encodings = MASK_ENCODINGS,
                 kind: str = 'masks') -> np.ndarray:
    """
    Return an Image's pixels as a numpy array ``[H, W]`` or ``[H, W, C]`` in native byte order.

    ``step`` may exceed the row (padding is skipped); big-endian 16/32-bit
    images are byte-swapped, not rejected.  The array shares the message's
    buffer when rows are unpadded and the byte order is native.
    """
    encoding = str(msg.encoding)
    if encoding not in encodings:
        raise ImageError(kind, 'encoding', encoding, 'encoding',
                         f'must be one of {", ".join(encodings)}')
    code, channels = encodings[encoding]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        name = 'height' if height <= 0 else 'width'
        raise ImageError(kind, name, height if height <= 0 else width, 'size', 'must be > 0')
    dtype = np.dtype(code).newbyteorder('>' if msg.is_bigendian else '<')
    row = width * channels * dtype.itemsize
    if step < row:
        raise ImageError(kind, 'step', step, 'step',
                         f'smaller than width x bytes per pixel = {row}')
    data = msg.data
    try:
        buf = (np.ascontiguousarray(data).reshape(-1).view(np.uint8)
               if isinstance(data, np.ndarray) else np.frombuffer(data, dtype=np.uint8))
    except (TypeError, ValueError) as exc:
        raise ImageError(kind, 'data', type(data).__name__, 'layout',
                         f'not a byte buffer ({exc})') from None
    need = step * height
    if buf.size < need:
        raise ImageError(kind, 'data', f'{buf.size} bytes', 'truncated',
                         f'step x height needs {need}')
    if buf.size > need:
        raise ImageError(kind, 'data', f'{buf.size} bytes', 'layout',
                         f'longer than step x height = {need}')
    rows = buf.reshape(height, step)
    if step != row:
        rows = np.ascontiguousarray(rows[:, :row])
    pixels = rows.view(dtype).reshape((height, width, channels) if channels > 1
                                      else (height, width))
    if not dtype.isnative:
        pixels = pixels.astype(dtype.newbyteorder('='))
    return pixels


def decode_scores(msg: Any, kind: str = 'mask_scores') -> np.ndarray:
    """Return a ``32FC1`` score image as float32 ``[H, W]``; NaN or values off [0, 1] reject it."""
    scores = decode_image(msg, SCORE_ENCODINGS, kind)
    ok, where = cv2.checkRange(scores, quiet=True, minVal=0.0, maxVal=1.0 + 1e-6)
    if not ok:
        x, y = int(where[0]), int(where[1])
        value = float(scores[y, x])
        reason = 'not_finite' if not np.isfinite(value) else 'score_range'
        raise ImageError(kind, 'data', f'{value!r} at (x={x}, y={y})', reason,
                         'score pixels must be finite and in [0, 1]')
    return scores


def image_msg(pixels: np.ndarray, encoding: str, stamp: Union[float, Any],
              frame_id: str = 'camera') -> Any:
    """
    Return a sensor_msgs/Image of a numpy array (segmenter side, debug pictures, tests).

    ``pixels`` is ``[H, W]`` or ``[H, W, C]`` of the encoding's dtype;
    ``stamp`` float seconds or a builtin_interfaces/Time. Little-endian,
    unpadded rows. sensor_msgs is imported here only, so the decoding side
    stays ROS-free.
    """
    from sensor_msgs.msg import Image  # ROS messages only where one is built
    from std_msgs.msg import Header
    table = {**MASK_ENCODINGS, **SCORE_ENCODINGS, **PICTURE_ENCODINGS}
    if encoding not in table:
        raise ValueError(f'encoding must be one of {", ".join(table)}, got {encoding!r}')
    code, channels = table[encoding]
    pixels = np.ascontiguousarray(pixels, dtype=np.dtype(code).newbyteorder('<'))
    if pixels.shape[2:] != ((channels,) if channels > 1 else ()):
        raise ValueError(f'{encoding} needs {channels} channel(s), got shape {pixels.shape}')
    msg = Image()
    msg.header = Header(stamp=stamp if hasattr(stamp, 'sec') else sec_to_stamp(float(stamp)),
                        frame_id=frame_id)
    msg.height, msg.width = int(pixels.shape[0]), int(pixels.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = False
    msg.step = int(pixels.strides[0])
    msg.data = pixels.tobytes()
    return msg
