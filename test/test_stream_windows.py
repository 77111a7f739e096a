"""Training windows cut from continuous streams, and the learning-curve plot."""

import json

import numpy as np

from skobj_ros.datasets.stream_windows import add_stream_windows, cut_windows
from skobj_ros.datasets.synth import generate_dataset, generate_stream
from skobj_ros.tools.learning_curve import main as curve_main


def test_windows_are_slices_of_the_stream_with_their_majority_label():
    stream = generate_stream(n_segments=3, seed=5)
    windows = cut_windows(stream, 6, 50, np.random.default_rng(0), 's')
    assert len(windows) == 6
    for w in windows:
        a = int(w['frame_dir'].rsplit('_', 1)[1])
        labels = stream['label'][a:a + 50]
        assert w['label'] == np.bincount(labels).argmax()
        assert w['total_frames'] == 50 == w['keypoint'].shape[1] == w['object_xy'].shape[0]
        np.testing.assert_array_equal(w['object_score'], stream['object_score'][a:a + 50])
        # only persons seen in the window, as the node encodes them
        assert (w['keypoint_score'].max(axis=(1, 2)) > 0).all()


def test_end_labelled_windows_carry_the_action_at_their_last_frame():
    stream = generate_stream(n_segments=4, seed=6)
    windows = cut_windows(stream, 12, 50, np.random.default_rng(1), 's', label='end')
    ends = [int(w['frame_dir'].rsplit('_', 1)[1]) + 49 for w in windows]
    assert [w['label'] for w in windows] == [int(stream['label'][e]) for e in ends]
    # some windows end in a new action that most of their frames do not show
    assert any(w['label'] != np.bincount(stream['label'][e - 49:e + 1]).argmax()
               for w, e in zip(windows, ends))


def test_add_stream_windows_extends_only_the_train_split():
    data = generate_dataset(4, 2, seed=3, n_subjects=(2, 1))
    test_before = list(data['split']['test'])
    add_stream_windows(data, 5, seed=9)
    assert len(data['split']['train']) == 9 and data['split']['test'] == test_before
    names = {a['frame_dir'] for a in data['annotations']}
    assert set(data['split']['train']) <= names and len(names) == len(data['annotations'])
    assert data['generator']['stream_windows']['count'] == 5


def test_learning_curve_png(tmp_path):
    log = tmp_path / 'log.jsonl'
    log.write_text('\n'.join(json.dumps({'epoch': e, 'mAcc': 0.1 * e, 'train_mAcc': 0.12 * e})
                             for e in (1, 2, 3)))
    out = tmp_path / 'curve.png'
    assert curve_main([str(out), f'run={log}', '--point', 'held-out=3:0.3']) == 0
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_stream_windows_cli_can_build_a_stream_validation_split(tmp_path):
    from skobj_ros.datasets.annotations import load_annotations, save_annotations
    from skobj_ros.tools.stream_windows import main
    src, out = tmp_path / 'empty.pkl', tmp_path / 'val.pkl'
    save_annotations(src, generate_dataset(0, 0, seed=3, n_subjects=(1, 1)))
    assert main(['--data', str(src), '--out', str(out), '--windows', '4', '--seed', '9',
                 '--split', 'test']) == 0
    data = load_annotations(out)
    assert len(data['split']['test']) == 4 and not data['split'].get('train')
