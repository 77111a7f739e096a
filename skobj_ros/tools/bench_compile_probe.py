"""
One ``torch.compile`` start-up, measured in a fresh process; prints one JSON line.

A fresh process is the only honest start: in-process, dynamo's and
inductor's in-memory caches make a second compile look warm. The parent
runs this twice on one cache directory, first empty (cold), then filled
(warm, what a node restart sees).
"""

import argparse
import json
import os
import sys
import time

from skobj_ros.errors import one_line


def main(argv=None):
    """Compile fp32 (and bf16 where native) for the model's window; print start-up and speed."""
    parser = argparse.ArgumentParser(prog='python -m skobj_ros.tools.bench_compile_probe')
    parser.add_argument('model')
    parser.add_argument('--cache', required=True, help='TORCHINDUCTOR_CACHE_DIR to use')
    parser.add_argument('--threads', type=int, default=0)
    parser.add_argument('--runs', type=int, default=5)
    args = parser.parse_args(argv)
    os.environ['TORCHINDUCTOR_CACHE_DIR'] = args.cache
    import numpy as np
    from skobj_ros.backends import cpu_features, make_backend, set_threads
    from skobj_ros.networks.checkpoint import load_checkpoint
    set_threads(args.threads)
    model, meta, _ = load_checkpoint(args.model)
    shape = (meta.in_channels, meta.clip_len, *meta.heatmap_size)
    window = np.random.default_rng(0).random(shape, dtype=np.float32) ** 8
    reference = make_backend('eager', model).logits(window)
    out = {}
    kinds = ['fp32'] + (['bf16'] if cpu_features()['native_bf16'] else [])
    for kind in kinds:
        try:
            t0 = time.perf_counter()
            backend = make_backend(kind, model, shape, engine='compile')
            out[f'compile_{kind}_startup_s'] = time.perf_counter() - t0
            times = []
            for _ in range(args.runs):
                t0 = time.perf_counter()
                logits = backend.logits(window)
                times.append(time.perf_counter() - t0)
            out[f'compile_{kind}_ms'] = 1e3 * float(np.median(times))
            out[f'compile_{kind}_max_abs_diff_logits'] = float(np.abs(logits - reference).max())
        except Exception as exc:  # noqa: BLE001 - reported, the benchmark goes on
            out[f'compile_{kind}_error'] = one_line(exc)
    print(json.dumps(out))
    return 0


if __name__ == '__main__':
    sys.exit(main())
