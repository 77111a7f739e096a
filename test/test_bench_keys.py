"""The bench report has every key on every CPU: missing figures are None with a reason key."""

import json

from skobj_ros.bench import runner as bench
from skobj_ros.bench.keys import all_keys, complete
from skobj_ros.bench.scaling import report_keys


def avx2_report():
    return {'cpu': 'AMD EPYC', 'capability': 'AVX2', 'native_bf16': False, 'eager_ms': 900.0,
            'fp32_ms': 300.0, 'fp32_max_abs_diff_probs': 1e-8, 'fp32_max_abs_diff_logits': 1e-7,
            'network_gflop': 34.6, 'plan_gflop': 23.3, 'peak_fp32_gflops': 120.0}


def amx_report():
    r = dict(avx2_report(), capability='AVX512', native_bf16=True, bf16_ms=60.0,
             bf16_top1_agreement=1.0)
    return r


def test_every_cpu_gets_the_same_keys():
    avx2 = complete(bench.derive(avx2_report()), skipped=['online', 'bag'])
    amx = complete(bench.derive(amx_report()))
    assert set(avx2) == set(amx) >= set(all_keys())
    assert avx2['bf16_ms'] is None and avx2['bf16_speedup'] is None
    assert avx2['bf16_unavailable'] == 'no native bf16 (AVX2)'
    assert amx['bf16_unavailable'] is None and amx['bf16_ms'] == 60.0
    assert avx2['online_skipped'] and amx['online_skipped'] is None
    assert avx2['dropped'] is None
    json.dumps(avx2)


def test_peak_fraction_counts_the_work_the_plan_really_does():
    r = bench.derive(avx2_report())
    assert r['fp32_peak_fraction'] == 23.3 / 0.3 / 120.0
    assert r['goals']['fp32_peak'] is False
    assert 'fp32_peak_fraction' in all_keys() and 'profile_stem_ms' in all_keys()


def test_scaling_keys_are_listed_once():
    keys = report_keys()
    assert len(keys) == len(set(keys))
    assert 'camera_batch_gain' in keys and 'scaling_paper_cameras3_batched_wpcs' in keys
    assert 'scaling_cnn2d_unavailable' in keys and 'scaling_bundled_objects70_ms' in keys


def test_the_table_renders_a_report_full_of_none():
    text = bench.table(complete(bench.derive(avx2_report()), skipped=['scaling']))
    assert 'no native bf16 (AVX2)' in text and 'fp32 share of the peak' in text


def test_the_table_renders_counters_that_share_a_reason_suffix():
    r = complete(bench.derive(dict(avx2_report(), online_cameras_skipped={'busy': 3})))
    assert 'no native bf16' in bench.table(r)  # and no TypeError on the dict


def test_cnn2d_share_of_the_peak_and_the_speed_up_the_peak_allows():
    r = bench.derive(dict(avx2_report(), cnn2d_gflop=8.2, cnn2d_eager_ms=80.0,
                          cnn2d_fp32_ms=50.0, cnn2d_fp32_max_abs_diff_probs=1e-8,
                          cnn2d_fp32_speedup=1.6))
    assert abs(r['cnn2d_fp32_peak_fraction'] - 8.2 / 0.05 / 120.0) < 1e-12
    # at the peak the fp32 plan could be at most eager / floor faster than eager
    assert abs(r['cnn2d_fp32_speedup_ceiling'] - 80.0 / (1e3 * 8.2 / 120.0)) < 1e-12
    assert r['goals']['cnn2d_fp32'] is False
    assert {'cnn2d_fp32_peak_fraction', 'cnn2d_fp32_speedup_ceiling'} <= set(all_keys())
    assert 'share of the fp32 matmul peak' in bench.table(complete(r))


def test_scaling_repeats_follow_the_time_budget():
    from skobj_ros.bench.scaling import repeats_for
    assert repeats_for(0.010, 21, 20.0) == 30  # a 10 ms window: as many rounds as allowed
    assert repeats_for(0.300, 21, 20.0) == 3   # a 300 ms one: the floor
    assert repeats_for(0.050, 21, 20.0) == 19


def test_peers_keys_and_ratios():
    r = dict(avx2_report(), peers_bundled_cnn2d_fp32_ms=11.6,
             peers_bundled_cnn2d_onnxruntime_ms=4.5, peers_bundled_cnn2d_openvino_ms=5.4,
             peers_bundled_cnn2d_auto_ms=4.5, peers_bundled_cnn2d_openvino_int8_ms=3.0,
             peers_bundled_cnn2d_window_shape='3x112x112')
    r = complete(bench.derive(r))
    assert r['auto_vs_best_peer_bundled_cnn2d'] == 1.0
    assert r['int8_speedup_bundled_cnn2d'] == 1.5
    assert r['auto_vs_best_peer_paper_pc3d'] is None
    assert {'peers_paper_pc3d_openvino_int8_ms', 'int8_top1_agreement_bundled_pc3d',
            'peers_paper_cnn2d_auto_ms'} <= set(all_keys())
    assert 'peers_auto' not in r['goals']  # not every model measured
    assert 'peers bundled_cnn2d (3x112x112)' in bench.table(r)
