"""
``infer-bag`` throughput: the offline path over the synthetic demo bag, per backend.

Uses the package's own ``make_demo_bag`` and ``infer_bag`` (the code behind
``python -m skobj_ros infer-bag``), so the figure is what a user gets; also
reports how often each backend's label equals eager's on the same windows.
"""

import os
import tempfile
import time


def bench_bag(model_path, kinds, seconds=30.0, num_threads=0, log=print):
    """Return windows/s per backend of ``kinds`` and label agreement with eager (if run)."""
    from skobj_ros.bags.bagio import open_bag
    from skobj_ros.bags.demo_bag import make_demo_bag
    from skobj_ros.bags.infer import build_recognizer, infer_bag, resolve_params
    out = {}
    with tempfile.TemporaryDirectory(prefix='skobj_bench_bag_') as tmp:
        path = os.path.join(tmp, 'demo.mcap')
        t0 = time.perf_counter()
        frames, _ = make_demo_bag(path, seconds=seconds)
        out['bag_seconds'] = seconds
        out['bag_frames'] = frames
        log(f'  demo bag: {frames} frames in {time.perf_counter() - t0:.1f} s')
        labels = {}
        for kind in kinds:
            params = resolve_params({'model_path': str(model_path), 'backend': kind,
                                     'num_threads': int(num_threads)})
            recognizer = build_recognizer(params)
            recognizer.warmup()
            with open_bag(path) as bag:
                report = infer_bag(bag, recognizer)
            windows = len(report.results)
            out[f'bag_{kind}_windows'] = windows
            out[f'bag_{kind}_windows_per_s'] = windows / report.seconds if report.seconds else 0
            labels[kind] = [r['label'] for r in report.results]
            log(f'  infer-bag --backend {kind}: {windows} windows, '
                f'{out[f"bag_{kind}_windows_per_s"]:.1f} windows/s')
        if 'eager' in labels:
            for kind, got in labels.items():
                if kind != 'eager' and len(got) == len(labels['eager']) and got:
                    same = sum(a == b for a, b in zip(got, labels['eager']))
                    out[f'bag_{kind}_label_agreement'] = same / len(got)
    return out
