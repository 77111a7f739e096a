"""One parameter set: the declared defaults and config/recognizer.yaml agree."""

from pathlib import Path

from skobj_ros.nodes.params import check_value, PARAMS
import yaml

ROOT = Path(__file__).resolve().parent.parent


def test_config_file_lists_every_parameter_with_its_default():
    config = yaml.safe_load((ROOT / 'config' / 'recognizer.yaml').read_text())
    values = config['/**']['ros__parameters']
    declared = {p.name: p.default for p in PARAMS}
    assert set(values) == set(declared)
    for name, default in declared.items():
        assert values[name] == default, name
        assert check_value(name, values[name]) is None


def test_check_value_names_the_parameter_and_the_problem():
    assert 'stride_sec' in check_value('stride_sec', -1.0)
    assert 'object_mode' in check_value('object_mode', 'nearest')
    assert 'must be int' in check_value('min_frames', 2.5)
    assert check_value('stride_sec', 1) is None  # an integer literal is a fine double
