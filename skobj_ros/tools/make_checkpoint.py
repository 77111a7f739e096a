"""
``python -m skobj_ros make-checkpoint --out PATH``: a checkpoint with deterministic random weights.

For bring-up and tests: the network a family builds from the flags, filled
by :func:`~skobj_ros.networks.checkpoint.make_random_checkpoint` (seeded,
byte-identical for the same arguments); it recognizes nothing.  Flags that
only one family takes are refused for the other with the family's message
(``Family.cli_only``).
"""

import sys
from typing import Optional, Sequence

from skobj_ros import families
from skobj_ros.cli import (aliased_argument, command_parser, family_as_model, positional_alias,
                           renamed)
from skobj_ros.layout import MODALITIES, OBJECT_MODES
from skobj_ros.networks.checkpoint import CheckpointError, make_random_checkpoint, MODEL_TYPES


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``python -m skobj_ros make-checkpoint``: write a random-weight checkpoint."""
    parser = command_parser(
        'make-checkpoint',
        description='Write a PC3D or 2D-CNN checkpoint with deterministic random weights '
                    '(bring-up and tests; it recognizes nothing).')
    aliased_argument(parser, 'path', text='output .safetensors file')
    parser.add_argument('--family', choices=MODEL_TYPES, default=families.DEFAULT,
                        help='pc3d (heatmap volumes, SlowOnly) or cnn2d (skeleton image, '
                             'ResNet-50)')
    family_as_model(parser, 'family', MODEL_TYPES)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--num-classes', type=int, default=33, help='number of action classes')
    renamed(parser, '--classes', '--num-classes', 'num_classes', type=int)
    parser.add_argument('--clip-len', type=int, help='pc3d: frames per clip (48)')
    parser.add_argument('--size', type=int,
                        help='heatmap (pc3d, 56) or input image (cnn2d, 224) height = width')
    parser.add_argument('--c-min', type=float, help='cnn2d: joint coordinate minimum (0)')
    parser.add_argument('--c-max', type=float, help='cnn2d: joint coordinate maximum (1920)')
    parser.add_argument('--modality', choices=MODALITIES, default='both')
    parser.add_argument('--object-mode', choices=OBJECT_MODES,
                        help='pc3d: all (default) or most_relevant; cnn2d: most_relevant')
    parser.add_argument('--base-channels', type=int, help='width (pc3d 32, cnn2d 64)')
    args = parser.parse_args(argv)
    out = positional_alias(parser, args, 'path')
    family = families.get(args.family)
    settings = {'clip_len': args.clip_len, 'c_min': args.c_min, 'c_max': args.c_max}
    try:
        for other in families.FAMILIES.values():
            for name, why in other.cli_only.items():
                if other is not family and settings.get(name) is not None:
                    raise CheckpointError(why)
        if args.size is not None:
            settings[family.size_field] = (args.size, args.size)
        meta, cid = make_random_checkpoint(
            out, seed=args.seed, class_names=[f'class_{i:02d}' for i in range(args.num_classes)],
            modality=args.modality, object_mode=args.object_mode,
            base_channels=args.base_channels, model_type=args.family, **settings)
    except CheckpointError as exc:
        print(f'make-checkpoint: {exc}', file=sys.stderr)
        return 2
    print(f'wrote {out} ({meta.model_type}, model id {cid}, {meta.in_channels} channels, '
          f'{len(meta.class_names)} classes)')
    return 0
