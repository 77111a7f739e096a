"""
Bench section ``training``: samples per second of ``train``, by precision and loader workers.

The bundled PC3D's preset (``cpu``: T16 24x24, base 16, batch 16) on a small
synthetic set, timed as ``train --benchmark`` times it (the DataLoader, the
real step).  Keys: ``train_samples_per_s_workers0`` and ``_workers2`` (at the
default precision, ``auto``), ``train_samples_per_s_fp32`` /
``_bf16`` (workers 0), ``train_precision_default`` (what ``auto`` resolved
to here) and ``train_default_vs_best_precision`` (the default's samples/s
over the faster precision's; goal >= 0.9 on every CPU).  bf16 is timed
with few steps where it is emulated (20-35x slower): enough to rank it.
"""

import os
import tempfile
from typing import Callable, Dict, Optional

GOALS = (('train_precision', 'training at the default precision >= 0.9x the best precision'),)


def report_keys() -> tuple:
    """Return every key :func:`bench_training` reports."""
    return ('train_precision_default', 'train_samples_per_s_workers0',
            'train_samples_per_s_workers2', 'train_samples_per_s_fp32',
            'train_samples_per_s_bf16', 'train_default_vs_best_precision',
            'train_encode_ms_per_sample', 'train_step_samples_per_s', 'train_clips')


def bench_training(quick: bool = False, threads: int = 2,
                   log: Callable[[str], None] = print) -> Dict[str, Optional[float]]:
    """Run the section; return its figures."""
    from skobj_ros.backends.cpu import cpu_features
    from skobj_ros.datasets import synth
    from skobj_ros.training.config import TrainConfig
    from skobj_ros.training.device import resolve_device, resolve_precision
    from skobj_ros.training.loop import benchmark
    steps = 4 if quick else 10
    out: Dict[str, Optional[float]] = {}
    with tempfile.TemporaryDirectory(prefix='skobj_bench_train_') as tmp:
        data = os.path.join(tmp, 'train.pkl')
        synth.save_annotations(data, synth.generate_dataset(96, 0, seed=3))
        out['train_clips'] = 96

        def run(precision: str, workers: int, count: int) -> dict:
            result = benchmark(data, TrainConfig(precision=precision), count, threads, 'cpu',
                               workers=workers, quiet=True)
            log(f'  train {precision} workers {workers}: {result["samples_per_s"]:.1f} '
                f'samples/s ({result["precision"]})')
            return result
        default = run('auto', 0, steps)
        out['train_precision_default'] = default['precision']
        out['train_samples_per_s_workers0'] = default['samples_per_s']
        out['train_encode_ms_per_sample'] = default.get('encode_ms_per_sample')
        out['train_step_samples_per_s'] = default['step_samples_per_s']
        out['train_samples_per_s_workers2'] = run('auto', 2, steps)['samples_per_s']
        native = cpu_features()['native_bf16']
        by_precision = {}
        for precision in ('fp32', 'bf16'):
            if precision == resolve_precision(resolve_device('cpu'), 'auto'):
                by_precision[precision] = default['samples_per_s']
            elif not quick or native:
                by_precision[precision] = run(precision, 0, steps if native else 2)[
                    'samples_per_s']
        out['train_samples_per_s_fp32'] = by_precision.get('fp32')
        out['train_samples_per_s_bf16'] = by_precision.get('bf16')
        best = max(by_precision.values())
        out['train_default_vs_best_precision'] = default['samples_per_s'] / best
    return out


#: Seconds the fresh process of :func:`run_fresh` may take before the section is an error.
FRESH_TIMEOUT_S = 1200


def run_fresh(quick: bool = False, threads: int = 2) -> Dict[str, Optional[float]]:
    """Run :func:`bench_training` in a fresh Python process (``tools/bench_training.py``)."""
    import json
    import subprocess
    import sys
    cmd = [sys.executable, '-m', 'skobj_ros.tools.bench_training', '--threads', str(threads)]
    proc = subprocess.run(cmd + (['--quick'] if quick else []), stdout=subprocess.PIPE,
                          stderr=None, text=True, timeout=FRESH_TIMEOUT_S, env=dict(os.environ))
    lines = [line for line in proc.stdout.splitlines() if line.startswith('{')]
    if proc.returncode or not lines:
        raise RuntimeError(f'training run failed (exit {proc.returncode})')
    return json.loads(lines[-1])


def goals(r: dict) -> Dict[str, bool]:
    """Return this section's goal verdicts."""
    if r.get('train_default_vs_best_precision') is None:
        return {}
    return {'train_precision': r['train_default_vs_best_precision'] >= 0.9}


def rows(r: dict) -> list:
    """Return the section's table rows."""
    def fmt(v: Optional[float]) -> str:
        return '-' if v is None else f'{v:.1f}'
    if r.get('train_samples_per_s_workers0') is None:
        return []
    return [
        ('train (cpu preset), workers 0', f'{fmt(r["train_samples_per_s_workers0"])} samples/s',
         '', f'precision auto -> {r.get("train_precision_default")}; step alone '
             f'{fmt(r.get("train_step_samples_per_s"))} samples/s, encode '
             f'{fmt(r.get("train_encode_ms_per_sample"))} ms/sample'),
        ('train (cpu preset), workers 2', f'{fmt(r.get("train_samples_per_s_workers2"))} '
                                          'samples/s', '', 'two DataLoader processes encode'),
        ('train: default / best precision', f'{r["train_default_vs_best_precision"]:.2f}', '',
         f'fp32 {fmt(r.get("train_samples_per_s_fp32"))}, bf16 '
         f'{fmt(r.get("train_samples_per_s_bf16"))} samples/s'),
    ]
