"""
The "only verbs" label set of the paper: IKEA ASM's atomic actions reduced to their verb.

The paper merges the 33 IKEA ASM classes by verb into 12 classes (align,
attach, flip, insert, lay down, pick up, position, push, rotate, slide, spin,
tighten), so that a class no longer names the part it acts on.  This module
is the one place that mapping lives: the IKEA ASM importer (``--labels
verbs``), the synthetic set (its labels are IKEA ASM names) and any model
that relabels an annotation file import it from here.

The verb of a label is the longest entry of :data:`VERBS` its words start
with ("lay down leg" -> "lay down", "position the drawer right side up" ->
"position").  Two IKEA ASM labels have no verb: ``NA`` (unlabelled and
transition frames, class 0 of the release) and ``other``; the paper's 12
classes leave both out.
"""

#: The 32 atomic action names of IKEA ASM's ``indexing_files/atomic_action_list.txt`` in
#: sorted order (the release's loader sorts them and puts ``NA`` first: 33 classes).
IKEA_ASM_ACTIONS = (
    'align leg screw with table thread',
    'align side panel holes with front panel dowels',
    'attach drawer back panel',
    'attach drawer side panel',
    'attach shelf to table',
    'flip shelf',
    'flip table',
    'flip table top',
    'insert drawer pin',
    'lay down back panel',
    'lay down bottom panel',
    'lay down front panel',
    'lay down leg',
    'lay down shelf',
    'lay down side panel',
    'lay down table top',
    'other',
    'pick up back panel',
    'pick up bottom panel',
    'pick up front panel',
    'pick up leg',
    'pick up pin',
    'pick up shelf',
    'pick up side panel',
    'pick up table top',
    'position the drawer right side up',
    'push table',
    'push table top',
    'rotate table',
    'slide bottom of drawer',
    'spin leg',
    'tighten leg',
)

#: Label of unlabelled / transition frames, class 0 of the release.
NA = 'NA'

#: The paper's 12 verb classes, in the paper's (alphabetical) order.
VERBS = ('align', 'attach', 'flip', 'insert', 'lay down', 'pick up', 'position', 'push',
         'rotate', 'slide', 'spin', 'tighten')

#: IKEA ASM labels that carry no verb; the paper's 12-class version has neither.
NON_VERB_LABELS = (NA, 'other')

# Longest verbs first, so a two-word verb wins over a one-word prefix of it.
_BY_LENGTH = sorted(VERBS, key=lambda v: -len(v.split()))


def verb_of(label):
    """
    Return the verb of an action label, or None for ``NA`` and ``other``.

    A label that starts with no known verb is an error rather than a new
    class: a silent extra class would change the 12-class set the paper's
    figures refer to.
    """
    label = str(label).strip()
    if label in NON_VERB_LABELS:
        return None
    words = label.split()
    for verb in _BY_LENGTH:
        head = verb.split()
        if words[:len(head)] == head:
            return verb
    raise ValueError(f'label {label!r} starts with none of the verbs {", ".join(VERBS)}')


def verb_classes(classes, keep_na=True):
    """
    Return ``(verb class names, old label -> new label)`` for relabelling a data set by verb.

    The names are ``('NA',) + VERBS`` with ``keep_na`` (NA stays class 0,
    as in the release), else :data:`VERBS` alone (the paper's 12 classes).
    The map is a list indexed by the old label; ``-1`` marks a class whose
    clips have no place in the verb set (``other`` always, ``NA`` without
    ``keep_na``) and should be dropped.
    """
    names = ((NA,) if keep_na else ()) + VERBS
    mapping = []
    for name in classes:
        verb = verb_of(name)
        if verb is None:
            mapping.append(names.index(NA) if keep_na and str(name).strip() == NA else -1)
        else:
            mapping.append(names.index(verb))
    return names, mapping
