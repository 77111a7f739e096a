"""
Build the encoder a checkpoint needs from its metadata, in one place.

The node, offline bag inference, evaluation, training and the bench all
encode through :func:`pipeline_for`, so a model always sees the input it
was trained on.  This is also the single dispatch point on the model type:
``pc3d`` gets PoseConv3D's heatmap volumes
(:func:`~skobj_ros.encoding.pipeline.build_pipeline`), ``cnn2d`` VA-CNN's
skeleton image (:func:`~skobj_ros.encoding.skeleton_image.build_skeleton_image_pipeline`).
"""

from skobj_ros.encoding.pipeline import build_pipeline
from skobj_ros.encoding.skeleton_image import build_skeleton_image_pipeline


def pipeline_for(meta, object_mode=None, object_score_threshold=None, train=False, rng=None):
    """
    Return the encoder (a callable over clip dicts) for a checkpoint's ``meta``.

    ``object_mode`` and ``object_score_threshold`` override the checkpoint's
    values when not None (the node's runtime parameters); ``train=True``
    builds the augmenting training encoder drawing from ``rng``.
    """
    model_type = getattr(meta, 'model_type', 'pc3d')
    threshold = (meta.object_score_threshold if object_score_threshold is None
                 else object_score_threshold)
    if model_type == 'cnn2d':  # VA-CNN's skeleton image (one object per class)
        return build_skeleton_image_pipeline(
            meta.c_min, meta.c_max, tuple(meta.input_size), modality=meta.modality,
            object_mode=object_mode or meta.object_mode, object_score_threshold=threshold,
            train=train, rng=rng, num_joints=len(meta.joint_names),
            num_object_classes=len(meta.object_classes))
    if model_type != 'pc3d':  # dispatch point: one branch per model family
        raise ValueError(f'no encoder for model_type {model_type!r}')
    return build_pipeline(
        clip_len=meta.clip_len,
        heatmap_size=tuple(meta.heatmap_size),
        modality=meta.modality,
        object_mode=object_mode or meta.object_mode,
        object_score_threshold=(meta.object_score_threshold if object_score_threshold is None
                                else object_score_threshold),
        sigma=meta.sigma,
        train=train,
        rng=rng,
        num_joints=len(meta.joint_names),
        num_object_classes=len(meta.object_classes),
    )
