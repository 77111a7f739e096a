"""``stream-report``: stream scores per bag and pooled, on demo bags it writes itself."""

import json

from skobj_ros.tools import stream_report


def test_report_on_tiny_demo_bags_pools_the_bags(tmp_path, capsys):
    args = ['--seeds', '5', '--seconds', '4', '--views', 'top', 'side', '--bag-dir',
            str(tmp_path), '-p', 'num_threads:=1', '-p', 'smoothing_mode:=agree', '--json']
    assert stream_report.main(args) == 0
    out = json.loads(capsys.readouterr().out)
    bags = out['bags']
    assert [b['bag'] for b in bags] == ['stream_s5_top_4s.mcap', 'stream_s5_side_4s.mcap']
    assert out['settings']['smoothing_windows'] == 2
    pooled = out['pooled']
    for key in ('scored_windows', 'segments', 'smoothed_missed_segments'):
        assert pooled[key] == sum(b[key] for b in bags) and pooled[key] >= 0
    assert pooled['scored_windows'] > 0
    # one scene filmed twice: the same truth, so the same truth switches in each view
    assert bags[0]['truth_switches_per_min'] == bags[1]['truth_switches_per_min']
    for b in bags + [pooled]:
        assert 0 <= b['smoothed_window_top1'] <= 1 and 0 <= b['smoothed_f1_25'] <= 1
    # the bags are kept and reused; the text table names every bag and the pooled row
    before = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    assert stream_report.main(args[:-1]) == 0
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()} == before
    table = capsys.readouterr().out
    assert 'stream_s5_side_4s.mcap' in table and 'pooled' in table and 'F1@25' in table


def test_a_missing_bag_is_one_line_and_exit_2(tmp_path, capsys):
    assert stream_report.main([str(tmp_path / 'none.mcap')]) == 2
    err = capsys.readouterr().err
    assert err.startswith('stream-report:') and err.count('\n') == 1
