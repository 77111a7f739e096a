"""
Every key of the bench's JSON report, defined once: the same keys on every CPU and every run.

A consumer (a dashboard, a comparison of two machines) must not have to
guess whether a missing key means "not measured" or "not possible here".
:func:`complete` therefore gives every key of :data:`SECTION_KEYS` a value:
what the run measured, else ``None``; a key that is ``None`` because a
backend cannot run here or a section was skipped has a reason key beside
it (``bf16_unavailable: "no native bf16 (AVX2)"``, ``online_skipped``),
itself ``None`` when there is nothing to explain.

Other sections add their keys here, in their own entry of
:data:`SECTION_KEYS`, so the list stays the only place that names them.
"""

_BACKENDS = ('eager', 'fp32', 'bf16', 'dense_stem_fp32', 'dense_stem_bf16',
             'channels_last_fp32', 'channels_last_bf16', 'compile_fp32', 'compile_bf16')
_ENGINE_BACKENDS = ('fp32', 'bf16', 'dense_stem_fp32', 'dense_stem_bf16',
                    'channels_last_fp32', 'channels_last_bf16')
_BAG_KINDS = ('auto', 'bf16', 'fp32', 'eager')


def _profile_keys():
    from skobj_ros.bench.layers import GROUPS
    keys = ['plan_gflop', 'fp32_peak_fraction', 'fp32_peak_fraction_cpu',
            'peak_fp32_1thread_cpu_gflops']
    for prefix in ('profile', 'profile_cpu'):
        keys += [f'{prefix}_total_ms', f'{prefix}_worst']
        for group in GROUPS:
            keys += [f'{prefix}_{group}_ms', f'{prefix}_{group}_gflop', f'{prefix}_{group}_peak']
    return tuple(keys)


def _peers_keys():
    from skobj_ros.bench.peers import report_keys
    return report_keys()


def _training_keys():
    from skobj_ros.bench.training import report_keys
    return report_keys()


def _scaling_keys():
    from skobj_ros.bench.scaling import report_keys
    return report_keys()


#: Section -> the keys it reports (the ``<section>_section_s`` / ``_error`` / ``_skipped``
#: keys every section has are added by :func:`all_keys`).
SECTION_KEYS = {
    'run': ('quick', 'load_before', 'load_after', 'total_s', 'model_source', 'model_id',
            'window_shape', 'goals'),
    'machine': ('cpu', 'cpu_flags', 'cores', 'torch', 'torch_threads', 'capability', 'amx_bf16',
                'avx512_bf16', 'native_bf16', 'peak_fp32_gflops', 'peak_bf16_gflops',
                'network_gflop', 'fp32_floor_ms'),
    'inference': tuple(
        [f'{b}_ms' for b in _BACKENDS] + [f'{b}_gflops' for b in _BACKENDS]
        + [f'{b}_speedup' for b in _BACKENDS if b != 'eager']
        + [f'{b}_speedup_paired' for b in _ENGINE_BACKENDS]
        + [f'{b}_max_abs_diff_{w}' for b in _ENGINE_BACKENDS for w in ('logits', 'probs')]
        + [f'startup_{b}_s' for b in ('eager', 'auto') + _ENGINE_BACKENDS]
        + ['fp32_describe', 'window_density', 'auto_backend', 'auto_engine', 'windows_source',
           'bf16_top1_agreement', 'bf16_top1_disagreements', 'fp32_stem_windows',
           'bf16_stem_windows', 'agreement_windows', 'eager_windows', 'bf16_unavailable']),
    'profile': _profile_keys,
    'bundled': ('bundled_model', 'bundled_window_shape', 'bundled_eager_ms', 'bundled_fp32_ms',
                'bundled_bf16_ms', 'bundled_fp32_speedup', 'bundled_bf16_speedup',
                'bundled_bf16_top1_agreement', 'bundled_fp32_max_abs_diff_probs',
                'bundled_agreement_windows', 'bundled_startup_auto_s'),
    'compile': tuple(f'compile_{k}_{what}' for k in ('fp32', 'bf16')
                     for what in ('startup_cold_s', 'startup_warm_s', 'max_abs_diff_logits')),
    'encoder': ('encoder_reference_ms', 'encoder_ms', 'encoder_speedup', 'encoder_pipeline_ms',
                'encoder_max_abs_diff', 'encoder_points', 'encoder_persons', 'encoder_objects',
                'encoder_typical_ms', 'encoder_typical_reference_ms', 'encoder_typical_speedup'),
    'cli': ('cli_error_ms', 'cli_error_worst', 'cli_error_baseline_ms', 'cli_error_ratio'),
    'micro': ('cloud_parse_us', 'synth_clips_per_s', 'page_faults_default',
              'page_faults_retained'),
    'images': tuple(f'{k}_{w}' for k in ('mask_centers', 'mask_centers_instance_map',
                                         'mask_centers_with_scores', 'debug_image')
                    for w in ('ms', 'best_ms', 'cpu_ms')) + ('image_threads',),
    'cnn2d': tuple(f'cnn2d_{k}' for k in (
        'window_frames', 'input_shape', 'parameters', 'channels_last_fp32_reason', 'bf16_reason',
        'fp32_describe', 'pc3d_backend', 'encoder_ms', 'pc3d_encoder_ms', 'pc3d_classify_ms',
        'window_backend', 'window_ms', 'pc3d_window_ms', 'fp32_speedup', 'window_fraction',
        'gflop', 'fp32_floor_ms', 'fp32_gflops', 'eager_gflops', 'fp32_peak_fraction',
        'fp32_speedup_ceiling'))
    + tuple(f'cnn2d_{b}_{w}' for b in ('eager', 'fp32', 'channels_last_fp32', 'bf16')
            for w in ('ms', 'max_abs_diff_probs')),
    'online': ('online_backend', 'sent_skeletons', 'sent_objects', 'received_skeletons',
               'received_objects', 'dropped', 'rejected', 'skipped', 'windows', 'inference_hz',
               'target_hz', 'latency_p50_ms', 'latency_p95_ms', 'latency_max_ms',
               'online_window_ms', 'online_inference_ms', 'online_encode_ms', 'node_startup_s',
               'publisher_max_late_ms', 'node_max_rss_mb', 'busy_skips', 'online_int8',
               'online_int8_agreement'),
    'online_cameras': tuple(f'online_cameras_{k}' for k in (
        'count', 'backend', 'stride_sec', 'sent', 'dropped', 'rejected', 'skipped',
        'ticks_expected', 'ticks_served', 'windows_per_camera', 'batch_ms_p50',
        'latency_p50_ms', 'latency_p95_ms', 'node_max_rss_mb')),
    'bag': tuple(['bag_seconds', 'bag_frames']
                 + [f'bag_{k}_{w}' for k in _BAG_KINDS
                    for w in ('windows', 'windows_per_s', 'label_agreement')]),
    'scaling': _scaling_keys,
    'training': _training_keys,
    'peers': _peers_keys,
}

#: Keys that say why a family of keys is None, and which keys each one explains.
REASONS = {'bf16_unavailable': 'bf16'}


def all_keys():
    """Return every key of the report, in a stable order."""
    keys = []
    for section, entry in SECTION_KEYS.items():
        keys += list(entry() if callable(entry) else entry)
        if section != 'run':
            keys += [f'{section}_section_s', f'{section}_error', f'{section}_skipped']
    return tuple(dict.fromkeys(keys))


def bf16_reason(report):
    """Return why bf16 cannot run here (the ``bf16_unavailable`` value), or None if it can."""
    if report.get('native_bf16'):
        return None
    return f'no native bf16 ({report.get("capability") or "unknown ISA"})'


def complete(report, skipped=()):
    """
    Give every key of :func:`all_keys` a value in ``report`` (in place); return it.

    ``skipped`` names the sections this run left out; each gets its
    ``<section>_skipped`` reason. Unknown keys (another section's) are kept.
    """
    if report.get('bf16_unavailable') is None:
        report['bf16_unavailable'] = bf16_reason(report)
    for section in skipped:
        report[f'{section}_skipped'] = 'skipped by --skip / --quick'
    for key in all_keys():
        report.setdefault(key, None)
    return report
