"""
Names and index conventions shared by every part of the package.

Keeping them in one module means the encoder, the synthetic generator, the
checkpoints and the nodes cannot disagree about which channel is the left
wrist or which class id is a table leg.
"""

#: COCO-17 keypoint names, in the order of the ``joint`` field of a skeleton cloud.
COCO17_JOINTS = (
    'nose', 'left_eye', 'right_eye', 'left_ear', 'right_ear',
    'left_shoulder', 'right_shoulder', 'left_elbow', 'right_elbow',
    'left_wrist', 'right_wrist', 'left_hip', 'right_hip',
    'left_knee', 'right_knee', 'left_ankle', 'right_ankle',
)
NUM_JOINTS = len(COCO17_JOINTS)

#: Left joints and their right counterparts; a horizontal flip swaps them.
COCO17_LEFT = (1, 3, 5, 7, 9, 11, 13, 15)
COCO17_RIGHT = (2, 4, 6, 8, 10, 12, 14, 16)

#: The two hand joints used by the "most relevant object" heuristic.
LEFT_WRIST = 9
RIGHT_WRIST = 10

#: IKEA ASM's seven furniture-part classes, in ``class_id`` order.
IKEA_OBJECT_CLASSES = (
    'table_top', 'leg', 'shelf', 'side_panel',
    'front_panel', 'bottom_panel', 'rear_panel',
)

#: Object selection modes of the paper: every instance, or one per class.
OBJECT_MODES = ('all', 'most_relevant')

#: Which input streams become heatmap channels.
MODALITIES = ('skeleton', 'objects', 'both')


def num_channels(modality, num_joints=NUM_JOINTS,
                 num_object_classes=len(IKEA_OBJECT_CLASSES)):
    """Return the number of heatmap channels a modality produces."""
    if modality not in MODALITIES:
        raise ValueError(f'modality must be one of {MODALITIES}, got {modality!r}')
    joints = num_joints if modality in ('skeleton', 'both') else 0
    objects = num_object_classes if modality in ('objects', 'both') else 0
    return joints + objects


#: COCO-17 limbs (joint index pairs) drawn between keypoints (render, debug pictures).
COCO17_LIMBS = (
    (15, 13), (13, 11), (16, 14), (14, 12), (11, 12), (5, 11), (6, 12), (5, 6),
    (5, 7), (6, 8), (7, 9), (8, 10), (1, 2), (0, 1), (0, 2), (1, 3), (2, 4), (3, 5), (4, 6),
)

#: Side of each of :data:`COCO17_LIMBS` as MMPose's COCO palette colours it: the arms and
#: legs ``left`` / ``right``, the head and torso links ``middle``.
COCO17_LIMB_SIDES = (
    'left', 'left', 'right', 'right', 'middle', 'middle', 'middle', 'middle',
    'left', 'right', 'left', 'right', 'middle', 'middle', 'middle', 'middle', 'middle',
    'middle', 'middle',
)

#: Colours of the seven object classes in pictures (RGB, ``IKEA_OBJECT_CLASSES`` order;
#: OpenCV draws BGR: reverse each triple). The paper's figure uses dark purples that vanish
#: on a dark canvas; these keep its yellow and cyan, lighten its purple, blue and red, and
#: differ from the limb colours. Each has a WCAG contrast of at least 4.5 against the render
#: canvas and a CIELAB distance of at least 35 from every other.
OBJECT_CLASS_COLORS_RGB = (
    (205, 170, 255),  # table_top: lilac
    (40, 140, 255),   # leg: azure
    (255, 90, 230),   # shelf: magenta
    (255, 231, 6),    # side_panel: yellow
    (170, 255, 150),  # front_panel: pale green
    (64, 221, 251),   # bottom_panel: cyan
    (255, 60, 60),    # rear_panel: red
)
