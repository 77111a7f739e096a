"""Data sets: the synthetic assembly generator and the annotation pickle format."""
