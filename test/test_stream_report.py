"""``stream-report``: stream scores per bag and pooled, on demo bags it writes itself."""

import json

import pytest
from skobj_ros.core.params import default
from skobj_ros.tools import scene_sets, stream_report


def test_the_scene_sets_are_disjoint_and_cover_views_and_paces():
    test, validation = scene_sets.scenes('test'), scene_sets.scenes('validation')
    assert len(test) == len(validation) >= 24
    assert not {s.seed for s in test} & {s.seed for s in validation}
    for scenes in (test, validation):
        for view in ('top', 'front', 'side'):
            paces = [s.speed for s in scenes if s.view == view]
            assert len(paces) == 8 and min(paces) < 0.8 and max(paces) > 1.25
    assert scene_sets.scenes('test', 3) == test[:3]  # a quick look uses the set's first scenes


def test_report_on_tiny_scene_bags_pools_the_bags(tmp_path, capsys):
    args = ['--scenes', '2', '--seconds', '4', '--bag-dir', str(tmp_path), '-p',
            'num_threads:=1', '-p', 'smoothing_mode:=agree', '--json']
    assert stream_report.main(args) == 0
    out = json.loads(capsys.readouterr().out)
    bags = out['bags']
    assert [b['bag'] for b in bags] == [scene_sets.bag_name(s, 4.0)
                                        for s in scene_sets.scenes('test', 2)]
    assert out['settings']['smoothing_windows'] == default('smoothing_windows')
    assert out['scene_set'] == 'test' and out['scenes'] == 2
    pooled = out['pooled']
    for key in ('scored_windows', 'segments', 'smoothed_missed_segments'):
        assert pooled[key] == sum(b[key] for b in bags) and pooled[key] >= 0
    assert pooled['scored_windows'] > 0
    for b in bags + [pooled]:
        assert 0 <= b['smoothed_window_top1'] <= 1 and 0 <= b['smoothed_f1_25'] <= 1
    # what comes next, per bag and pooled by its counts (4 s hold too few actions to score it:
    # its values on hand-made streams are test_anticipation's)
    from skobj_ros.training.metrics import ANTICIPATION_KEYS
    assert all(set(ANTICIPATION_KEYS) <= set(b) for b in bags + [pooled])
    for key in ('next_points_1s', 'next_points_2s', 'next_in_windows'):
        assert pooled[key] == sum(b[key] for b in bags)
    spread = out['spread']['smoothed']
    per_bag = sorted(b['smoothed_window_top1'] for b in bags)
    assert spread['scenes'] == 2 and spread['min'] == pytest.approx(per_bag[0])
    assert spread['ci_low'] <= spread['pooled'] <= spread['ci_high']
    assert spread['pooled'] == pytest.approx(pooled['smoothed_window_top1'])
    # the bags are kept and reused; the text table names every bag, the pooled row, the spread
    before = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    assert stream_report.main(args[:-1]) == 0
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()} == before
    table = capsys.readouterr().out
    assert bags[1]['bag'] in table and 'pooled' in table and 'F1@25' in table
    assert 'what comes next' in table and 'next@1s' in table and 'prior MAE' in table
    assert 'p10' in table and 'bootstrap' in table


def test_shifts_score_the_same_bags_under_each_shift(tmp_path, capsys):
    args = ['--scenes', '1', '--seconds', '4', '--bag-dir', str(tmp_path), '-p',
            'num_threads:=1', '--shifts', 'bystander', 'fps:12', '--json']
    assert stream_report.main(args) == 0
    rows = json.loads(capsys.readouterr().out)['shifts']
    assert [r['shift'] for r in rows] == ['clean', 'bystander:1', 'fps:12']
    # the worker rule keeps the bystander out: the same windows, the same labels
    assert rows[1]['pooled'] == rows[0]['pooled']
    assert rows[2]['pooled']['scored_windows'] > 0
    assert (tmp_path / 'shifted' / 'fps_12').is_dir()
    assert stream_report.main(['--shifts', 'bystander:x', str(tmp_path / 'no.mcap')]) == 2
    assert 'bystander:x' in capsys.readouterr().err


def test_a_missing_bag_is_one_line_and_exit_2(tmp_path, capsys):
    assert stream_report.main([str(tmp_path / 'none.mcap')]) == 2
    err = capsys.readouterr().err
    assert err.startswith('stream-report:') and err.count('\n') == 1


def test_sweep_rows_equal_a_run_at_that_setting(tmp_path, capsys):
    base = ['--scenes', '1', '--seconds', '4', '--bag-dir', str(tmp_path),
            '-p', 'num_threads:=1', '-p', 'stride_sec:=0.25', '--json']
    assert stream_report.main(base + ['--sweep', '--modes', 'agree,mean,task',
                                      '--smoothing-windows', '1,3', '--switch-scores', '1,0.5',
                                      '--evidence-weights', '2', '--switch-ratios', '1,3',
                                      '--switch-margins', '1,5']) == 0
    rows = json.loads(capsys.readouterr().out)['sweep']
    assert [(r['smoothing_mode'], r['smoothing_windows'], r['switch_score'],
             r['evidence_weight'], r['switch_ratio'], r['switch_margin']) for r in rows] == [
        ('agree', 1, 1.0, 1.0, 1.0, 1.0), ('agree', 1, 0.5, 1.0, 1.0, 1.0),
        ('agree', 3, 1.0, 1.0, 1.0, 1.0), ('agree', 3, 0.5, 1.0, 1.0, 1.0),
        ('mean', 1, 1.0, 1.0, 1.0, 1.0), ('mean', 3, 1.0, 1.0, 1.0, 1.0),
        ('task', 1, 1.0, 2.0, 1.0, 1.0), ('task', 1, 1.0, 2.0, 1.0, 5.0),
        ('task', 1, 1.0, 2.0, 3.0, 1.0), ('task', 1, 1.0, 2.0, 3.0, 5.0)]  # task: no k
    # k = 1 is the raw label whatever the mode
    assert {k: v for k, v in rows[0].items() if k != 'smoothing_mode'} == \
        {k: v for k, v in rows[4].items() if k != 'smoothing_mode'}
    for row in (rows[3], rows[5], rows[6], rows[7], rows[9]):  # replayed = what the node does
        assert stream_report.main(base + ['-p', f'smoothing_mode:={row["smoothing_mode"]}',
                                          '-p', 'smoothing_windows:=3',
                                          '-p', f'switch_score:={row["switch_score"]}',
                                          '-p', f'evidence_weight:={row["evidence_weight"]}',
                                          '-p', f'switch_ratio:={row["switch_ratio"]}',
                                          '-p', f'switch_margin:={row["switch_margin"]}']) == 0
        pooled = json.loads(capsys.readouterr().out)['pooled']
        for key in ('window_top1', 'f1_25', 'delay_median_s', 'switches_per_min',
                    'missed_segments'):
            assert row[key] == pooled[f'smoothed_{key}'], key


def test_a_bad_sweep_value_is_one_line_and_exit_2(tmp_path, capsys):
    assert stream_report.main(['--sweep', '--smoothing-windows', '0',
                               str(tmp_path / 'x.mcap')]) == 2
    err = capsys.readouterr().err
    assert 'smoothing_windows=0' in err and err.count('\n') == 1
