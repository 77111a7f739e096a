"""The classifiers (one file per network family) and the checkpoint format that carries them."""
