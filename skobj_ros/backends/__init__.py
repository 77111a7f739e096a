"""Inference backends: one interface, ``backend(input) -> probabilities``, eager to peak."""
