"""
Topic names, and the names one camera's topics get under its namespace.

The node, the demo and the bench publisher agree on these; a camera ``''``
is the unnamed camera of a single-camera node (relative names, so a node
namespace or a remap places them).
"""

from dataclasses import dataclass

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
