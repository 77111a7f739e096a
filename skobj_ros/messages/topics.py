"""
Topic names, and the names one camera's topics get under its namespace.

The node, the demo and the bench publisher agree on these; a camera ``''``
is the unnamed camera of a single-camera node (relative names, so a node
namespace or a remap places them).
"""

from dataclasses import dataclass
from typing import Any, Tuple

#: Inputs of the recognizer (PointCloud2, see :mod:`skobj_ros.messages.clouds`).
SKELETONS = 'skeletons'
OBJECTS = 'objects'
#: Outputs per camera (std_msgs/String: the label, and the JSON result).
ACTION = 'action'
ACTION_RESULT = 'action_result'
#: Outputs of several cameras' fusion.
ACTION_FUSED = 'action_fused'
ACTION_RESULT_FUSED = 'action_result_fused'
#: Mask input of mask_centers (sensor_msgs/Image, see :mod:`skobj_ros.messages.images`).
MASKS = 'masks'
MASK_SCORES = 'mask_scores'
DEBUG_IMAGE = 'debug_image'
GROUND_TRUTH = 'ground_truth'
DIAGNOSTICS = '/diagnostics'


def topic(camera: str, name: str) -> str:
    """Return the topic ``name`` of ``camera`` (``<cam>/<name>``; just ``name`` for '')."""
    return f'{camera.rstrip("/")}/{name}' if camera else name


@dataclass(frozen=True)
class CameraTopics:
    """The topics of one camera: what it reads and what it publishes."""

    skeletons: str
    objects: str
    action: str
    action_result: str


def camera_topics(camera: str) -> CameraTopics:
    """Return the :class:`CameraTopics` of the camera namespace ``camera`` ('' = unnamed)."""
    return CameraTopics(*(topic(camera, name)
                          for name in (SKELETONS, OBJECTS, ACTION, ACTION_RESULT)))


def nearest_topics(wanted: Any, available: Any, n: int = 3) -> Any:
    """
    Return up to ``n`` of the ``available`` topic names nearest to any of ``wanted``, best first.

    For the warnings of a node or a recorder that hears nothing: a typo
    (``/skeletonz``), another namespace (``/cell1/skeletons`` beside
    ``/skeletons``) or a missing remap shows as the name the user meant.
    Names ending in the same last segment come first, then the closest by
    ``difflib``'s ratio (at least 0.6); the wanted names themselves are left
    out.
    """
    import difflib
    wanted = [w for w in wanted if w]
    others = [t for t in dict.fromkeys(available) if t not in wanted]

    def base(name: str) -> Any:
        return name.rstrip('/').rsplit('/', 1)[-1]

    def score(name: str) -> Tuple[Any, Any]:
        same_end = any(base(name) == base(w) for w in wanted)
        ratio = max(difflib.SequenceMatcher(None, name, w).ratio() for w in wanted)
        return (same_end, ratio)
    ranked = sorted(((score(t), t) for t in others), key=lambda x: (-x[0][0], -x[0][1], x[1]))
    return [t for (same_end, ratio), t in ranked if same_end or ratio >= 0.6][:n]
