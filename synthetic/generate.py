"""``python -m synthetic generate``: sample, check, render and write one dataset.

Deterministic for a seed (rotations, texture and renderer are), and resumable: the
manifest records the settings; a re-run with the same settings recomputes the (cheap)
rotations, rewrites the labels, skips every image already present and complete (PNG
header and end chunk checked), and renders only the missing ones; a folder made with
other settings is refused (a manifest from before the ``palette`` setting counts as
``random-hue``, the colours it was made with). Images are written atomically, so an
interrupted run never leaves a half-written PNG under its final name.
With ``workers`` > 1 rendering runs in that many processes, each with a single-threaded
renderer; with 1, in this process with open3d casting rays on all cores. The default
(:func:`default_workers`) is one process on machines of up to 2 cores, where two processes
measured no faster (docs/bench/renderer.md), and one per core on bigger ones.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from binpose._deps import import_cv2
from binpose.io_utils import atomic_path
from synthetic.datasets import (
    PAPER_ZETA_DEG,
    SPLITS,
    check_holes,
    get_dataset,
    sample_dataset,
    split_sizes,
    zeta_deg,
)
from synthetic.render import CubeRenderer
from synthetic.storage import (
    MANIFEST,
    DatasetFormatError,
    image_path,
    png_is_valid,
    read_settings,
    write_labels,
    write_manifest,
)
from synthetic.textures import check_palette

__all__ = ["GenerateSettings", "default_workers", "generate_dataset", "write_png"]

GENERATOR_VERSION = 1


@dataclass(frozen=True)
class GenerateSettings:
    """Everything that determines a dataset's content (recorded in the manifest).

    Attributes:
        dataset: dataset name (``random``, ``big-hole``, ``many-holes``, ``textured``,
            ``monochrome``).
        scale: factor on the 8000 / 2000 / 1000 split sizes.
        size: image width and height in pixels.
        seed: rotation seed.
        sampler: ``euler`` (the paper's) or ``haar``.
        antialias: k×k rays per pixel.
        texture_seed: seed of the Voronoi texture.
        palette: texture colours, ``reference`` (the reference's) or ``random-hue``
            (binpose's first, which every dataset made before this setting has).
    """

    dataset: str = "random"
    scale: float = 1.0
    size: int = 256
    seed: int = 0
    sampler: str = "euler"
    antialias: int = 1
    texture_seed: int = 0
    palette: str = "reference"


def write_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 RGB image as PNG, atomically."""

    cv2 = import_cv2()
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(rgb[..., ::-1])):
            raise OSError(f"{path}: OpenCV could not write the PNG")
    return Path(path)


def default_workers() -> int:
    """Rendering processes by default: 1 on up to 2 cores, else one per core."""
    cores = os.cpu_count() or 1
    return 1 if cores <= 2 else cores


# --- worker processes --------------------------------------------------------------------

_WORKER_RENDERER: Any = None


def _worker_init(
    texture: str, size: int, antialias: int, texture_seed: int, palette: str, threads: int
):
    global _WORKER_RENDERER

    _WORKER_RENDERER = CubeRenderer(
        texture,
        size,
        antialias=antialias,
        texture_seed=texture_seed,
        palette=palette,
        nthreads=threads,
    )


def _worker_render(jobs: Sequence[tuple[str, np.ndarray]]) -> int:
    for path, R in jobs:
        write_png(path, _WORKER_RENDERER.render(R))
    return len(jobs)


def _chunks(items: Sequence, n: int) -> Iterable[Sequence]:
    for i in range(0, len(items), n):
        yield items[i : i + n]


def _render_all(
    jobs: list[tuple[str, np.ndarray]],
    settings: GenerateSettings,
    texture: str,
    workers: int,
    progress: bool,
) -> None:
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), unit="img", desc=f"render {settings.dataset}", disable=not progress)
    init_args = (
        texture,
        settings.size,
        settings.antialias,
        settings.texture_seed,
        settings.palette,
    )
    try:
        if workers <= 1 or len(jobs) < 64:
            _worker_init(*init_args, 0)
            for chunk in _chunks(jobs, 32):
                bar.update(_worker_render(chunk))
            return
        import multiprocessing as mp

        # spawn, not fork: open3d's thread pool does not survive a fork.
        with ProcessPoolExecutor(
            max_workers=workers,
            mp_context=mp.get_context("spawn"),
            initializer=_worker_init,
            initargs=(*init_args, 1),
        ) as pool:
            for n in pool.map(_worker_render, _chunks(jobs, 16)):
                bar.update(n)
    finally:
        bar.close()


def _check_existing(out: Path, settings: GenerateSettings) -> None:
    manifest = out / MANIFEST
    if manifest.is_file():
        old = read_settings(out)
        new = asdict(settings)
        diff = {k: (old.get(k), v) for k, v in new.items() if old.get(k) != v}
        if diff:
            desc = ", ".join(f"{k}: {a!r} there, {b!r} asked" for k, (a, b) in diff.items())
            hint = (
                f" (or --palette {old['palette']} to complete it)"
                if set(diff) == {"palette"}
                else ""
            )
            raise DatasetFormatError(
                f"{out}: holds a dataset made with other settings ({desc}); "
                f"choose another --out or delete that folder{hint}"
            )
    elif out.exists() and any(out.iterdir()):
        raise DatasetFormatError(
            f"{out}: folder is not empty and has no {MANIFEST}; choose an empty or new folder"
        )


def generate_dataset(
    out: str | Path,
    settings: GenerateSettings,
    workers: int | None = None,
    progress: bool = True,
    plot: bool = True,
) -> dict[str, Any]:
    """Generate (or complete) one dataset under ``out``.

    Args:
        out: the dataset folder (created; see :mod:`synthetic.storage` for the layout).
        settings: what to generate.
        workers: rendering processes (default: :func:`default_workers`).
        progress: show a progress bar.
        plot: write ``distribution.png``.

    Returns:
        The manifest written to ``out/dataset.json`` (settings, sizes, ζ, hole check,
        image counts, timing).

    Raises:
        DatasetFormatError: ``out`` holds something else (another dataset's settings, or
            unrelated files).
        ValueError: invalid settings.
    """
    spec = get_dataset(settings.dataset)
    if settings.size < 8:
        raise ValueError(f"size must be at least 8 pixels, got {settings.size}")
    check_palette(settings.palette)
    out = Path(out)
    _check_existing(out, settings)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()

    sizes = split_sizes(settings.scale)
    rotations = sample_dataset(spec, sizes, seed=settings.seed, sampler=settings.sampler)
    hole_check = check_holes(rotations, spec)
    zeta = zeta_deg(rotations)
    source = get_dataset(spec.rotation_source)
    manifest: dict[str, Any] = {
        "generator": "synthetic",
        "generator_version": GENERATOR_VERSION,
        "settings": asdict(settings),
        "texture": spec.texture,
        "rotations_of": spec.rotation_source,
        "sizes": sizes,
        "holes": None
        if source.centres is None
        else {
            "phi_deg": source.phi_deg,
            "centres_row_major": np.round(source.centres.reshape(-1, 9), 12).tolist(),
            **hole_check,
        },
        "zeta_deg": zeta,
        "paper_zeta_deg": PAPER_ZETA_DEG[spec.name] if settings.sampler == "euler" else None,
        "status": "rendering",
    }
    for split in SPLITS:
        write_labels(out / f"{split}.csv", rotations[split])
    write_manifest(out, manifest)
    if plot:
        from synthetic.plots import plot_distribution

        plot_distribution(
            rotations,
            out / "distribution.png",
            title=f"{spec.name}: R·(1,0,0), ζ = {zeta:.1f}°",
            centres=source.centres,
        )

    jobs, present = [], 0
    for split in SPLITS:
        for i, R in enumerate(rotations[split]):
            path = image_path(out, split, i)
            if png_is_valid(path, settings.size, settings.size):
                present += 1
            else:
                jobs.append((str(path), R))
    for split in SPLITS:
        (out / split).mkdir(exist_ok=True)
    workers = default_workers() if workers is None else workers
    t0 = time.perf_counter()
    if jobs:
        _render_all(jobs, settings, spec.texture, workers, progress)
    render_s = time.perf_counter() - t0

    manifest.update(
        status="complete",
        images={
            "total": sum(sizes.values()),
            "rendered_now": len(jobs),
            "already_present": present,
        },
        render_seconds=round(render_s, 3),
        images_per_second=round(len(jobs) / render_s, 2) if jobs and render_s > 0 else None,
        total_seconds=round(time.perf_counter() - started, 3),
        workers=workers,
    )
    write_manifest(out, manifest)
    return manifest
