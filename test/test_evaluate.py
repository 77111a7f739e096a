"""Metrics against hand-computed cases, the evaluate CLI's JSON, and the ablation table."""

import json

import numpy as np
import pytest
from skobj_ros.datasets import synth
from skobj_ros.datasets.annotations import check_modality, DataError
from skobj_ros.networks.checkpoint import make_random_checkpoint
from skobj_ros.tools.evaluate import main
from skobj_ros.training.ablation import format_table, ROWS, run_ablation
from skobj_ros.training.config import TrainConfig
from skobj_ros.training.metrics import (confusion_matrix, format_summary, mean_class_accuracy,
                                        per_class_accuracy, summarize, top1_accuracy)


def test_confusion_matrix_rows_are_true_classes():
    cm = confusion_matrix([0, 0, 1, 2, 2, 2], [0, 1, 1, 2, 0, 2], 3)
    assert cm.tolist() == [[1, 1, 0], [0, 1, 0], [1, 0, 2]]


def test_imbalanced_case_separates_macc_from_top1():
    # 8 clips of class 0 all right, 2 clips of class 1 all wrong:
    # top1 = 8/10, mAcc = (1 + 0) / 2.
    labels = [0] * 8 + [1] * 2
    preds = [0] * 10
    assert top1_accuracy(labels, preds) == pytest.approx(0.8)
    assert mean_class_accuracy(labels, preds, 2) == pytest.approx(0.5)


def test_hand_computed_three_classes():
    # per class: 0 -> 2/3, 1 -> 1/1, 2 -> 1/2; mAcc = (2/3 + 1 + 1/2) / 3, top1 = 4/6.
    labels = [0, 0, 0, 1, 2, 2]
    preds = [0, 0, 2, 1, 2, 1]
    assert mean_class_accuracy(labels, preds, 3) == pytest.approx((2 / 3 + 1 + 0.5) / 3)
    assert top1_accuracy(labels, preds) == pytest.approx(4 / 6)


def test_absent_classes_are_excluded_from_macc_not_zero():
    # class 2 has no clip: counting it as 0 would give 0.5, as 1 would give 5/6.
    labels = [0, 0, 1, 1]
    preds = [0, 1, 1, 1]
    acc = per_class_accuracy(confusion_matrix(labels, preds, 3))
    assert acc[:2].tolist() == [0.5, 1.0] and np.isnan(acc[2])
    assert mean_class_accuracy(labels, preds, 3) == pytest.approx(0.75)
    summary = summarize(labels, preds, ['a', 'b', 'c'])
    assert summary['absent_classes'] == ['c']
    assert summary['classes_present'] == 2
    assert summary['per_class'][2] == {'name': 'c', 'clips': 0, 'correct': 0, 'accuracy': None}
    assert 'excluded from mAcc: c' in format_summary(summary)


def test_a_prediction_of_an_absent_class_still_counts_against_its_row():
    summary = summarize([0, 0], [2, 0], ['a', 'b', 'c'])
    assert summary['mAcc'] == pytest.approx(0.5)
    assert summary['confusion'][0] == [1, 0, 1]


def test_empty_split_has_no_figures():
    summary = summarize([], [], ['a', 'b'])
    assert summary['mAcc'] is None and summary['top1'] is None


def test_out_of_range_labels_raise():
    with pytest.raises(ValueError):
        confusion_matrix([0, 3], [0, 0], 3)


def test_objects_modality_refused_without_object_fields():
    clip = {'keypoint': np.zeros((1, 4, 17, 2)), 'label': 0}
    check_modality([clip], 'skeleton')
    with pytest.raises(DataError, match='object fields'):
        check_modality([clip], 'objects')


@pytest.fixture(scope='module')
def tiny_eval(tmp_path_factory):
    root = tmp_path_factory.mktemp('evaluate')
    data = root / 'data.pkl'
    synth.save_annotations(data, synth.generate_dataset(2, 9, seed=11))
    model = root / 'model.safetensors'
    make_random_checkpoint(str(model), seed=1, class_names=list(synth.ACTIONS), clip_len=8,
                           heatmap_size=(24, 24), base_channels=4)
    return root, data, model


def test_evaluate_json_schema_and_confusion_png(tiny_eval, capsys):
    root, data, model = tiny_eval
    png = root / 'cm.png'
    assert main(['--model', str(model), '--data', str(data), '--json', '--threads', '1',
                 '--confusion', str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ('mAcc', 'top1', 'num_clips', 'num_classes', 'classes_present',
                'absent_classes', 'per_class', 'confusion', 'model', 'split', 'modality'):
        assert key in out
    assert out['num_clips'] == 9 and out['split'] == 'test'
    assert out['num_classes'] == len(synth.ACTIONS) == len(out['per_class'])
    assert len(out['absent_classes']) == len(synth.ACTIONS) - out['classes_present']
    assert sum(c['clips'] for c in out['per_class']) == 9
    assert np.asarray(out['confusion']).sum() == 9
    correct = sum(c['correct'] for c in out['per_class'])
    assert out['top1'] == pytest.approx(correct / 9)
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_evaluate_refuses_a_model_of_other_classes(tiny_eval, capsys):
    root, data, _ = tiny_eval
    other = root / 'other.safetensors'
    make_random_checkpoint(str(other), class_names=['x', 'y'], clip_len=8,
                           heatmap_size=(24, 24), base_channels=4)
    assert main(['--model', str(other), '--data', str(data), '--json']) == 2
    assert 'classes' in capsys.readouterr().err


ROW_FIGURES = {'skeleton': (0.395, 0.75), 'objects_most_relevant': (0.458, 0.75),
               'objects_all': (0.517, 0.785), 'both_most_relevant': (0.565, 0.843),
               'both_all': (0.585, 0.854)}


def test_ablation_runs_the_paper_rows_and_writes_its_table(tmp_path):
    calls = []

    def stub_train(data_path, run_dir, config, **kwargs):
        key = run_dir.name
        calls.append((key, config.modality, config.object_mode, config.epochs))
        macc, top1 = ROW_FIGURES[key]
        return {'last_metrics': {'epoch': config.epochs, 'mAcc': macc, 'top1': top1},
                'best_metrics': None, 'wall_time_s': 1.0, 'last': str(run_dir / 'l')}

    rows = run_ablation('data.pkl', tmp_path, TrainConfig(epochs=3), train_fn=stub_train)
    assert [c[:3] for c in calls] == [tuple(r) for r in ROWS]
    assert all(c[3] == 3 for c in calls)
    text = format_table(rows).splitlines()
    assert text[0].split() == ['skeleton', 'object', 'used', 'objects', 'mAcc', 'top1']
    assert text[2].split() == ['x', '39.5', '75.0']
    assert text[3].split() == ['x', 'most', 'relevant', '45.8', '75.0']
    assert text[6].split() == ['x', 'x', 'all', '58.5', '85.4']
    md = (tmp_path / 'table.md').read_text().splitlines()
    assert md[0] == '| skeleton | object | used objects | mAcc | top1 |'
    assert md[2] == '| ✓ |  |  | 39.5 | 75.0 |'
    assert md[5] == '| ✓ | ✓ | most relevant | 56.5 | 84.3 |'
    saved = json.loads((tmp_path / 'results.json').read_text())
    assert [r['row'] for r in saved['rows']] == [r[0] for r in ROWS]
    assert saved['rows'][4]['mAcc'] == pytest.approx(0.585)


def test_ablation_table_shows_missing_figures():
    row = {'modality': 'objects', 'object_mode': 'all', 'mAcc': None, 'top1': float('nan')}
    assert format_table([row], markdown=True).splitlines()[2] == '|  | ✓ | all | --- | --- |'
