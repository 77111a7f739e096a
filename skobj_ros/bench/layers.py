"""
Where the fp32 plan's time goes: each layer group timed, its real FLOP and its share of the peak.

The plan (:class:`skobj_ros.backends.onednn.OneDNNBackend`) is run op by op,
exactly as its forward does, with a clock around every call, so each
group's time is what the plan spends there. FLOP counts the work the plan
really does: the sparse stem only its nonzero inputs (each one times the
``KH x KW x O`` kernel), every oneDNN convolution its dense multiply-adds.
Dividing by (time x the measured matmul peak) gives each group's
``peak_fraction``; the whole plan's figure is the bench key
``fp32_peak_fraction`` (see :func:`plan_flop`).
"""

import time

import numpy as np
import torch

#: Layer groups of the profile, in the order the plan runs them.
GROUPS = ('stem', 'stem_pool', 'stage1_1x1', 'stage1_3x3', 'stage2_1x1', 'stage2_3x3',
          'stage2_temporal', 'stage3_1x1', 'stage3_3x3', 'stage3_temporal', 'downsample',
          'mean_pool_fc')


def _kind(spec):
    kt, kh, kw = spec['weight'].shape[2:]
    if kt > 1:
        return 'temporal'
    return '3x3' if kh > 1 or kw > 1 else '1x1'


def _conv_flop(spec, out):
    return 2.0 * out.numel() * spec['weight'][0].numel()


def _stage_of(backend):
    """Return the stage number (1-based) of every block of the plan."""
    stages, index = [], 0
    for blk in backend.plan['blocks']:
        if blk['downsample'] is not None:
            index += 1
        stages.append(index)
    return stages


def profile_window(backend, window, clock=time.perf_counter):
    """
    Run one window through ``backend``'s plan op by op; return {group: [ms, flop]}.

    ``clock`` is wall time by default; ``time.thread_time`` with one torch
    thread gives the CPU time the work itself takes, which other jobs on
    shared cores do not inflate.
    """
    conv = torch.ops.mkldnn._convolution_pointwise
    conv_add_relu = torch.ops.mkldnn._convolution_pointwise_.binary
    from skobj_ros.backends.onednn import max_pool
    out = {g: [0.0, 0.0] for g in GROUPS}
    x = torch.from_numpy(np.ascontiguousarray(window, dtype=np.float32))[None]
    shape = tuple(x.shape[1:])
    backend._ensure(shape)
    chunks, fronts, back = backend._packed[(1,) + shape]
    plan = backend.plan
    stem = plan['stem']
    frames = x.shape[2]

    def timed(group, fn, flop=0.0):
        t0 = clock()
        y = fn()
        out[group][0] += 1e3 * (clock() - t0)
        out[group][1] += flop
        return y

    with torch.inference_mode():
        if backend.sparse is not None and backend.sparse.worth_it(x, 0, frames):
            nnz = backend.sparse.count_nonzero(x, 0, frames)
            o, _, kh, kw = backend.sparse.out_channels, 0, backend.sparse.kh, backend.sparse.kw
            y = timed('stem', lambda: backend.sparse(x, 0, frames,
                                                     out=backend._stem_out[(1,) + shape][0]),
                      2.0 * nnz * kh * kw * o)
            front = fronts[frames][1]
        else:
            xs = x.to(backend.dtype).contiguous(memory_format=torch.channels_last_3d)
            stem_packed = fronts[frames][0] if frames in fronts else None
            if stem_packed is None:  # chunked dense stem: profile the whole window's plan
                backend.chunk_frames = frames
                backend._prepare(shape)
                chunks, fronts, back = backend._packed[(1,) + shape]
                stem_packed = fronts[frames][0]
            y = timed('stem', lambda: conv(xs, *stem_packed, 'relu', [], ''))
            out['stem'][1] += _conv_flop(stem, y)
            y = timed('stem_pool', lambda: max_pool(y, plan['pool']))
            front = fronts[frames][1]
        packed = list(front) + list(back)
        for blk, stage, (c1, c2, c3, ds) in zip(plan['blocks'], _stage_of(backend), packed):
            prefix = f'stage{stage}_'
            identity = y
            if ds is not None:
                identity = timed('downsample', lambda: conv(y, *ds, 'none', [], ''))
                out['downsample'][1] += _conv_flop(blk['downsample'], identity)
            z = timed(prefix + _kind(blk['conv1']), lambda: conv(y, *c1, 'relu', [], ''))
            out[prefix + _kind(blk['conv1'])][1] += _conv_flop(blk['conv1'], z)
            z2 = timed(prefix + _kind(blk['conv2']), lambda: conv(z, *c2, 'relu', [], ''))
            out[prefix + _kind(blk['conv2'])][1] += _conv_flop(blk['conv2'], z2)
            y = timed(prefix + _kind(blk['conv3']), lambda: conv_add_relu(
                identity, z2, *c3, 'add', 1.0, 'relu', [], ''))
            out[prefix + _kind(blk['conv3'])][1] += _conv_flop(blk['conv3'], y)
        timed('mean_pool_fc', lambda: torch.nn.functional.linear(
            y.float().mean(dim=(2, 3, 4)), plan['fc_weight'], plan['fc_bias']),
            2.0 * plan['fc_weight'].numel())
    return out


def plan_flop(backend, window):
    """Return the FLOP the plan really does on ``window`` (sparse stem: its nonzero work)."""
    return sum(flop for _, flop in profile_window(backend, window).values())


def profile(backend, windows, peak_gflops, rounds=3, clock=time.perf_counter, prefix='profile'):
    """
    Return the profile's report keys: per group ``<prefix>_<group>_ms`` / ``_gflop`` / ``_peak``.

    Median over ``rounds`` passes of each window. Also ``<prefix>_total_ms``,
    ``plan_gflop`` (mean real FLOP per window) and ``<prefix>_worst`` (the
    group furthest below the peak among those taking >= 5 % of the time).
    """
    runs = {g: [] for g in GROUPS}
    flop = {g: [] for g in GROUPS}
    profile_window(backend, windows[0])  # warm-up
    for _ in range(rounds):
        for window in windows:
            for group, (ms, fl) in profile_window(backend, window, clock).items():
                runs[group].append(ms)
                flop[group].append(fl)
    out = {}
    total = 0.0
    for group in GROUPS:
        ms = float(np.median(runs[group]))
        gflop = float(np.mean(flop[group])) / 1e9
        total += ms
        out[f'{prefix}_{group}_ms'] = ms
        out[f'{prefix}_{group}_gflop'] = gflop
        out[f'{prefix}_{group}_peak'] = (gflop / (ms / 1e3) / peak_gflops
                                         if ms > 0 and gflop > 0 else None)
    out[f'{prefix}_total_ms'] = total
    out['plan_gflop'] = sum(out[f'{prefix}_{g}_gflop'] for g in GROUPS)
    heavy = [g for g in GROUPS if out[f'{prefix}_{g}_ms'] >= 0.05 * total
             and out[f'{prefix}_{g}_peak'] is not None]
    out[f'{prefix}_worst'] = min(heavy, key=lambda g: out[f'{prefix}_{g}_peak'], default=None)
    return out


def one_thread_cpu_peak(n=1024, repeats=7):
    """Return the fp32 matmul peak of one thread in its own CPU time (GFLOP/s)."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    best = float('inf')
    for _ in range(repeats):
        t0 = time.thread_time()
        a @ b
        best = min(best, time.thread_time() - t0)
    return 2.0 * n ** 3 / max(best, 1e-9) / 1e9


def table_rows(r):
    """Return (what, value, vs, note) rows of the profile for the bench table."""
    rows = []
    for group in GROUPS:
        ms = r.get(f'profile_{group}_ms')
        if ms is None:
            continue
        peak = r.get(f'profile_{group}_peak')
        cpu_ms, cpu_peak = r.get(f'profile_cpu_{group}_ms'), r.get(f'profile_cpu_{group}_peak')
        note = (f'{r.get(f"profile_{group}_gflop") or 0:.2f} GFLOP, '
                + (f'{100 * peak:.0f}% of peak' if peak is not None else 'no FLOP'))
        if cpu_ms is not None:
            note += (f'; 1 thread CPU time {cpu_ms:.2f} ms'
                     + (f', {100 * cpu_peak:.0f}%' if cpu_peak is not None else ''))
        rows.append((f'  profile {group}', f'{ms:.2f} ms', '', note))
    return rows


def bench_profile(model, meta, peak_gflops, count=6, rounds=3, log=print):
    """Build the fp32 oneDNN plan and profile it on ``count`` synthetic test windows."""
    from skobj_ros.backends import make_backend
    from skobj_ros.bench.models import encoded_windows
    shape = (meta.in_channels, meta.clip_len, *meta.heatmap_size)
    backend = make_backend('fp32', model, shape, engine='onednn')
    windows, _ = encoded_windows(meta, count)
    out = profile(backend, windows, peak_gflops, rounds=rounds)
    log(f'  profile: {out["profile_total_ms"]:.1f} ms per window, {out["plan_gflop"]:.2f} GFLOP '
        f'really done; furthest below the peak: {out["profile_worst"]}')
    # The same plan on one thread, timed in that thread's CPU time against the one-thread peak
    # in CPU time: how near the peak the plan's work is, whatever else shares the cores.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        one = make_backend('fp32', model, shape, engine='onednn')
        peak1 = one_thread_cpu_peak()
        cpu = profile(one, windows[:max(1, count // 2)], peak1, rounds=rounds,
                      clock=time.thread_time, prefix='profile_cpu')
    finally:
        torch.set_num_threads(threads)
    cpu.pop('plan_gflop')
    out.update(cpu)
    out['peak_fp32_1thread_cpu_gflops'] = peak1
    out['fp32_peak_fraction_cpu'] = (out['plan_gflop'] / (cpu['profile_cpu_total_ms'] / 1e3)
                                     / peak1)
    log(f'  profile on 1 thread, CPU time: {cpu["profile_cpu_total_ms"]:.1f} ms, '
        f'{100 * out["fp32_peak_fraction_cpu"]:.0f}% of the 1-thread peak ({peak1:.0f} GFLOP/s); '
        f'furthest below: {cpu["profile_cpu_worst"]}')
    return out
