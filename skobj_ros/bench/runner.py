"""
The benchmark's runner: how fast the recognizer runs here, against baselines of this run.

Every speed-up is a ratio to a baseline measured in the same run (eager
inference, the per-point heatmap loop), because the machine's cores are
shared and absolute times move with the load; the load average before and
after is part of the report. Sections: machine (matmul peak, network
GFLOP), inference backends (and their start-up), torch.compile start-up
cold and warm (in fresh processes), encoder, the online node over DDS,
infer-bag throughput, small timings (cloud parsing, synthetic generation,
page faults per window). One table on stdout; ``--json`` adds a last line with
one JSON object (the command: :mod:`skobj_ros.tools.bench`). Progress goes to stderr.
Never part of the test suite.
"""

import json
import os
import subprocess
import sys
import tempfile
import time

from skobj_ros.errors import one_line

#: The issue's goals: (key, description).
GOALS = (
    ('fp32', 'fp32 >= 3x eager, |probs - eager| and |logits - eager| <= 1e-4'),
    ('bf16', 'bf16 >= 10x eager, top-1 agreement with fp32 >= 99%'),
    ('encoder', 'encoder >= 10x per-point reference, equal to 1e-6'),
    ('online', 'backend auto: 0 dropped/rejected, every stride tick served (no busy skip, rate '
               '>= 99 % of 1 / stride: 5 Hz at 0.2 s), p95 latency <= window compute + 50 ms'),
    ('cli_error', 'every cheap start-up mistake (bad bag, backend, model file, --out, a node '
                  "parameter's choice) reported in < 1.5 s"),
    ('mask_centers', 'mask_centers <= 5 ms CPU per 1920x1080 class map (7 classes, '
                     '10 instances), one core'),
    ('fp32_peak', 'fp32 plan >= 65% of the measured fp32 matmul peak (real FLOP)'),
    ('camera_batch', 'three cameras batched >= 1.3x the windows per CPU-second of one at a time'),
    ('online_cameras', 'three cameras at 30 Hz, stride 0.5 s, bundled model: 0 dropped, every '
                       'tick served'),
)

#: Sections ``--skip`` / ``--only`` name, in the order they run.
SECTIONS = ('machine', 'inference', 'profile', 'bundled', 'compile', 'encoder', 'micro', 'cli',
            'images', 'cnn2d', 'peers', 'scaling', 'training', 'online', 'online_cameras',
            'bag')

#: The several-camera online run (issue goal): three cameras at 30 Hz, stride 0.5 s.
ONLINE_CAMERAS = ('top', 'front', 'side')
ONLINE_CAMERAS_STRIDE = 0.5


def _log(text):
    print(text, file=sys.stderr, flush=True)


def _model(path, tmp):
    """
    Return the checkpoint to benchmark: ``path``, else the paper's network with random weights.

    The paper-size network (SlowOnly-R50, 24 channels, 48 x 56 x 56) is the
    one the issue's figures describe; the bundled model, if any, gets its
    own inference rows.
    """
    from skobj_ros.networks.checkpoint import make_random_checkpoint
    if path:
        return str(path), 'given'
    out = os.path.join(tmp, 'random_paper_size.safetensors')
    make_random_checkpoint(out, seed=0)
    return out, 'paper-size PC3D, random weights'


def _ros_environment(tmp):
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    os.environ['ROS_DOMAIN_ID'] = str(120 + os.getpid() % 100)
    os.environ['ROS_LOG_DIR'] = os.path.join(tmp, 'ros_log')


def _section(report, name, fn):
    t0 = time.perf_counter()
    _log(f'[bench] {name} ...')
    try:
        report.update(fn())
    except Exception as exc:  # noqa: BLE001 - one broken section must not hide the others
        report[f'{name}_error'] = one_line(exc)
        _log(f'[bench] {name} failed: {report[f"{name}_error"]}')
    report[f'{name}_section_s'] = round(time.perf_counter() - t0, 1)


def _compile_probes(model_path, tmp, threads):
    out = {}
    cache = os.path.join(tmp, 'inductor_cache')
    for phase in ('cold', 'warm'):
        proc = subprocess.run(
            [sys.executable, '-m', 'skobj_ros.tools.bench_compile_probe', model_path,
             '--cache', cache, '--threads', str(threads)],
            capture_output=True, text=True, timeout=600)
        lines = [line for line in proc.stdout.splitlines() if line.startswith('{')]
        if not lines:
            raise RuntimeError(f'compile probe failed: {proc.stderr.strip()[-300:]}')
        for key, value in json.loads(lines[-1]).items():
            if key.endswith('_startup_s'):
                out[key.replace('_startup_s', f'_startup_{phase}_s')] = value
            elif phase == 'warm':
                out[key] = value
        _log(f'  compile {phase}: ' + ', '.join(
            f'{k} {v:.1f}' for k, v in out.items() if phase in k and isinstance(v, float)))
    return out


def derive(r):
    """Add ratios, GFLOP/s and the goal verdicts to the report ``r`` (in place); return it."""
    def ratio(a, b):
        return r[a] / r[b] if a in r and b in r and r[b] else None
    r['fp32_speedup'] = ratio('eager_ms', 'fp32_ms')
    r['bf16_speedup'] = ratio('eager_ms', 'bf16_ms')
    r['encoder_speedup'] = ratio('encoder_reference_ms', 'encoder_ms')
    r['bundled_fp32_speedup'] = ratio('bundled_eager_ms', 'bundled_fp32_ms')
    r['bundled_bf16_speedup'] = ratio('bundled_eager_ms', 'bundled_bf16_ms')
    fp32_ms = r.get('fp32_ms') or r.get('profile_total_ms')  # the profile alone: its own time
    if r.get('plan_gflop') and fp32_ms and r.get('peak_fp32_gflops'):
        # The work the plan really does (sparse stem: its nonzero work) against the peak.
        r['fp32_peak_fraction'] = r['plan_gflop'] / (fp32_ms / 1e3) / r['peak_fp32_gflops']
    for key in ('eager', 'fp32', 'bf16', 'dense_stem_fp32', 'dense_stem_bf16',
                'channels_last_fp32', 'channels_last_bf16', 'compile_fp32', 'compile_bf16'):
        if f'{key}_ms' in r and 'network_gflop' in r:
            r[f'{key}_gflops'] = r['network_gflop'] / (r[f'{key}_ms'] / 1e3)
            r[f'{key}_speedup'] = ratio('eager_ms', f'{key}_ms')
    goals = {}
    if r.get('fp32_speedup') is not None:
        goals['fp32'] = (r['fp32_speedup'] >= 3.0 and r['fp32_max_abs_diff_probs'] <= 1e-4
                         and r['fp32_max_abs_diff_logits'] <= 1e-4)
    if r.get('bf16_speedup') is not None and 'bf16_top1_agreement' in r:
        goals['bf16'] = r['bf16_speedup'] >= 10.0 and r['bf16_top1_agreement'] >= 0.99
    if r.get('encoder_speedup') is not None:
        goals['encoder'] = r['encoder_speedup'] >= 10.0 and r['encoder_max_abs_diff'] <= 1e-6
    if 'inference_hz' in r:
        goals['online'] = (r['dropped'] == 0 and r['rejected'] == 0 and r['busy_skips'] == 0
                           and r['inference_hz'] >= 0.99 * r['target_hz']
                           and r['latency_p95_ms'] <= r['online_window_ms'] + 50.0)
    if 'mask_centers_cpu_ms' in r:
        goals['mask_centers'] = r['mask_centers_cpu_ms'] <= 5.0
    if r.get('cli_error_ms') is not None:
        goals['cli_error'] = r['cli_error_ms'] < 1500.0
    from skobj_ros.bench import cnn2d, peers, training
    cnn2d.derive(r)
    goals.update(cnn2d.goals(r))
    peers.derive(r)
    goals.update(peers.goals(r))
    goals.update(training.goals(r))
    if r.get('fp32_peak_fraction') is not None:
        goals['fp32_peak'] = r['fp32_peak_fraction'] >= 0.65
    if r.get('camera_batch_gain') is not None:
        goals['camera_batch'] = r['camera_batch_gain'] >= 1.3
    if r.get('online_cameras_ticks_expected') is not None:
        goals['online_cameras'] = (r['online_cameras_dropped'] == 0
                                   and r['online_cameras_rejected'] == 0
                                   and r['online_cameras_ticks_served']
                                   >= r['online_cameras_ticks_expected'])
    r['goals'] = goals
    return r


def _fmt(value, digits=1):
    if value is None:
        return '-'
    if isinstance(value, float):
        return f'{value:.{digits}f}'
    return str(value)


def table(r):
    """Return the report as one plain-text table."""
    rows = [('what', 'value', 'vs baseline', 'note')]

    def add(what, key, unit='', digits=1, base=None, note=''):
        if r.get(key) is None:
            return
        rel = f'{r[base]:.2f}x' if base and r.get(base) is not None else ''
        rows.append((what, f'{_fmt(r[key], digits)} {unit}'.strip(), rel, note))
    add('machine', 'cpu', note=f'{r.get("cpu_flags")}; {r.get("cores")} cores, '
        f'torch {r.get("torch")}, '
        f'{r.get("torch_threads")} threads, {r.get("capability")}, '
        f'native bf16 {r.get("native_bf16")}')
    add('load average (1 min) before / after', 'load_before', '', 2,
        note=f'after: {_fmt(r.get("load_after"), 2)}')
    add('model', 'model_source', note=r.get('window_shape', ''))
    add('network', 'network_gflop', 'GFLOP / window', 2)
    add('peak fp32 matmul', 'peak_fp32_gflops', 'GFLOP/s', 0,
        note=f'floor {_fmt(r.get("fp32_floor_ms"))} ms / window')
    add('peak bf16 matmul', 'peak_bf16_gflops', 'GFLOP/s', 0)
    add('eager (reference)', 'eager_ms', 'ms', 1,
        note=f'{_fmt(r.get("eager_gflops"), 0)} GFLOP/s')
    add('windows: nonzero values', 'window_density', '', 4,
        note=f'{r.get("windows_source", "")}; fp32 runs {r.get("fp32_describe", "")}')
    add('fp32 share of the peak', 'fp32_peak_fraction', '', 3,
        note=f'{_fmt(r.get("plan_gflop"), 2)} GFLOP really done per window (sparse stem: its '
        f'nonzero work) / (fp32 time x peak); furthest below: {r.get("profile_worst")}')
    from skobj_ros.bench.layers import table_rows
    rows += table_rows(r)
    add('fp32 (oneDNN plan)', 'fp32_ms', 'ms', 1, 'fp32_speedup',
        f'{_fmt(r.get("fp32_gflops"), 0)} dense-equivalent GFLOP/s; paired '
        f'{_fmt(r.get("fp32_speedup_paired"), 2)}x; vs eager max |d logits| '
        f'{(r.get("fp32_max_abs_diff_logits") or 0):.1e}, |d probs| '
        f'{(r.get("fp32_max_abs_diff_probs") or 0):.1e}')
    add('bf16 (oneDNN plan)', 'bf16_ms', 'ms', 1, 'bf16_speedup',
        f'{_fmt(r.get("bf16_gflops"), 0)} dense-equivalent GFLOP/s; paired '
        f'{_fmt(r.get("bf16_speedup_paired"), 2)}x; top-1 = fp32 on '
        f'{_fmt(None if r.get("bf16_top1_agreement") is None else 100 * r["bf16_top1_agreement"])}'
        f'% of '
        f'{r.get("agreement_windows")} windows')
    add('fp32, dense stem', 'dense_stem_fp32_ms', 'ms', 1, 'dense_stem_fp32_speedup',
        'dense inputs, or no sparse kernel built')
    add('bf16, dense stem', 'dense_stem_bf16_ms', 'ms', 1, 'dense_stem_bf16_speedup',
        'dense inputs, or no sparse kernel built')
    add('fp32 channels-last eager (fallback)', 'channels_last_fp32_ms', 'ms', 1,
        'channels_last_fp32_speedup')
    add('bf16 channels-last eager (fallback)', 'channels_last_bf16_ms', 'ms', 1,
        'channels_last_bf16_speedup')
    add('fp32 torch.compile (not used)', 'compile_fp32_ms', 'ms', 1, 'compile_fp32_speedup',
        f'start-up cold {_fmt(r.get("compile_fp32_startup_cold_s"))} s, warm '
        f'{_fmt(r.get("compile_fp32_startup_warm_s"))} s')
    add('bf16 torch.compile (not used)', 'compile_bf16_ms', 'ms', 1, 'compile_bf16_speedup',
        f'start-up cold {_fmt(r.get("compile_bf16_startup_cold_s"))} s, warm '
        f'{_fmt(r.get("compile_bf16_startup_warm_s"))} s')
    for key in ('eager', 'fp32', 'bf16', 'auto'):
        add(f'start-up {key}', f'startup_{key}_s', 's', 2,
            note=f'-> {r.get("auto_backend")}/{r.get("auto_engine")}' if key == 'auto' else '')
    add('bundled model: eager', 'bundled_eager_ms', 'ms', 1,
        note=f'{r.get("bundled_model")} ({r.get("bundled_window_shape")})')
    add('bundled model: fp32', 'bundled_fp32_ms', 'ms', 1, 'bundled_fp32_speedup',
        f'max |d probs| {(r.get("bundled_fp32_max_abs_diff_probs") or 0):.1e}')
    add('bundled model: bf16', 'bundled_bf16_ms', 'ms', 1, 'bundled_bf16_speedup',
        f'top-1 = fp32 on {_fmt(100 * (r.get("bundled_bf16_top1_agreement") or float("nan")))}% '
        f'of {r.get("bundled_agreement_windows")} windows')
    add('encoder, per-point reference', 'encoder_reference_ms', 'ms', 1,
        note=f'{r.get("encoder_persons")} persons, {r.get("encoder_objects")} objects, '
        f'{r.get("encoder_points")} points')
    add('encoder (vectorized heatmaps)', 'encoder_ms', 'ms', 2, 'encoder_speedup',
        f'max |diff| {(r.get("encoder_max_abs_diff") or 0):.1e}; whole pipeline '
        f'{_fmt(r.get("encoder_pipeline_ms"), 2)} ms')
    add('encoder, typical synth window', 'encoder_typical_ms', 'ms', 2,
        'encoder_typical_speedup', f'reference {_fmt(r.get("encoder_typical_reference_ms"))} ms')
    add('start-up mistake reported (slowest case)', 'cli_error_ms', 'ms', 0,
        note=f'{r.get("cli_error_worst")}; {_fmt(r.get("cli_error_ratio"), 2)}x a bare '
        f'interpreter start ({_fmt(r.get("cli_error_baseline_ms"), 0)} ms)')
    add('online: node start-up', 'node_startup_s', 's', 2,
        note=f'{r.get("online_backend", "")}; peak RSS {_fmt(r.get("node_max_rss_mb"), 0)} MB')
    add('online: dropped / rejected', 'dropped', '', 0,
        note=f'rejected {r.get("rejected")}; sent {r.get("sent_skeletons")} + '
        f'{r.get("sent_objects")} msgs; skipped {r.get("skipped")}')
    add('online: inference rate', 'inference_hz', 'Hz', 2,
        note=f'target {_fmt(r.get("target_hz"))} Hz, {r.get("windows")} windows, '
        f'{r.get("busy_skips")} ticks skipped busy; int8: {r.get("online_int8")}')
    add('online: latency p50 / p95', 'latency_p95_ms', 'ms (p95)', 1,
        note=f'p50 {_fmt(r.get("latency_p50_ms"))} ms; window compute '
        f'{_fmt(r.get("online_window_ms"))} ms (encode {_fmt(r.get("online_encode_ms"))})')
    _image_rows(add, r)
    add('online, 3 cameras: dropped / rejected', 'online_cameras_dropped', '', 0,
        note=f'rejected {r.get("online_cameras_rejected")} of {r.get("online_cameras_sent")} '
        f'msgs; ticks served {r.get("online_cameras_ticks_served")} of '
        f'{r.get("online_cameras_ticks_expected")} (stride {r.get("online_cameras_stride_sec")} '
        f's); skipped {r.get("online_cameras_skipped")}')
    add('online, 3 cameras: batch time p50', 'online_cameras_batch_ms_p50', 'ms', 1,
        note=f'latency p50 / p95 {_fmt(r.get("online_cameras_latency_p50_ms"))} / '
        f'{_fmt(r.get("online_cameras_latency_p95_ms"))} ms; '
        f'{r.get("online_cameras_backend")}')
    for key in ('auto', 'bf16', 'fp32', 'eager'):
        add(f'infer-bag --backend {key}', f'bag_{key}_windows_per_s', 'windows/s', 1,
            note=(f'labels = eager on {100 * r[f"bag_{key}_label_agreement"]:.1f}%'
                  if r.get(f'bag_{key}_label_agreement') is not None else ''))
    from skobj_ros.bench.scaling import table_rows as scaling_rows
    rows += scaling_rows(r)
    add('camera batch gain (3 cameras)', 'camera_batch_gain', 'x', 2,
        note=f'{r.get("camera_batch_gain_model")} model, windows per CPU-second, batched / '
        'one at a time')
    from skobj_ros.bench import cnn2d, peers, training
    rows += cnn2d.rows(r)
    rows += peers.rows(r)
    rows += training.rows(r)
    for key, text in GOALS + cnn2d.GOALS + peers.GOALS + training.GOALS:
        if key in r.get('goals', {}):
            rows.append((f'GOAL {key}', 'met' if r['goals'][key] else 'MISSED', '', text))
    for key, value in r.items():
        if key.endswith('_error') and isinstance(value, str):
            rows.append((f'ERROR {key[:-6]}', '', '', value))
        elif (key.endswith(('_unavailable', '_skipped')) and isinstance(value, str)
              and not key.startswith('scaling_')):
            rows.append((f'n/a {key.rsplit("_", 1)[0]}', '', '', value))
    widths = [max(len(row[i]) for row in rows) for i in range(3)]
    lines = []
    for i, row in enumerate(rows):
        lines.append('  '.join(c.ljust(w) for c, w in zip(row[:3], widths)) + '  ' + row[3])
        if i == 0:
            lines.append('-' * (sum(widths) + 10))
    return '\n'.join(lines)


def _image_rows(add, r):
    """Add the rows of the image section (bench/images.py) to the table."""
    for key, what in (('mask_centers', 'mask_centers (class map)'),
                      ('mask_centers_instance_map', 'mask_centers (class + instance map)'),
                      ('mask_centers_with_scores', 'mask_centers (class map + scores)'),
                      ('debug_image', 'debug image')):
        scene = '24x48x56x56 window' if key == 'debug_image' else \
            '1920x1080, 7 classes, 10 instances'
        add(f'{what}, CPU', f'{key}_cpu_ms', 'ms', 2,
            note=f'one thread, {scene}; wall median {_fmt(r.get(key + "_ms"), 2)} ms, best '
            f'{_fmt(r.get(key + "_best_ms"), 2)} ms')


def run_bench(model=None, threads=0, quick=False, windows=None, online_seconds=None,
              skip=(), only=()):
    """
    Run the benchmark's sections; return the report (every figure, derived and completed).

    ``skip`` / ``only`` name :data:`SECTIONS`; ``quick`` is fewer windows, a
    15 s online run, no torch.compile and the bag with ``auto`` only.
    Progress goes to stderr; nothing is printed on stdout.
    """
    skip, only = set(skip), set(only)
    unknown = (skip | only) - set(SECTIONS)
    if unknown:
        raise ValueError(f'unknown section(s) {sorted(unknown)}; sections: {SECTIONS}')
    if only:
        skip |= set(SECTIONS) - only
    if quick:
        skip.add('compile')
    windows = windows or (40 if quick else 150)
    online_seconds = online_seconds or (15.0 if quick else 60.0)
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix='skobj_bench_') as tmp:
        _ros_environment(tmp)
        import torch
        from skobj_ros.backends import set_threads
        from skobj_ros.bench import machine
        from skobj_ros.networks.checkpoint import load_checkpoint
        set_threads(threads)
        report = {'load_before': machine.load_average(), 'quick': bool(quick)}
        report.update(machine.describe())
        model_path, source = _model(model, tmp)
        model, meta, checkpoint_id = load_checkpoint(model_path)
        shape = (meta.in_channels, meta.clip_len, *meta.heatmap_size)
        report.update(model_source=source, model_id=checkpoint_id,
                      window_shape='x'.join(str(s) for s in shape))

        def machine_section():
            peak = machine.peak_gflops(torch.float32)
            out = {'peak_fp32_gflops': peak, 'network_gflop': machine.network_gflop(model, shape)}
            out['fp32_floor_ms'] = 1e3 * out['network_gflop'] / peak
            if report['native_bf16']:
                out['peak_bf16_gflops'] = machine.peak_gflops(torch.bfloat16)
            return out
        if 'machine' not in skip or 'profile' not in skip:
            _section(report, 'machine', machine_section)

        def inference_section():
            from skobj_ros.bench.models import bench_backends, encoded_windows
            wins, where = encoded_windows(meta, windows)
            _log(f'  {len(wins)} windows from {where}')
            out = bench_backends(model, meta, wins, eager_runs=3 if quick else 10,
                                 engine_runs=3 if quick else 5, log=_log)
            out['windows_source'] = where
            return out
        if 'inference' not in skip:
            _section(report, 'inference', inference_section)
        if 'profile' not in skip and report.get('peak_fp32_gflops'):
            from skobj_ros.bench.layers import bench_profile
            _section(report, 'profile', lambda: bench_profile(
                model, meta, report['peak_fp32_gflops'], count=3 if quick else 6,
                rounds=2 if quick else 3, log=_log))
        bundled = None if model else _bundled()
        if bundled and 'bundled' not in skip:
            _section(report, 'bundled', lambda: _bundled_section(bundled, windows, quick))
        if 'compile' not in skip:
            _section(report, 'compile', lambda: _compile_probes(model_path, tmp, threads))
        if 'encoder' not in skip:
            _section(report, 'encoder', lambda: _encoder(meta))
        if 'micro' not in skip:
            from skobj_ros.bench.micro import bench_micro
            _section(report, 'micro', bench_micro)
        if 'cli' not in skip:
            from skobj_ros.bench.cli import bench_cli
            _section(report, 'cli', lambda: bench_cli(repeats=1 if quick else 3))
        if 'images' not in skip:
            from skobj_ros.bench.images import bench_images
            _section(report, 'images', bench_images)
        if 'cnn2d' not in skip:
            from skobj_ros.bench.cnn2d import bench_cnn2d
            _section(report, 'cnn2d', lambda: bench_cnn2d(rounds=3 if quick else 7,
                                                          log=_log))
        if 'peers' not in skip:
            from skobj_ros.bench.peers import bench_peers
            _section(report, 'peers', lambda: bench_peers(rounds=5 if quick else 9,
                                                          log=_log))
        if 'scaling' not in skip:
            from skobj_ros.bench.scaling import bench_scaling
            _section(report, 'scaling', lambda: bench_scaling(
                {'paper': model_path, 'bundled': bundled}, quick=quick, log=_log, tmp=tmp))
        if 'training' not in skip:
            from skobj_ros.bench.training import run_fresh as training_fresh
            _section(report, 'training', lambda: training_fresh(quick=quick,
                                                                threads=threads or 2))
        if 'online' not in skip:
            from skobj_ros.bench.online import prepare_int8, run_fresh

            def online_section():
                out = {}
                if not model:  # a user's --model is run with the int8 file it has
                    out.update(prepare_int8(model_path, tmp, log=_log))
                out.update(run_fresh(model_path, seconds=online_seconds,
                                     num_threads=threads))
                return out
            _section(report, 'online', online_section)
        if 'online_cameras' not in skip:
            from skobj_ros.bench.online import run_fresh as run_cameras
            _section(report, 'online_cameras', lambda: run_cameras(
                bundled or model_path, seconds=online_seconds, num_threads=threads,
                cameras=ONLINE_CAMERAS, stride=ONLINE_CAMERAS_STRIDE))
        if 'bag' not in skip:
            from skobj_ros.bench.bag import bench_bag
            kinds = ['auto'] if quick else ['auto', 'fp32', 'eager']
            _section(report, 'bag', lambda: bench_bag(
                model_path, kinds, seconds=10.0 if quick else 20.0,
                num_threads=threads, log=_log))
        if 'peak_fp32_gflops' in report:  # again at the end: the best of two is closer to idle
            report['peak_fp32_gflops'] = max(report['peak_fp32_gflops'],
                                             machine.peak_gflops(torch.float32))
            report['fp32_floor_ms'] = 1e3 * report['network_gflop'] / report['peak_fp32_gflops']
        report['load_after'] = machine.load_average()
        report['total_s'] = round(time.perf_counter() - t_start, 1)
        derive(report)
        from skobj_ros.bench.keys import complete
        complete(report, sorted(skip))
    return report


def _encoder(meta):
    from skobj_ros.bench.encoder import bench_encoder
    from skobj_ros.bench.scene import Scene
    heavy = bench_encoder(meta, Scene(seed=0).clip())
    out = {f'encoder_{k}': v for k, v in heavy.items() if k not in ('encoder_ms', 'speedup')}
    out['encoder_ms'] = heavy['encoder_ms']
    try:
        from skobj_ros.datasets import synth
        clip = synth.generate_dataset(0, 1, seed=1)['annotations'][0]
        typical = bench_encoder(meta, clip)
        out['encoder_typical_ms'] = typical['encoder_ms']
        out['encoder_typical_reference_ms'] = typical['reference_ms']
        out['encoder_typical_speedup'] = typical['speedup']
    except ImportError:
        pass
    return out


def _bundled():
    from skobj_ros.paths import default_model_path
    path = default_model_path()
    return str(path) if path else None


def _bundled_section(path, windows, quick):
    """Time and compare the backends on the bundled (trained) model: what the node runs."""
    from skobj_ros.bench.models import bench_backends, encoded_windows
    from skobj_ros.networks.checkpoint import load_checkpoint
    model, meta, checkpoint_id = load_checkpoint(path)
    wins, _ = encoded_windows(meta, min(windows, 20 if quick else 60), seed=1)
    out = bench_backends(model, meta, wins, eager_runs=3 if quick else 10, fallbacks=False,
                         log=_log)
    keep = ('eager_ms', 'fp32_ms', 'bf16_ms', 'bf16_top1_agreement', 'fp32_max_abs_diff_probs',
            'agreement_windows', 'startup_auto_s')
    result = {f'bundled_{k}': out[k] for k in keep if k in out}
    result['bundled_model'] = checkpoint_id
    result['bundled_window_shape'] = 'x'.join(
        str(s) for s in (meta.in_channels, meta.clip_len, *meta.heatmap_size))
    return result
