"""
A message that breaks the topic contract: one error shape for clouds and images.

A node drops such a message whole, counts it by ``reason`` and warns with
the text, which names the field and the value so that the producer's author
can act on it.
"""

from typing import Any, Optional


class MessageError(ValueError):
    """
    A message that breaks the topic contract; it must be dropped whole.

    ``kind`` is the stream (``'skeletons'``, ``'masks'``, ...), ``field`` the
    message field or point field at fault, ``value`` the offending value,
    ``reason`` a short stable code from the codec's ``REASONS`` (for
    counting rejections by cause), ``detail`` what is wrong with the value
    and ``point`` the point index where one applies.
    """

    def __init__(self, kind: str, field: str, value: Any, reason: str, detail: str,
                 point: Optional[int] = None) -> None:
        self.kind = kind
        self.field = field
        self.value = value
        self.reason = reason
        self.detail = detail
        self.point = point
        where = '' if point is None else f' at point {point}'
        shown = value if isinstance(value, str) else repr(value)
        super().__init__(f'{kind}: field {field!r} = {shown}{where}: {detail}')


class CloudError(MessageError):
    """A PointCloud2 (skeletons, objects) that breaks the topic contract."""


class ImageError(MessageError):
    """An Image (masks, score image) that cannot be used."""
