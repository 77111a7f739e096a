"""
Inference backends: one interface, ``backend(imgs [C,T,H,W]) -> probabilities``.

The node's ``backend`` parameter and ``infer-bag --backend`` take the same
names. ``eager`` is the reference every other backend is checked against.
"""

import numpy as np
import torch

BACKENDS = ('auto', 'eager')


class EagerBackend:
    """Plain PyTorch fp32 forward, the numerical reference."""

    name = 'eager'

    def __init__(self, model):
        self.model = model.eval()

    @torch.inference_mode()
    def __call__(self, imgs):
        """Classify one encoded window; return softmax probabilities as float64 numpy."""
        x = torch.from_numpy(np.ascontiguousarray(imgs, dtype=np.float32))[None]
        logits = self.model(x)[0].double()
        return torch.softmax(logits, dim=0).numpy()


def make_backend(kind, model):
    """Return the backend called ``kind``; ``auto`` picks the fastest that works here."""
    if kind not in BACKENDS:
        raise ValueError(f'backend={kind!r}: must be one of {BACKENDS}')
    return EagerBackend(model)


def set_threads(num_threads):
    """Set torch's intra-op threads; 0 keeps torch's default (one per core)."""
    if num_threads > 0:
        torch.set_num_threads(int(num_threads))
