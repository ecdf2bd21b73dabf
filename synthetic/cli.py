"""``python -m synthetic``: render, generate, contact-sheet, benchmark.

Heavy libraries (open3d, OpenCV, torch, matplotlib) are imported inside the handlers so
that ``--help`` stays fast. User errors print ``error: <message>`` and exit with 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from binpose.errors import BinposeError
from synthetic.datasets import DATASETS, SAMPLERS
from synthetic.generate import GenerateSettings, generate_dataset, write_png
from synthetic.plots import contact_sheet
from synthetic.render import CubeRenderer
from synthetic.sampling import euler_xyz_to_rotmat, rotvec_to_rotmat, sample_euler_xyz
from synthetic.textures import TEXTURE_PALETTES, TEXTURE_STYLES

__all__ = ["build_parser", "main", "parse_rotation"]

DESCRIPTION = """\
The synthetic-cube benchmark of the rotation-representation paper, rebuilt: a CPU
renderer of the five-box object (open3d ray casting, Lambert + ambient shading, point
light with inverse-square falloff and shadows), its five datasets, and the runner that
trains and compares the 20 head/loss configurations.

  python -m synthetic render --rotation 30 45 60 --out cube.png
  python -m synthetic generate --dataset random --out data/cube-random
  python -m synthetic generate --dataset big-hole --out data/cube-big --scale 0.1 --size 64
  python -m synthetic benchmark --data data/cube-random --configs 1-20 --out results/random
"""

ROTATION_HELP = """\
the object's rotation (object -> world): 3 numbers = Euler angles in degrees, Blender XYZ
mode, R = Rz(c)·Ry(b)·Rx(a); 4 = quaternion x y z w; 9 = matrix, row-major. --as rotvec
reads 3 numbers as a rotation vector (axis times angle in degrees). Default: identity."""

PALETTE_HELP = """\
texture colours. reference: the reference's texture images (voronoi cyan to magenta,
strong cells of uniform random sRGB, monochrome lavender). random-hue: binpose's first
colours (voronoi random moderate hues, strong saturated random hues, monochrome warm
grey), those of every dataset made before this option"""


def parse_rotation(values: Sequence[float] | None, kind: str | None = None) -> np.ndarray:
    """A rotation matrix from the command line's numbers.

    Args:
        values: 3 (Euler XYZ degrees, or rotvec degrees with ``kind="rotvec"``), 4
            (quaternion x, y, z, w) or 9 (row-major matrix) numbers; None = identity.
        kind: ``euler``, ``rotvec``, ``quat`` or ``matrix``; None infers it from the count.

    Returns:
        (3, 3) float64 rotation.

    Raises:
        ValueError: wrong count, zero quaternion, or a matrix that is not a rotation.
    """

    if values is None:
        return np.eye(3)
    v = np.asarray(values, dtype=np.float64)
    kind = kind or {3: "euler", 4: "quat", 9: "matrix"}.get(len(v))
    expected = {"euler": 3, "rotvec": 3, "quat": 4, "matrix": 9}
    if kind not in expected or len(v) != expected[kind]:
        raise ValueError(
            f"--rotation got {len(v)} numbers{f' for --as {kind}' if kind else ''}; give 3 "
            "(Euler XYZ degrees or --as rotvec), 4 (quaternion x y z w) or 9 (matrix row-major)"
        )
    if kind == "euler":
        return euler_xyz_to_rotmat(np.radians(v))
    if kind == "rotvec":
        return rotvec_to_rotmat(np.radians(v))
    if kind == "quat":
        n = np.linalg.norm(v)
        if n < 1e-12:
            raise ValueError("--rotation: the quaternion is zero")
        x, y, z, w = v / n
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
    R = v.reshape(3, 3)
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
        raise ValueError(
            "--rotation: the 9 numbers are not a rotation matrix (RRᵀ ≠ I or det < 0): "
            f"{v.tolist()}"
        )
    return R


def _cmd_render(args: argparse.Namespace) -> int:
    R = parse_rotation(args.rotation, args.rotation_as)
    renderer = CubeRenderer(args.texture, args.size, antialias=args.antialias, palette=args.palette)
    path = write_png(args.out, renderer.render(R))
    print(f"wrote {path} ({args.size}x{args.size}, texture {args.texture}, palette {args.palette})")
    return 0


def _cmd_generate(args: argparse.Namespace) -> int:
    settings = GenerateSettings(
        dataset=args.dataset,
        scale=args.scale,
        size=args.size,
        seed=args.seed,
        sampler=args.sampler,
        antialias=args.antialias,
        texture_seed=args.texture_seed,
        palette=args.palette,
    )
    m = generate_dataset(args.out, settings, workers=args.workers, plot=not args.no_plot)
    sizes = m["sizes"]
    split_text = ", ".join(f"{k} {v}" for k, v in sizes.items())
    print(f"dataset {args.dataset} in {args.out}: {split_text}")
    paper = m["paper_zeta_deg"]
    print(
        f"ζ (median distance test -> train) = {m['zeta_deg']:.2f}°"
        + (f" (paper: {paper}°)" if paper else "")
    )
    if m["holes"]:
        h = m["holes"]
        print(
            f"hole check passed (φ = {h['phi_deg']}°): "
            f"nearest train {h['min_train_distance_deg']:.2f}°, "
            f"nearest val {h['min_val_distance_deg']:.2f}°, "
            f"farthest test {h['max_test_distance_deg']:.2f}°"
        )
    im = m["images"]
    rate = f" at {m['images_per_second']} img/s" if m["images_per_second"] else ""
    print(f"images: {im['rendered_now']} rendered{rate}, {im['already_present']} already present")
    return 0


def _cmd_contact_sheet(args: argparse.Namespace) -> int:
    rotations = sample_euler_xyz(np.random.default_rng(args.seed), args.columns)
    sheet = contact_sheet(rotations, size=args.size, antialias=args.antialias, palette=args.palette)
    path = write_png(args.out, sheet)
    print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m synthetic`` argument parser."""

    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = argparse.ArgumentParser(
        prog="python -m synthetic",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser(
        "render",
        help="render one image",
        formatter_class=fmt,
        description="Render the object under one rotation to a PNG.",
    )
    p.add_argument("--rotation", type=float, nargs="+", metavar="N", help=ROTATION_HELP)
    p.add_argument(
        "--as",
        dest="rotation_as",
        choices=("euler", "rotvec", "quat", "matrix"),
        help="how to read --rotation (default: from the count of numbers)",
    )
    p.add_argument("--texture", choices=TEXTURE_STYLES, default="voronoi", help="texture style")
    p.add_argument("--palette", choices=TEXTURE_PALETTES, default="reference", help=PALETTE_HELP)
    p.add_argument("--size", type=int, default=256, help="image width and height, pixels")
    p.add_argument("--antialias", type=int, default=1, help="k: k×k rays per pixel")
    p.add_argument("--out", required=True, help="PNG to write")
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser(
        "generate",
        help="generate one of the five datasets",
        formatter_class=fmt,
        description="Sample the rotations of a dataset (the reference's rules), "
        "check the hole property, compute ζ, write labels (one CSV per split: id + 9 "
        "numbers row-major), the distribution plot and the PNG images. Re-running "
        "with the same settings fills in what is missing. textured and monochrome "
        "reuse the random set's rotations exactly (same --seed and --scale).",
    )
    p.add_argument("--dataset", required=True, choices=list(DATASETS), help="which dataset")
    p.add_argument("--out", required=True, help="dataset folder (created)")
    p.add_argument(
        "--scale",
        type=float,
        default=1.0,
        help="factor on the 8000 / 2000 / 1000 train / val / test sizes",
    )
    p.add_argument("--size", type=int, default=256, help="image width and height, pixels")
    p.add_argument("--seed", type=int, default=0, help="rotation seed")
    p.add_argument(
        "--sampler",
        choices=SAMPLERS,
        default="euler",
        help="euler: the paper's uniform Euler angles; haar: uniform on SO(3)",
    )
    p.add_argument("--antialias", type=int, default=1, help="k: k×k rays per pixel")
    p.add_argument("--texture-seed", type=int, default=0, help="seed of the Voronoi texture")
    p.add_argument("--palette", choices=TEXTURE_PALETTES, default="reference", help=PALETTE_HELP)
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="rendering processes (default: 1 on up to 2 cores, else one per core)",
    )
    p.add_argument("--no-plot", action="store_true", help="skip distribution.png")
    p.set_defaults(func=_cmd_generate)

    p = sub.add_parser(
        "contact-sheet", help="a grid of renders across the textures", formatter_class=fmt
    )
    p.add_argument("--out", default="docs/cube-contact-sheet.png", help="PNG to write")
    p.add_argument("--columns", type=int, default=4, help="rotations (one per column)")
    p.add_argument("--seed", type=int, default=3, help="seed of the Euler-sampled rotations")
    p.add_argument("--size", type=int, default=256, help="tile size, pixels")
    p.add_argument("--antialias", type=int, default=2, help="k: k×k rays per pixel")
    p.add_argument("--palette", choices=TEXTURE_PALETTES, default="reference", help=PALETTE_HELP)
    p.set_defaults(func=_cmd_contact_sheet)

    try:
        from synthetic.runner import register
    except ModuleNotFoundError as exc:  # the runner is optional until it is built
        if exc.name != "synthetic.runner":
            raise
    else:
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (BinposeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; re-run the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
