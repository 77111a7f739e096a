"""One parameter table: config/recognizer.yaml, RecognizerConfig and infer-bag agree with it."""

from dataclasses import fields
from pathlib import Path

import pytest
from skobj_ros.bags.infer import resolve_params
from skobj_ros.core.params import check_value, defaults, PARAMS, PARAMS_BY_NAME, resolve
from skobj_ros.core.recognizer import RecognizerConfig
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


def test_every_parameter_has_a_type_a_description_and_a_valid_default():
    for p in PARAMS:
        assert p.kind in (bool, int, float, str, list) and p.description, p.name
        assert (p.bounds is None) or p.kind in (int, float), p.name
        assert check_value(p.name, p.default) is None, p.name


def test_recognizer_config_takes_defaults_and_ranges_from_the_table():
    config = RecognizerConfig()
    for f in fields(RecognizerConfig):
        assert getattr(config, f.name) == PARAMS_BY_NAME[f.name].default, f.name
    for f in fields(RecognizerConfig):
        bounds = PARAMS_BY_NAME[f.name].bounds
        if bounds is None:
            continue
        too_big = bounds[1] + (1 if isinstance(bounds[1], int) else 1.0)
        with pytest.raises(ValueError, match=f.name):
            RecognizerConfig(**{f.name: too_big}).validate()
        RecognizerConfig(**{f.name: bounds[1]}).validate()  # the bound itself is in range
    with pytest.raises(ValueError, match='object_mode'):
        RecognizerConfig(object_mode='nearest').validate()


def test_offline_tools_resolve_parameters_with_the_node_wording():
    assert resolve_params() == defaults()
    values = resolve_params({'stride_sec': 1, 'expected_classes': None, 'use_sim_time': True})
    assert values['stride_sec'] == 1.0 and isinstance(values['stride_sec'], float)
    assert values['expected_classes'] == [] and 'use_sim_time' not in values
    with pytest.raises(ValueError,
                       match=r"unknown parameter 'stride' \(did you mean 'stride_sec'\?\)"):
        resolve({'stride': 0.5})
    with pytest.raises(ValueError, match=r'max_persons=0: must be in \[1, 64\]'):
        resolve({'max_persons': 0})
