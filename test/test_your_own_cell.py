"""
docs/your-own-cell.md, run: every bash block of the tutorial, in order, at a small scale.

The blocks are taken from the page itself, so the page cannot drift from what works. Only the
scale changes (listed in SCALE: seconds instead of minutes, two sessions, one epoch); the test
also writes the sample ELAN and CVAT exports the page converts. The commands run as a user types
them: in a shell whose PATH has no virtual environment, from a folder holding the checkout's
`.venv` and `models`, so the page's own `source .venv/bin/activate` is what makes `python` work.
The held-out score infer-bag prints must not be 0 % (a truth in other names than the model's),
and at the end the node, run live on a replayed session, must have published the user's class
names.
"""

from collections import Counter
import os
from pathlib import Path
import re
import subprocess
import sys

import pytest
from skobj_ros.bags.bagio import open_bag
from skobj_ros.datasets.annotations import load_annotations
from skobj_ros.datasets.segments import read_segments_csv
from skobj_ros.networks.checkpoint import read_checkpoint_meta
from skobj_ros.training.evaluate import file_sha256

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / 'docs' / 'your-own-cell.md'
COARSE = {'idle', 'fetch part', 'screw leg', 'attach shelf', 'move table'}

#: The page's full-scale settings -> this test's (each must appear on the page).
SCALE = {
    'ROS_DOMAIN_ID=42': f'ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "42")}',
    'for day in monday tuesday wednesday thursday friday saturday': 'for day in monday friday',
    '--seconds 100 --actions 52': '--seconds 6 --actions 6',
    'test=friday,saturday': 'test=friday',
    '--epochs 6': '--epochs 1',
    'cell/monday.mcap cell/tuesday.mcap cell/wednesday.mcap cell/thursday.mcap':
        'cell/monday.mcap',
}

ELAN_EXPORT = '0.000\t1.520\tfetch part\n1.520\t4.000\tscrew leg\n'
CVAT = """<?xml version="1.0" encoding="utf-8"?>
<annotations>
  <version>1.1</version>
  <image id="0" name="frame_000000"><tag label="fetch part" source="manual"/></image>
  <image id="1" name="frame_000001"><tag label="fetch part" source="manual"/></image>
  <image id="2" name="frame_000002"><tag label="screw leg" source="manual"/></image>
  <image id="3" name="frame_000003"><tag label="screw leg" source="manual"/></image>
  <image id="5" name="frame_000005"><tag label="screw leg" source="manual"/></image>
</annotations>
"""


def page_script():
    """Return the page's bash blocks joined, at this test's scale."""
    text = PAGE.read_text()
    for full, small in SCALE.items():
        assert full in text, f'{PAGE.name} no longer says {full!r}: update SCALE'
        text = text.replace(full, small)
    blocks = re.findall(r'```bash\n(.*?)```', text, flags=re.S)
    assert len(blocks) >= 9
    return '\n'.join(blocks)


@pytest.mark.ros
@pytest.mark.timeout(660)  # the page's commands under their own 600 s limit (slow when loaded)
def test_the_tutorial_runs_and_the_node_publishes_your_classes(tmp_path):
    (tmp_path / 'models').symlink_to(ROOT / 'models')
    (tmp_path / '.venv').symlink_to(Path(sys.prefix))
    (tmp_path / 'monday_elan.txt').write_text(ELAN_EXPORT)
    (tmp_path / 'annotations.xml').write_text(CVAT)
    script = tmp_path / 'tutorial.sh'
    script.write_text('set -e\n' + page_script())
    # A user's shell: no virtual environment on PATH until the page activates one.
    venvs = {Path(sys.prefix).resolve()}
    path = [d for d in os.environ['PATH'].split(os.pathsep)
            if d and Path(d).resolve().parent not in venvs]
    env = {k: v for k, v in os.environ.items() if k != 'VIRTUAL_ENV'}
    env.update(PATH=os.pathsep.join(path), PYTHONUNBUFFERED='1')
    run = subprocess.run(['bash', str(script)], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=600)
    log = run.stdout + run.stderr
    assert run.returncode == 0, log[-4000:]
    # infer-bag scored the held-out session against the truth in the user's class names.
    scored = re.search(r'^ground truth cell/coarse_segments\.csv \(\d+ segments\): top-1 '
                       r'(\d+\.\d) %, mAcc (\d+\.\d) %', log, re.M)
    assert scored, log[-4000:]
    assert float(scored[1]) > 0 and float(scored[2]) > 0, scored[0]
    assert 'infer-bag: ' not in log  # no mismatch line, no error

    # Labels: the topic export, and the two annotation tools' conversions, all read back.
    cell = tmp_path / 'cell'
    names = {'monday': cell / 'monday.mcap', 'friday': cell / 'friday.mcap'}
    assert read_segments_csv(cell / 'segments.csv', names)
    elan = read_segments_csv(cell / 'monday_elan.csv', names)
    assert [(s.start, s.end, s.label) for s in elan] == [(0.0, 1.52, 'fetch part'),
                                                         (1.52, 4.0, 'screw leg')]
    cvat = read_segments_csv(cell / 'monday_cvat.csv', names)
    assert [(s.start, s.end, s.label) for s in cvat] == [(0.0, 0.08, 'fetch part'),
                                                         (0.08, 0.16, 'screw leg'),
                                                         (0.2, 0.24, 'screw leg')]

    # The data set and the model carry the user's classes and say where they came from.
    data = load_annotations(cell / 'cell.pkl')
    classes = data['classes']
    assert set(classes) <= COARSE and len(classes) >= 2
    meta, _ = read_checkpoint_meta(tmp_path / 'runs' / 'cell' / 'best.safetensors')
    assert meta.class_names == classes
    dataset = meta.provenance['dataset']
    assert dataset['sha256'] == file_sha256(cell / 'cell.pkl')
    assert meta.provenance['init'].endswith('pc3d_synth.safetensors')
    assert 'new classifier head' in log
    assert 'trained on cell.pkl (sha256 ' in log  # evaluate's line and the node's
    startup = [line for line in log.splitlines() if f'classes {list(classes)};' in line]
    assert startup and 'trained on cell.pkl' in startup[0]  # the node's start-up line

    # Offline and live, the labels published are the user's class names.
    import json
    offline = [json.loads(line) for line in (cell / 'friday.jsonl').read_text().splitlines()]
    assert offline and {r['label'] for r in offline} <= set(classes)
    assert set(offline[0]['scores']) == set(classes)
    # The station's script, fit from the training session: what comes next is in its classes.
    assert (tmp_path / 'runs' / 'cell' / 'best.task.json').is_file()
    assert all(r['next_source'] == 'task_model' and r['next_in_s'] >= 0 for r in offline)
    named = {n['label'] for r in offline for n in r['next_actions']}
    assert named and named <= set(classes)
    assert not any(r['smoothed_label'] in [n['label'] for n in r['next_actions']]
                   for r in offline)
    with open_bag(cell / 'published.mcap') as bag:
        published = Counter(str(m.data) for _, m in bag.decoded(['/action']))
    assert published and set(published) <= set(classes), published
    assert 'Counter({' in log  # the page's own look at what was published
