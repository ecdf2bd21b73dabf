"""``binpose export``: a checkpoint's network as a self-describing ONNX model."""

from __future__ import annotations

import argparse
from pathlib import Path

from binpose._deps import require
from binpose.cli import _outputs as shared
from binpose.errors import BinposeError
from binpose.model.onnx_export import DEFAULT_TOLERANCE, export_onnx

DESCRIPTION = """\
Export a checkpoint's network to ONNX (torch.onnx.export), for onnxruntime or any other
ONNX runtime. The graph takes `input` (N, C, H, W) float32, the network input that
binpose.data.prepare_input makes from a scan (N is dynamic; C, H, W are the checkpoint's
input spec), and gives `rotation` (N, dim), the rotation head's raw output (decode it with
the rotation config's representation), and `translation` (N, 3), mm in the camera frame.

The model's metadata_props carry what binpose needs to use the file alone: the format
marker binpose.format = binpose-onnx/1, the rotation config (id, name, representation),
the input spec (size, channels, normalisation statistics), the symmetry group, the
checkpoint's weights fingerprint, its metrics and meta, the build arguments and the binpose
version. So the .onnx is taken wherever a checkpoint is: binpose predict / evaluate /
calibrate, view --checkpoint, serve --checkpoint (run by onnxruntime on the CPU; a
<stem>.calibration.json beside it is used as for a .pt).

Before anything is written, onnxruntime runs the exported model on a random batch and
is compared with torch; the largest difference is printed, and the export is refused
(nothing written) when it exceeds --tolerance. The file is written atomically.
"""

EPILOG = """\
examples:
  binpose export pretrained --onnx binpose_pretrained.onnx
  binpose export runs/exp1/gs6d-ere/best.pt --onnx runs/exp1/gs6d-ere/best.onnx
  binpose predict runs/exp1/gs6d-ere/best.onnx data/sim/scene_000/scan_003.txt
"""


HELP = "export a checkpoint's network to ONNX (with binpose's metadata), checked"
"""The one-line help of the command in ``binpose --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = shared.add_command(sub, "export", help=HELP, description=DESCRIPTION, epilog=EPILOG)
    shared.add_checkpoint_arg(
        p, "a binpose .pt file, or 'pretrained' (the model shipped with binpose)"
    )
    p.add_argument(
        "--onnx", type=Path, required=True, metavar="OUT.onnx", help="the ONNX file to write"
    )
    p.add_argument(
        "--tolerance",
        type=float,
        default=DEFAULT_TOLERANCE,
        help="largest accepted |onnxruntime - torch| per output, relative to the output's "
        "largest magnitude (at least 1) (default: %(default)g)",
    )
    p.add_argument(
        "--opset", type=int, default=None, help="ONNX opset version (default: torch's default)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not args.tolerance > 0:
        raise BinposeError(f"--tolerance must be > 0, got {args.tolerance}")
    require("onnxscript", "binpose export --onnx")  # torch.onnx's exporter: the export extra
    exported = export_onnx(args.checkpoint, args.onnx, tolerance=args.tolerance, opset=args.opset)
    info = exported.export
    check = info["check"]
    spec = exported.input_spec
    diffs = ", ".join(
        f"{name} {d:.2g}{' mm' if name == 'translation' else ''}"
        for name, d in check["max_abs_diff"].items()
    )
    worst = max(check["max_rel_diff"].values())
    print(
        f"exported {info['source']} ({exported.config.name}, fingerprint "
        f"{exported.fingerprint}) -> {exported.path} "
        f"({len(exported.model_bytes) / 2**20:.1f} MiB, opset {info['onnx_opset']})"
    )
    print(
        f"  input: (N, {spec.num_channels}, {spec.height}, {spec.width}) float32 "
        f"({spec.channels}); outputs: {', '.join(check['max_abs_diff'])}"
    )
    print(
        f"  check on a random batch of {check['batch']}: max |onnxruntime - torch| {diffs} "
        f"(relative {worst:.2g}, tolerance {check['tolerance']:g})"
    )
    return 0
