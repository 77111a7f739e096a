"""
``python -m skobj_ros export-onnx --model CHECKPOINT --out MODEL.onnx``: a checked ONNX file.

The export itself is the engines' (:mod:`skobj_ros.backends.onnx_export`:
opset 17, dynamic batch, the checkpoint's metadata in ``metadata_props``);
this command loads the file, checks the export against eager PyTorch on a
real encoded window (:func:`~skobj_ros.encoding.example.example_window`
through the checkpoint's own encoder) and writes it atomically.
"""

from pathlib import Path
import sys
from typing import Any, Dict, Optional, Sequence, Union

import numpy as np
from skobj_ros.backends.onnx_export import (check_export, export_bytes, ExportError, meta_props,
                                            OPSET, PARTS, with_metadata)
from skobj_ros.cli import aliased_argument, command_parser, positional_alias
from skobj_ros.encoding.example import example_window
from skobj_ros.networks.checkfile import write_atomic
from skobj_ros.networks.checkpoint import CheckpointError, load_checkpoint
import torch


def export_checkpoint(path: Union[str, Path], out: Union[str, Path], part: str = 'full',
                      window: Optional[np.ndarray] = None) -> Dict[str, Any]:
    """
    Export checkpoint ``path`` to ``out`` (checked, metadata set, atomic); return a summary dict.

    ``window`` defaults to :func:`~skobj_ros.encoding.example.example_window`
    (the canned worker window encoded the way the checkpoint says).
    """
    model, meta, checkpoint_id = load_checkpoint(path)
    window = example_window(meta) if window is None else window
    data = export_bytes(model, meta.input_shape, part)
    diff = check_export(model, data, window, part)
    props = meta_props(meta, checkpoint_id, part=part, opset=str(OPSET),
                       exporter=f'torch.onnx.export (classic) {torch.__version__}',
                       max_logit_diff_vs_eager=f'{diff:.3g}')
    write_atomic(out, with_metadata(data, props))
    return {'out': str(out), 'checkpoint_id': checkpoint_id, 'model_type': meta.model_type,
            'part': part, 'max_logit_diff': diff, 'bytes': Path(out).stat().st_size,
            'input_shape': list(meta.input_shape)}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``python -m skobj_ros export-onnx --model CHECKPOINT --out MODEL.onnx``."""
    parser = command_parser(
        'export-onnx',
        description='Export a checkpoint (PC3D or 2D-CNN) to ONNX (opset 17, dynamic batch, '
                    'the checkpoint metadata in metadata_props), checked against eager '
                    'PyTorch on a real encoded window before it is written.')
    aliased_argument(parser, 'checkpoint', '--model', 'checkpoint (.safetensors)')
    parser.add_argument('--out', required=True, help='output .onnx file')
    parser.add_argument('--part', choices=PARTS, default='full',
                        help='full (window -> logits, default) or after_stem (PC3D: stem '
                             'output [N, T, H, W, C] -> logits)')
    args = parser.parse_args(argv)
    args.checkpoint = positional_alias(parser, args, 'checkpoint', '--model', 'checkpoint')
    try:
        summary = export_checkpoint(args.checkpoint, args.out, args.part)
    except (CheckpointError, ExportError, OSError) as exc:
        print(f'export-onnx: {exc}', file=sys.stderr)
        return 2
    shape = ', '.join(map(str, summary['input_shape']))
    print(f'wrote {summary["out"]} ({summary["model_type"]} {summary["part"]}, '
          f'{summary["bytes"] / 1e6:.1f} MB, windows [N, {shape}]'
          f', model id {summary["checkpoint_id"]}); max |logit - eager| on a real encoded '
          f'window: {summary["max_logit_diff"]:.2e}')
    return 0
