"""
One frame of a synthetic stream as the messages a camera pipeline would publish.

The live demo source and the demo bag writer both turn
:func:`skobj_ros.datasets.synth.generate_stream` output into messages
here, so both speak the topic contract (:mod:`skobj_ros.messages.clouds`) the same way.
"""

import numpy as np


def frame_messages(stream, index, stamp, present_only=True):
    """
    Return ``(skeletons, objects, ground_truth)`` messages of frame ``index``.

    ``skeletons`` and ``objects`` are PointCloud2 (objects empty when nothing
    is detected: a detector publishes every frame), ``ground_truth`` a
    ``std_msgs/String`` with the frame's label name.  ``stamp`` is float
    seconds or a builtin_interfaces/Time.  ``present_only`` leaves out
    persons with no joint seen in this frame (keeping their ids), as a pose
    estimator would; with False every person slot is sent.
    """
    from skobj_ros.messages.clouds import objects_to_cloud, skeletons_to_cloud
    from std_msgs.msg import String
    kp, ks = stream['keypoint'][:, index], stream['keypoint_score'][:, index]
    if present_only:
        who = np.flatnonzero(ks.max(axis=1) > 0)
        skeletons = skeletons_to_cloud(kp[who], ks[who], stamp, persons=who)
    else:
        skeletons = skeletons_to_cloud(kp, ks, stamp)
    seen = stream['object_score'][index] > 0
    objects = objects_to_cloud(stream['object_xy'][index][seen],
                               stream['object_score'][index][seen],
                               stream['object_class'][index][seen], stamp)
    label = String(data=stream['classes'][int(stream['label'][index])])
    return skeletons, objects, label
