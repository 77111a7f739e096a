"""
The scenes ``stream-report`` scores by default: a test set and a validation set, disjoint.

Three scenes are too few to choose on or to report: the spread between
scenes is larger than most gains. Each set holds :data:`SCENES` scenes of
:data:`SECONDS` seconds, one camera each, scene ``k`` filmed by the view
``VIEWS[k % 3]`` (top, front, side in turn) with a worker at pace
:func:`pace` (0.65 to 1.4 times the generator's middle pace, spread evenly
and interleaved so each view gets slow and fast workers; the training
subjects draw 0.75-1.3, so the ends are paces no model trained on). Seeds:
``test`` 6101..6124, ``validation`` 6201..6224, used nowhere else (not the
demo's 0 and 7, not a training stream seed, not the earlier report sets
3101-3103 / 3201-3203). Every setting and model choice is made on
``validation``; ``test`` is only reported.

A scene is :func:`~skobj_ros.bags.demo_bag.demo_stream` of its seed, view
and pace, written by :func:`~skobj_ros.bags.demo_bag.write_stream_bag`
(``make-demo-bag --seed S --view V --speed X`` writes the same bag). Bags
are cached by name in a folder: a bag already there is reused.
"""

from collections import namedtuple
from pathlib import Path

#: One scene: its stream seed, camera view and the worker's pace.
Scene = namedtuple('Scene', 'seed view speed')

#: Scenes per set, and their length.
SCENES = 24
SECONDS = 60.0
#: The first seed of each set (scene k has seed FIRST_SEED[name] + k).
FIRST_SEED = {'test': 6101, 'validation': 6201}
SET_NAMES = tuple(FIRST_SEED)
#: The slowest and fastest pace of a set.
PACE_RANGE = (0.65, 1.4)


def pace(k):
    """
    Return the pace of scene ``k``: evenly spread over the set, interleaved over the views.

    The paces are the :data:`SCENES` midpoints of :data:`PACE_RANGE`, dealt
    out with a stride of 7 (coprime to 24), so consecutive scenes, and so
    each view, alternate slow and fast.
    """
    low, high = PACE_RANGE
    slot = (k * 7) % SCENES
    return round(low + (high - low) * (slot + 0.5) / SCENES, 3)


def scenes(name='test', count=SCENES):
    """Return the first ``count`` scenes of set ``name`` (``test`` or ``validation``)."""
    from skobj_ros.datasets.synth import VIEWS
    if name not in FIRST_SEED:
        raise ValueError(f'scene set {name!r}: must be one of {", ".join(SET_NAMES)}')
    if not 1 <= int(count) <= SCENES:
        raise ValueError(f'--scenes must be in [1, {SCENES}], got {count}')
    first = FIRST_SEED[name]
    return [Scene(first + k, VIEWS[k % len(VIEWS)], pace(k)) for k in range(int(count))]


def bag_name(scene, seconds=SECONDS):
    """Return the cache file name of ``scene`` (seed, view, pace and length in it)."""
    return f'scene_s{scene.seed}_{scene.view}_x{scene.speed:g}_{seconds:g}s.mcap'


def scene_bags(bag_dir, chosen, seconds=SECONDS, on_bag=None):
    """
    Write (or reuse) one bag per scene of ``chosen`` in ``bag_dir``; return their paths.

    ``on_bag(path)`` is called for each bag written (progress).
    """
    from skobj_ros.bags.demo_bag import demo_stream, write_stream_bag
    Path(bag_dir).mkdir(parents=True, exist_ok=True)
    paths = []
    for scene in chosen:
        path = Path(bag_dir) / bag_name(scene, seconds)
        if not path.exists():
            stream, n = demo_stream(seconds, scene.seed, view=scene.view, speed=scene.speed)
            write_stream_bag(path, stream, n, float(stream['fps']))
            if on_bag is not None:
                on_bag(path)
        paths.append(path)
    return paths
