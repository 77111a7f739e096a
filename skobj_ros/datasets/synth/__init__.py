"""
Seeded synthetic 2D assembly clips shaped like IKEA ASM.

IKEA ASM cannot be downloaded in this project, so training, tests and the
live demo run on clips made here: COCO-17 skeletons of a worker (sometimes a
bystander) seen from a top, front or side camera (1920x1080) and the centers
of the seven IKEA ASM furniture-part classes as a real instance segmenter
reports them.  Pure numpy; the same seed gives the same arrays.

How a clip is made
------------------
Each label is an *object script* (what the parts do: a leg lifted from the
floor, a shelf carried and put down, a table flipped) plus a *body program*
(what the worker's hands, torso and head do).  The script runs first and
never looks at the body; the body program reads the script's object path
(hands follow a held part) and a 3D body of the subject's proportions is
solved for the hand targets (lean/squat search, two-bone arm and leg IK, head
turned to the point of attention).  The 3D points are projected by a weak
perspective camera whose azimuth and elevation depend on the view: lifting is
plain in the front and side views and foreshortened from the top, reaching
forward is foreshortened from the front.

The clip's generator is split into independent streams (scene, background,
body, keypoint noise, object noise, extras), which makes the class design
below exact rather than approximate: classes that share a script get
identical object arrays from the same generator state, classes that share a
body program and a class-blind script get identical skeleton arrays.

Classes and why neither modality suffices alone
-----------------------------------------------
``ACTIONS`` uses 15 of IKEA ASM's 33 atomic action names.

* ``SAME_MOTION_GROUPS`` -- identical skeleton distributions, only the class
  of the moved part differs: pick up leg / shelf / table top / side panel;
  lay down leg / shelf; flip table top / flip table (the legs attached to the
  top move with it or lie elsewhere).
* ``SAME_OBJECT_GROUPS`` -- identical object distributions, only the body
  differs: NA (standing by), align leg screw with table thread (small
  precise corrections), spin leg (hand-over-hand turning), tighten leg
  (fast short wrist twists, other hand on the table) all share one static
  leg at a table corner; lay down shelf / attach shelf to table share the
  shelf's path and differ after the release (hands withdraw vs. press).
* ``SAME_PART_GROUP`` -- the leg classes, whose motions all differ.

With perfect information skeleton-only can reach at most 10/15 and
objects-only at most 11/15 mean class accuracy; only both together can
separate every class.

Noise
-----
Bodies vary in size, proportions, speed and handedness (the *subject*), in
position, facing and camera.  Keypoints get pixel jitter, rare outliers,
scores spread below 1 and runs of zero-score joints (score 0 and
coordinates 0, as pose estimators report missing joints).  Objects get
center jitter, missed frames (much more often while held in the hands, with
a shifted center from the partly occluded mask), true-positive scores spread
below 1 and false positives with scores in [0.1, 0.5]: persistent phantom
detections, class confusions between similar boards and one-frame blips.
Several instances of a class are common (four legs, only one of them moved).

Per-frame object fields
-----------------------
``object_xy`` float32 ``[T, K, 2]``
    Detected instance centers in pixels (x, y), 0 for padding.
``object_score`` float32 ``[T, K]``
    Detector confidence; 0 marks padding.
``object_class`` int64 ``[T, K]``
    Index into ``layout.IKEA_OBJECT_CLASSES``; -1 marks padding.

In every frame the detections are sorted by decreasing score and padded at
the end; ``K`` is the largest number of detections in any frame of the clip.

Annotation files
----------------
``generate_dataset`` returns PYSKL's annotation layout: ``{'split': {'train':
[frame_dir, ...], 'test': [...]}, 'annotations': [clip, ...], 'classes':
ACTIONS, 'object_classes': IKEA_OBJECT_CLASSES, 'generator': {...}}``; each
clip is the clip dict of the package plus ``label``, ``frame_dir``,
``original_shape``, ``subject`` and ``view``.  Train and test subjects come
from disjoint seed streams.  The files are pickles because this project
writes them itself; unpickling runs code, so load only files from a trusted
source.

Where: :mod:`.common` (constants, the action table), :mod:`.body` (the
worker), :mod:`.scene` (parts and what they do), :mod:`.detector` (camera
and detector noise), :mod:`.clips` (trimmed clips, data sets),
:mod:`.streams` (continuous streams); the command is :mod:`skobj_ros.tools.synth`.
"""

from skobj_ros.datasets.annotations import load_annotations, save_annotations
from skobj_ros.datasets.synth.body import make_subject
from skobj_ros.datasets.synth.clips import generate_clip, generate_dataset
from skobj_ros.datasets.synth.common import (ACTIONS, ActionSpec, BOTTOM_PANEL, FLOOR_Z, FPS,
                                             FRONT_PANEL, IMG_SHAPE, LEG, LEG_HALF, LEG_INSET,
                                             MAX_SECONDS, MIN_SECONDS, REAR_PANEL,
                                             SAME_MOTION_GROUPS, SAME_OBJECT_GROUPS,
                                             SAME_PART_GROUP, SHELF, SIDE_PANEL, TABLE_TOP,
                                             TABLE_Z, TOP_HALF, VERSION, VIEWS)
from skobj_ros.datasets.synth.streams import generate_stream

__all__ = ['ACTIONS', 'ActionSpec', 'BOTTOM_PANEL', 'FLOOR_Z', 'FPS', 'FRONT_PANEL',
           'generate_clip', 'generate_dataset', 'generate_stream', 'IMG_SHAPE', 'LEG', 'LEG_HALF',
           'LEG_INSET', 'load_annotations', 'make_subject', 'MAX_SECONDS', 'MIN_SECONDS',
           'REAR_PANEL', 'SAME_MOTION_GROUPS', 'SAME_OBJECT_GROUPS', 'SAME_PART_GROUP',
           'save_annotations', 'SHELF', 'SIDE_PANEL', 'TABLE_TOP', 'TABLE_Z',
           'TOP_HALF', 'VERSION', 'VIEWS']
