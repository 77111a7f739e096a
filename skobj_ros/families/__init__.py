"""
Model families: one module per classifier, one registry of them.

A family (:class:`~skobj_ros.families.base.Family`) is everything that
differs between PoseConv3D's SlowOnly (``pc3d``) and the paper's 2D-CNN
(``cnn2d``): its network builder, its encoder (what
:func:`skobj_ros.encoding.pipeline_for` builds), its backend engines in
``auto``'s order and its precisions, its checkpoint settings (which
metadata fields it owns, their defaults and checks, its input shape) and its
training presets and defaults.  Checkpoints (:mod:`skobj_ros.networks.checkpoint`),
encoders (:mod:`skobj_ros.encoding.factory`), backends
(:func:`skobj_ros.backends.make_backend`, one engine loop for all) and
training (:mod:`skobj_ros.training`) look the family up here and never test
a family's name themselves (``test/test_families.py`` fails if they do).

Adding a third family is one new module building a ``Family`` and one line
in :data:`FAMILIES`.

Imports go one way: the family modules import the leaf modules of
networks, encoding and backends; those packages' dispatchers (``ModelMeta``,
``pipeline_for``, ``make_backend``) import this registry, never the reverse.
"""

from typing import Any, List, Tuple

from skobj_ros.families import cnn2d, pc3d
from skobj_ros.families.base import Family, Meta

#: Every family by name, in the order of command-line choices and messages.
FAMILIES = {family.name: family for family in (pc3d.FAMILY, cnn2d.FAMILY)}
#: The family names (``model_type`` values).
NAMES = tuple(FAMILIES)
#: The family of a checkpoint that names none, and of ``--model`` when not given.
DEFAULT = pc3d.FAMILY.name


def get(name: str) -> Family:
    """Return the family called ``name``; raise ValueError naming the known ones."""
    try:
        return FAMILIES[name]
    except (KeyError, TypeError):
        raise ValueError(f'model_type={name!r}: must be one of {NAMES}') from None


def of_meta(meta: Meta) -> Family:
    """Return the family of a checkpoint's metadata (the default family if it names none)."""
    return get(getattr(meta, 'model_type', DEFAULT))


def of_network(model: Any) -> Family:
    """
    Return the family whose network ``model`` is; the default family for any other module.

    Other modules get the default family's engines, which refuse a network
    they do not know (``auto`` then runs it eagerly).
    """
    for family in FAMILIES.values():
        if isinstance(model, family.network):
            return family
    return FAMILIES[DEFAULT]


def foreign_settings(name: str) -> Tuple[str, ...]:
    """Return the metadata settings of every family but ``name`` (which must be None there)."""
    own = set(get(name).settings)
    return tuple(s for family in FAMILIES.values() for s in family.settings if s not in own)


def by_paper_column() -> List[Family]:
    """Return the families in the column order of the paper's tables."""
    return sorted(FAMILIES.values(), key=lambda family: family.paper_column)


#: Every engine some family offers, in first-offered order (the ``engine`` choices).
ENGINES = tuple(dict.fromkeys(e for family in FAMILIES.values() for e in family.engines))

__all__ = ['by_paper_column', 'DEFAULT', 'ENGINES', 'FAMILIES', 'Family', 'foreign_settings',
           'get', 'NAMES', 'of_meta', 'of_network']
