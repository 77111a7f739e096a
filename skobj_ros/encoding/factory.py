"""
Build the encoder a checkpoint needs from its metadata, in one place.

The node, offline bag inference, evaluation, training and the bench all
encode through :func:`pipeline_for`, so a model always sees the input it
was trained on.  Which encoder a checkpoint gets is its model family's
(:mod:`skobj_ros.families`): ``pc3d`` PoseConv3D's heatmap volumes
(:func:`~skobj_ros.encoding.pipeline.build_pipeline`), ``cnn2d`` VA-CNN's
skeleton image (:func:`~skobj_ros.encoding.skeleton_image.build_skeleton_image_pipeline`).
Every encoder starts by dropping the joints below the keypoint score floor
(:class:`~skobj_ros.encoding.pipeline.DropWeakJoints`); clips that still hold
every person (training, ``evaluate``) are narrowed to the checkpoint's
persons next (:class:`~skobj_ros.core.persons.SelectPersons`), and training
draws the camera-pipeline shifts first
(:class:`~skobj_ros.encoding.shifts.RandomShifts`).
"""

from typing import Any, List, Optional

from skobj_ros.encoding.pipeline import Compose
from skobj_ros.encoding.selection import DropWeakJoints


def pipeline_for(meta: Any, object_mode: Optional[str] = None,
                 object_score_threshold: Optional[float] = None, train: bool = False,
                 rng: Any = None, keypoint_score_threshold: Optional[float] = None,
                 person_selection: Optional[str] = None, augment: float = 0.0) -> Any:
    """
    Return the encoder (a callable over clip dicts) for a checkpoint's ``meta``.

    ``object_mode``, ``object_score_threshold`` and ``keypoint_score_threshold``
    override the checkpoint's values when not None (the node's runtime
    parameters); ``train=True`` builds the augmenting training encoder
    drawing from ``rng``. ``person_selection`` (``worker``, ``all``,
    ``active``) selects the persons of clips that hold everyone (None: the
    clip is already selected, as the node's windows are); ``augment`` > 0
    (training only) applies each shift of :mod:`~skobj_ros.encoding.shifts`
    with that probability before anything else.
    """
    from skobj_ros import families  # here: importing the encoders must not load torch
    try:
        family = families.of_meta(meta)
    except ValueError:
        raise ValueError(f'no encoder for model_type {meta.model_type!r}') from None
    threshold = (meta.object_score_threshold if object_score_threshold is None
                 else object_score_threshold)
    floor = (getattr(meta, 'keypoint_score_threshold', 0.0) or 0.0
             if keypoint_score_threshold is None else keypoint_score_threshold)
    steps: List[Any] = []
    if augment:
        if not train:
            raise ValueError('augment is a training transform (train=True)')
        from skobj_ros.encoding.shifts import RandomShifts
        steps.append(RandomShifts(augment, rng=rng))
    steps.append(DropWeakJoints(floor))
    if person_selection is not None:
        from skobj_ros.core.persons import SelectPersons
        steps.append(SelectPersons(person_selection, floor, threshold))
    encoder = family.encoder(meta, object_mode or meta.object_mode, threshold, train, rng)
    steps += encoder.transforms if isinstance(encoder, Compose) else [encoder]
    return Compose(steps)
