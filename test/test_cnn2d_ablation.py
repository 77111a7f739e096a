"""The ablation with both classifiers (the paper's two column pairs) and the only-verbs labels."""

import json

from skobj_ros.datasets.verbs import VERBS
from skobj_ros.tools.ablation import main
from skobj_ros.training.ablation import format_table, relabel_by_verb, ROWS, run_ablation
from skobj_ros.training.config import TrainConfig

#: The paper's Table 1 (IKEA ASM, ground-truth objects): (2D-CNN, PC3D) (mAcc, top1).
PAPER = {'skeleton': ((0.377, 0.703), (0.395, 0.750)),
         'objects_most_relevant': ((0.440, 0.670), (0.458, 0.750)),
         'objects_all': (None, (0.517, 0.785)),
         'both_most_relevant': ((0.478, 0.796), (0.565, 0.843)),
         'both_all': (None, (0.585, 0.854))}


def stub_train(calls):
    def run(data_path, run_dir, config, **kwargs):
        model = 0 if config.model == 'cnn2d' else 1
        calls.append((config.model, run_dir.name, config.modality, config.object_mode,
                      run_dir.parent.name))
        macc, top1 = PAPER[run_dir.name][model]
        return {'last_metrics': {'epoch': config.epochs, 'mAcc': macc, 'top1': top1},
                'best_metrics': None, 'wall_time_s': 1.0, 'last': str(run_dir / 'l')}
    return run


def test_both_models_give_the_papers_table(tmp_path):
    calls = []
    configs = {'cnn2d': TrainConfig(model='cnn2d', epochs=2), 'pc3d': TrainConfig(epochs=2)}
    rows = run_ablation('data.pkl', tmp_path, configs['pc3d'], configs=configs,
                        train_fn=stub_train(calls))
    cnn2d = [c for c in calls if c[0] == 'cnn2d']
    # The 2D-CNN trains its three rows (no "all objects"), always with most relevant objects.
    assert [c[1] for c in cnn2d] == ['skeleton', 'objects_most_relevant', 'both_most_relevant']
    assert all(c[3] == 'most_relevant' and c[4] == 'cnn2d' for c in cnn2d)
    assert [c[1] for c in calls if c[0] == 'pc3d'] == [r[0] for r in ROWS]
    text = format_table(rows).splitlines()
    assert text[0].split() == ['skeleton', 'object', 'used', 'objects', '2D-CNN', 'mAcc',
                               '2D-CNN', 'top1', 'PC3D', 'mAcc', 'PC3D', 'top1']
    assert text[2].split() == ['x', '37.7', '70.3', '39.5', '75.0']
    assert text[4].split() == ['x', 'all', '---', '---', '51.7', '78.5']
    assert text[6].split() == ['x', 'x', 'all', '---', '---', '58.5', '85.4']
    md = (tmp_path / 'table.md').read_text().splitlines()
    assert md[5] == '| ✓ | ✓ | most relevant | 47.8 | 79.6 | 56.5 | 84.3 |'
    saved = json.loads((tmp_path / 'results.json').read_text())
    assert sorted(saved['configs']) == ['cnn2d', 'pc3d'] and len(saved['rows']) == 8


def test_relabel_by_verb_merges_classes():
    data = {'classes': ['NA', 'pick up leg', 'pick up shelf', 'spin leg', 'other'],
            'annotations': [{'frame_dir': f'c{i}', 'label': i % 5} for i in range(10)],
            'split': {'train': [f'c{i}' for i in range(6)], 'test': ['c6', 'c7', 'c8', 'c9']}}
    out = relabel_by_verb(data)
    assert out['classes'] == ['NA', 'pick up', 'spin']
    labels = {a['frame_dir']: a['label'] for a in out['annotations']}
    assert labels == {'c0': 0, 'c1': 1, 'c2': 1, 'c3': 2, 'c5': 0, 'c6': 1, 'c7': 1, 'c8': 2}
    assert out['split']['test'] == ['c6', 'c7', 'c8']  # 'other' has no verb: dropped
    assert set(out['classes'][1:]) <= set(VERBS)
    assert data['annotations'][2]['label'] == 2  # the input is not changed


def test_cli_refuses_unknown_models(capsys, tmp_path):
    assert main(['--data', 'x.pkl', '--out', str(tmp_path), '--family', 'pc3d,vit']) == 2
    assert "unknown family 'vit'" in capsys.readouterr().err


def test_family_flag_picks_the_families(monkeypatch, tmp_path):
    seen = {}

    def fake_run(data_path, out_dir, base_config, rows=None, configs=None, **kwargs):
        seen.update(configs=configs, rows=rows)
        return []
    monkeypatch.setattr('skobj_ros.tools.ablation.run_ablation', fake_run)
    assert main(['--data', 'x.pkl', '--out', str(tmp_path), '--family', 'cnn2d', '--rows',
                 'skeleton,both_most_relevant', '--cnn2d-size', '64']) == 0
    assert list(seen['configs']) == ['cnn2d']
    assert seen['rows'] == ['skeleton', 'both_most_relevant']
    assert seen['configs']['cnn2d'].size == 64
    assert seen['configs']['cnn2d'].object_mode == 'most_relevant'
