"""
Build the encoder a checkpoint needs from its metadata, in one place.

The node, offline bag inference, evaluation, training and the bench all
encode through :func:`pipeline_for`, so a model always sees the input it
was trained on.  Which encoder a checkpoint gets is its model family's
(:mod:`skobj_ros.families`): ``pc3d`` PoseConv3D's heatmap volumes
(:func:`~skobj_ros.encoding.pipeline.build_pipeline`), ``cnn2d`` VA-CNN's
skeleton image (:func:`~skobj_ros.encoding.skeleton_image.build_skeleton_image_pipeline`).
"""

from skobj_ros import families


def pipeline_for(meta, object_mode=None, object_score_threshold=None, train=False, rng=None):
    """
    Return the encoder (a callable over clip dicts) for a checkpoint's ``meta``.

    ``object_mode`` and ``object_score_threshold`` override the checkpoint's
    values when not None (the node's runtime parameters); ``train=True``
    builds the augmenting training encoder drawing from ``rng``.
    """
    try:
        family = families.of_meta(meta)
    except ValueError:
        raise ValueError(f'no encoder for model_type {meta.model_type!r}') from None
    threshold = (meta.object_score_threshold if object_score_threshold is None
                 else object_score_threshold)
    return family.encoder(meta, object_mode or meta.object_mode, threshold, train, rng)
