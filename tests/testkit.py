"""Shared test helpers: poses, the grey bin box, a binary STL writer, tiny checkpoints.

Importable from every test folder (``pythonpath = ["tests"]`` in pyproject's pytest
options). A uniquely named module rather than a conftest.py, whose name collides across
test folders. Units: mm, camera frame (x right, y down, z forward); ``T`` is a (4, 4)
``T_cam_bin`` (bin -> camera).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from binpose.scans.stl import box_corners

if TYPE_CHECKING:
    from data_tools.simulator.dataset import SimulationSummary

# the bin box (mm, bin frame) the simulator's grey box and the tests' scenes use
GREY_BOX = (np.array([-300.0, -200.0, -42.0]), np.array([300.0, 200.0, 68.0]))


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """Run the block with one torch CPU thread (tiny networks: faster, reproducible)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def rot(axis: str, deg: float) -> np.ndarray:
    """(3, 3) rotation by ``deg`` degrees about the ``"x"``, ``"y"`` or ``"z"`` axis."""
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def bin_pose(
    yaw_deg: float, tilt_deg: float = 12.0, t: Sequence[float] = (15.0, -10.0, 1200.0)
) -> np.ndarray:
    """(4, 4) T_cam_bin: a bin facing the camera (its z towards it), yawed by ``yaw_deg``
    and tilted by ``tilt_deg`` degrees, its origin at ``t`` mm."""
    T = np.eye(4)
    T[:3, :3] = rot("x", 180.0 + tilt_deg) @ rot("z", yaw_deg)
    T[:3, 3] = t
    return T


def corners_for(T: np.ndarray, bounds: tuple[np.ndarray, np.ndarray] = GREY_BOX) -> np.ndarray:
    """(8, 3) camera-frame corners (mm) of the box ``bounds`` mapped by T (any handedness)."""
    return box_corners(*bounds) @ T[:3, :3].T + T[:3, 3]


def write_binary_stl(path: Path, lo: np.ndarray, hi: np.ndarray) -> None:
    """A closed box ``lo``..``hi`` (mm) as a binary STL of 12 triangles."""
    c = box_corners(lo, hi)
    faces = [
        (0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
        (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3),
    ]  # fmt: skip
    rec = np.zeros(len(faces), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = c[np.array(faces)]
    with open(path, "wb") as fh:
        fh.write(b"binpose test box".ljust(80, b" "))
        fh.write(np.uint32(len(faces)).tobytes())
        fh.write(rec.tobytes())


def simulate_root(
    root: Path,
    scenes: int,
    scans_per_scene: int,
    size: tuple[int, int],
    seed: int,
    **settings: Any,
) -> SimulationSummary:
    """A simulated root at ``size`` = (width, height) px, by default of real-like scans
    (no synthetic scenes, no left-handed or failed annotations) and without a progress bar;
    ``settings`` are further ``data_tools.simulator.simulate_dataset`` arguments (they win
    over those defaults). Returns its summary (``.root`` is ``root``)."""
    from data_tools.simulator import simulate_dataset

    options: dict[str, Any] = {
        "synthetic_share": 0.0,
        "left_handed_share": 0.0,
        "bad_share": 0.0,
        "progress": False,
    }
    options.update(settings)
    width, height = size
    return simulate_dataset(
        root, scenes=scenes, scans_per_scene=scans_per_scene, width=width, height=height,
        seed=seed, **options,
    )  # fmt: skip


def save_tiny_checkpoint(
    path: Path,
    config_id: int,
    *,
    seed: int = 0,
    channels: str = "xyzi",
    mean: Sequence[float] = (0.0, 0.0, 1200.0, 0.4),
    std: Sequence[float] = (250.0, 200.0, 300.0, 0.25),
    t_std: Sequence[float] = (100.0, 100.0, 200.0),
    metrics: dict[str, Any] | None = None,
    meta: dict[str, Any] | None = None,
) -> Path:
    """An untrained (seeded) ResNet18 for 32 x 24 input saved with binpose's checkpoint API.

    Args:
        path: the checkpoint file to write (folders are created).
        config_id: the rotation configuration (``binpose.rotations.get_config``).
        seed: torch seed of the random initialisation.
        channels: input channels (``"xyzi"``, ``"xyz"``, ...); ``mean``/``std`` are cut to them.
        mean, std: input normalisation per channel (mm for x, y, z; intensity in [0, 1]).
        t_std: translation normalisation (mm); the mean is (0, 0, 1200) mm.
        metrics, meta: stored as given.

    Returns:
        ``path``.
    """
    import torch

    from binpose.checkpoint import save_checkpoint
    from binpose.data import InputSpec
    from binpose.data.spec import CHANNEL_SETS
    from binpose.model import build_model
    from binpose.rotations import get_config
    from binpose.symmetry import BIN_SYMMETRY

    cfg = get_config(config_id)
    n = len(CHANNEL_SETS[channels])  # "xyzn" is six channels
    spec = InputSpec(32, 24, channels, mean=tuple(mean[:n]), std=tuple(std[:n]))
    torch.manual_seed(seed)
    model = build_model(cfg, n, t_mean=[0.0, 0.0, 1200.0], t_std=list(t_std))
    return save_checkpoint(
        path,
        model.eval(),
        config=cfg,
        input_spec=spec,
        symmetry=BIN_SYMMETRY,
        metrics=metrics if metrics is not None else {},
        meta=meta if meta is not None else {},
    )
