"""The engines and the networks are libraries: no command lines, no data generator below them."""

import ast
import json
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

PACKAGE = Path(__file__).resolve().parents[1] / 'skobj_ros'

#: What a node imports to time its engines, then the window it times them on, in a fresh process.
TIMING_WINDOW = """
import json, sys
import skobj_ros.backends
from skobj_ros.backends import onnx_export, peers, quantize, sparse_stem, timing
from skobj_ros.encoding.example import example_window
from skobj_ros.networks.checkpoint import read_checkpoint_meta
from skobj_ros.paths import find_share_file
shapes = []
for name in ('pc3d_synth', 'cnn2d_synth'):
    meta, _ = read_checkpoint_meta(find_share_file(f'models/{name}.safetensors'))
    window = example_window(meta)
    shapes.append([list(window.shape), float((window != 0).mean())])
loaded = sorted(m for m in sys.modules if m.startswith('skobj_ros.datasets'))
print(json.dumps({'datasets': loaded, 'shapes': shapes}))
"""


def test_building_the_timing_window_loads_no_data_generator():
    proc = subprocess.run([sys.executable, '-c', TIMING_WINDOW], capture_output=True, text=True,
                          stdin=subprocess.DEVNULL, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out['datasets'] == []
    (pc3d_shape, pc3d_density), (cnn2d_shape, _) = out['shapes']
    assert pc3d_shape == [24, 16, 24, 24] and cnn2d_shape == [3, 112, 112]
    # As sparse as a real window (the sparse stem's speed follows the nonzero fraction).
    assert 0.02 < pc3d_density < 0.06


def _imports(path):
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            names.add(node.module or '')
    return names


@pytest.mark.parametrize('package', ['backends', 'networks', 'families', 'messages'])
def test_library_packages_hold_no_command_line(package):
    offenders = {str(p.relative_to(PACKAGE)): sorted(n for n in _imports(p)
                                                     if n == 'argparse'
                                                     or n.startswith('skobj_ros.datasets')
                                                     or n.startswith('skobj_ros.tools'))
                 for p in sorted((PACKAGE / package).rglob('*.py'))}
    assert not {k: v for k, v in offenders.items() if v}


def test_the_example_window_is_fixed_and_follows_the_checkpoint():
    from skobj_ros.encoding.example import example_clip, example_window
    from skobj_ros.networks.checkpoint import ModelMeta
    names = tuple(f'c{i}' for i in range(4))
    meta = ModelMeta(class_names=names, clip_len=8, heatmap_size=(32, 32))
    first = example_window(meta)
    assert first.shape == meta.input_shape and np.array_equal(first, example_window(meta))
    # A joint set other than COCO-17 and no object classes still make a full window.
    clip = example_clip(num_joints=5, num_object_classes=0)
    assert clip['keypoint'].shape[2] == 5 and clip['object_xy'].shape[1] == 0
    skeleton = ModelMeta(class_names=names, modality='skeleton', object_classes=(),
                         joint_names=tuple(f'j{i}' for i in range(5)), clip_len=8,
                         heatmap_size=(32, 32))
    window = example_window(skeleton)
    assert window.shape == (5, 8, 32, 32) and window.any()
