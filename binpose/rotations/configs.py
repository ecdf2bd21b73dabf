"""The (representation, loss) configurations: the paper's table tab:implement and beyond.

Ids 1..20 are the paper's, in its order; 21..23 go beyond it. Every loss is the batch
mean of a per-sample loss; angles are in **radians**, L2 in the representation's units
(composite losses add them as the paper does, unweighted)::

    cfg = get_config(18)            # or get_config("18"), get_config("gs6d-ere")
    loss = cfg.loss(raw, R_gt)      # raw (N, dim), R_gt (N, 3, 3) -> scalar tensor

id  name              loss        per-sample loss (t = rep.encode(R_gt))
1   euler-ere         e_RE        e_RE(decode(raw), R_gt)
2   euler-l2          L2          ||raw - t||^2 on (alpha, beta, gamma)
3   euler_bin-ere     e_RE        e_RE of the circular-mean soft angles (argmax decode:
                                  of the plain mean over [0, 360) deg, the reference's)
4   euler_bin-ce      CE          sum over the three angles of CE(logits, class)
5   quat-ere          e_RE
6   quat-l2           L2          ||raw - q||^2, q sign-canonical (w >= 0)
7   aa3d-ere          e_RE
8   aa3d-l2           L2          ||raw - rotvec||^2
9   aa3d-etel2        e_TE+L2     e_TE(raw, rotvec) + (||raw|| - theta)^2
10  aa4d-ere          e_RE
11  aa4d-l2           L2          ||raw - (u, theta)||^2
12  aa4d-etel2        e_TE+L2     e_TE(raw[:3], u) + (raw[3] - theta)^2
13  aa_bin-cel2       CE+L2       CE(raw[3:], class) + ||raw[:3] - u||^2
14  aa_bin-ceete      CE+e_TE     CE(raw[3:], class) + e_TE(raw[:3], u)
15  stereo5d-ere      e_RE
16  stereo5d-l2l2     L2+L2       ||c1 - R[:, 0]||^2 + ||c2 - R[:, 1]||^2, (c1, c2): 5D -> 6D
17  stereo5d-eteete   e_TE+e_TE   e_TE(c1, R[:, 0]) + e_TE(c2, R[:, 1])
18  gs6d-ere          e_RE
19  gs6d-l2l2         L2+L2       ||raw[:3] - R[:, 0]||^2 + ||raw[3:] - R[:, 1]||^2
20  gs6d-eteete       e_TE+e_TE   e_TE(raw[:3], R[:, 0]) + e_TE(raw[3:], R[:, 1])
21  svd9d-ere         e_RE        e_RE of the SVD projection (Levinson et al. 2020)
22  svd9d-chordal     chordal L2  ||decode(raw) - R_gt||_F^2 (SVD-Train)
23  sym10d-ere        e_RE        (Peretroukhin et al. 2020)
24  binsym9d-l2       L2          ||raw - (z, vech(x x^T))||^2, the bin's pose class (c2z)

In the paper's axis-angle losses the axis target ``u`` is the unit axis and ``theta`` in
[0, pi]; at theta = 0 the axis is undefined (``e_z`` is used) and at theta = pi ``u`` and
``-u`` are the same rotation: the representation's discontinuity, kept as in the paper.

Importing this module does not import torch.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from binpose.rotations.representations import Representation, check_bin_decode, get_representation

if TYPE_CHECKING:
    import torch

__all__ = [
    "BEST_FIVE",
    "BEYOND",
    "CONFIGS",
    "PAPER",
    "SYMMETRIC",
    "RotationConfig",
    "get_config",
]

LossFn = Callable[[Representation, "torch.Tensor", "torch.Tensor"], "torch.Tensor"]


@dataclass(frozen=True)
class RotationConfig:
    """One (representation, loss) pair.

    Attributes:
        id: the paper's id (1..20) or a beyond id (21..).
        name: unique, filesystem-safe (``"gs6d-ere"``): run folders are named by it.
        representation_name: key of :data:`binpose.rotations.REPRESENTATIONS`.
        loss_label: the paper's loss column (``"e_RE"``, ``"L2+L2"``, ...).
        description: what the loss compares, one line.
        bin_decode: how a binned head's class logits become angles, ``"soft"`` or
            ``"argmax"`` (see :data:`binpose.rotations.representations.BIN_DECODES`); always
            ``"soft"`` for the other heads. Set it with :meth:`with_bin_decode`.
    """

    id: int
    name: str
    representation_name: str
    loss_label: str
    description: str
    per_sample: LossFn
    bin_decode: str = "soft"

    @property
    def representation(self) -> Representation:
        return get_representation(self.representation_name).with_bin_decode(self.bin_decode)

    @property
    def binned(self) -> bool:
        """Whether the head outputs class logits (ids 3, 4, 13, 14)."""
        return bool(get_representation(self.representation_name).binned)

    def with_bin_decode(self, mode: str) -> RotationConfig:
        """This config with its binned head decoding ``mode`` (``soft`` or ``argmax``);
        a head without class logits is returned unchanged (the flag does not apply).

        Raises:
            ValueError: an unknown mode.
        """
        import dataclasses

        check_bin_decode(mode)
        if not self.binned or mode == self.bin_decode:
            return self
        return dataclasses.replace(self, bin_decode=mode)

    def loss_per_sample(self, raw: torch.Tensor, R_gt: torch.Tensor) -> torch.Tensor:
        """The loss of each sample.

        Args:
            raw: (..., dim) raw network outputs.
            R_gt: (..., 3, 3) ground-truth rotations R_cam_obj (cast to raw's dtype and
                device; numpy accepted).

        Returns:
            (...) losses (radians for angle terms, see the module table).
        """
        import torch

        rep = self.representation
        if not isinstance(raw, torch.Tensor) or not raw.is_floating_point():
            raise ValueError(f"{self.name}: raw must be a floating-point tensor, got {type(raw)}")
        if raw.dim() < 1 or raw.shape[-1] != rep.dim:
            raise ValueError(
                f"{self.name}: raw must have shape (..., {rep.dim}), got {tuple(raw.shape)}"
            )
        R_gt = torch.as_tensor(R_gt).to(dtype=raw.dtype, device=raw.device)
        if tuple(R_gt.shape) != (*raw.shape[:-1], 3, 3):
            raise ValueError(
                f"{self.name}: R_gt must have shape {(*raw.shape[:-1], 3, 3)} to match raw "
                f"{tuple(raw.shape)}, got {tuple(R_gt.shape)}"
            )
        return self.per_sample(rep, raw, R_gt)

    def loss(self, raw: torch.Tensor, R_gt: torch.Tensor) -> torch.Tensor:
        """Batch mean of :meth:`loss_per_sample`: raw (N, dim), R_gt (N, 3, 3) -> scalar."""
        return self.loss_per_sample(raw, R_gt).mean()

    def __repr__(self) -> str:
        rep = self.representation.label
        decode = f", {self.bin_decode} decode" if self.binned else ""
        return f"<RotationConfig {self.id} {self.name!r}: {rep}, {self.loss_label}{decode}>"


# --- per-sample loss functions (rep, raw (..., dim), R_gt (..., 3, 3)) -> (...) -----------


def _ere(rep: Representation, raw: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    from binpose.rotations.losses import geodesic_angle

    return geodesic_angle(rep.decode_for_loss(raw), R)


def _l2(rep: Representation, raw: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    from binpose.rotations.losses import l2

    return l2(raw, rep.encode(R))


def _euler_bin_ce(rep: Any, raw: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    from binpose.rotations.losses import cross_entropy

    logits = raw.reshape(*raw.shape[:-1], 3, 360)
    return cross_entropy(logits, rep.classes(R)).sum(-1)


def _aa3d_ete_l2(rep: Representation, raw: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    from binpose.rotations._numerics import safe_norm
    from binpose.rotations.losses import vector_angle

    rotvec = rep.encode(R)
    return vector_angle(raw, rotvec) + (safe_norm(raw) - safe_norm(rotvec)) ** 2


def _aa4d_ete_l2(rep: Representation, raw: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    from binpose.rotations.losses import vector_angle

    t = rep.encode(R)
    return vector_angle(raw[..., :3], t[..., :3]) + (raw[..., 3] - t[..., 3]) ** 2


def _aa_bin_ce_l2(rep: Any, raw: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    from binpose.rotations.losses import cross_entropy, l2

    axis = rep.encode(R)[..., :3]
    return cross_entropy(raw[..., 3:], rep.classes(R)) + l2(raw[..., :3], axis)


def _aa_bin_ce_ete(rep: Any, raw: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    from binpose.rotations.losses import cross_entropy, vector_angle

    axis = rep.encode(R)[..., :3]
    return cross_entropy(raw[..., 3:], rep.classes(R)) + vector_angle(raw[..., :3], axis)


def _stereo_l2l2(rep: Representation, raw: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    from binpose.rotations.conversions import stereo5d_to_gs6d
    from binpose.rotations.losses import l2

    c = stereo5d_to_gs6d(raw)
    return l2(c[..., :3], R[..., :, 0]) + l2(c[..., 3:], R[..., :, 1])


def _stereo_ete_ete(rep: Representation, raw: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    from binpose.rotations.conversions import stereo5d_columns
    from binpose.rotations.losses import vector_angle

    c1, c2 = stereo5d_columns(raw)  # positive multiples of the 6D columns: same angles
    return vector_angle(c1, R[..., :, 0]) + vector_angle(c2, R[..., :, 1])


def _gs6d_l2l2(rep: Representation, raw: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    from binpose.rotations.losses import l2

    return l2(raw[..., :3], R[..., :, 0]) + l2(raw[..., 3:], R[..., :, 1])


def _gs6d_ete_ete(rep: Representation, raw: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    from binpose.rotations.losses import vector_angle

    return vector_angle(raw[..., :3], R[..., :, 0]) + vector_angle(raw[..., 3:], R[..., :, 1])


def _chordal(rep: Representation, raw: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    from binpose.rotations.losses import chordal_sq

    return chordal_sq(rep.decode_for_loss(raw), R)


_TABLE: tuple[tuple[int, str, str, str, str, LossFn], ...] = (
    (1, "euler-ere", "euler", "e_RE", "geodesic angle of the decoded rotation", _ere),
    (2, "euler-l2", "euler", "L2", "L2 on the three angles", _l2),
    (3, "euler_bin-ere", "euler_bin", "e_RE", "geodesic angle, circular-mean angles", _ere),
    (4, "euler_bin-ce", "euler_bin", "CE", "sum of the CE of the three angles", _euler_bin_ce),
    (5, "quat-ere", "quat", "e_RE", "geodesic angle of the decoded rotation", _ere),
    (6, "quat-l2", "quat", "L2", "L2 on the quaternion (target w >= 0)", _l2),
    (7, "aa3d-ere", "aa3d", "e_RE", "geodesic angle of the decoded rotation", _ere),
    (8, "aa3d-l2", "aa3d", "L2", "L2 on the rotation vector", _l2),
    (9, "aa3d-etel2", "aa3d", "e_TE+L2", "e_TE on the axis + L2 on its norm", _aa3d_ete_l2),
    (10, "aa4d-ere", "aa4d", "e_RE", "geodesic angle of the decoded rotation", _ere),
    (11, "aa4d-l2", "aa4d", "L2", "L2 on (axis, angle)", _l2),
    (12, "aa4d-etel2", "aa4d", "e_TE+L2", "e_TE on the axis + L2 on the angle", _aa4d_ete_l2),
    (13, "aa_bin-cel2", "aa_bin", "CE+L2", "CE on the angle bin + L2 on the axis", _aa_bin_ce_l2),
    (
        14,
        "aa_bin-ceete",
        "aa_bin",
        "CE+e_TE",
        "CE on the angle bin + e_TE on the axis",
        _aa_bin_ce_ete,
    ),
    (15, "stereo5d-ere", "stereo5d", "e_RE", "geodesic angle of the decoded rotation", _ere),
    (16, "stereo5d-l2l2", "stereo5d", "L2+L2", "L2 on the two 6D columns", _stereo_l2l2),
    (
        17,
        "stereo5d-eteete",
        "stereo5d",
        "e_TE+e_TE",
        "e_TE on the two 6D columns",
        _stereo_ete_ete,
    ),
    (18, "gs6d-ere", "gs6d", "e_RE", "geodesic angle of the decoded rotation", _ere),
    (19, "gs6d-l2l2", "gs6d", "L2+L2", "L2 on the two column vectors", _gs6d_l2l2),
    (20, "gs6d-eteete", "gs6d", "e_TE+e_TE", "e_TE on the two column vectors", _gs6d_ete_ete),
    (21, "svd9d-ere", "svd9d", "e_RE", "geodesic angle of the SVD projection", _ere),
    (22, "svd9d-chordal", "svd9d", "chordal L2", "squared Frobenius distance to R_gt", _chordal),
    (23, "sym10d-ere", "sym10d", "e_RE", "geodesic angle of the decoded rotation", _ere),
    (24, "binsym9d-l2", "binsym9d", "L2", "L2 on (z, vech(x x^T)): the bin's pose class", _l2),
)

CONFIGS: dict[int, RotationConfig] = {
    row[0]: RotationConfig(
        id=row[0],
        name=row[1],
        representation_name=row[2],
        loss_label=row[3],
        description=row[4],
        per_sample=row[5],
    )
    for row in _TABLE
}
"""Every configuration by id: 1..20 the paper's table tab:implement, 21.. beyond."""

PAPER: tuple[int, ...] = tuple(range(1, 21))
"""The paper's ids."""

BEST_FIVE: tuple[int, ...] = (11, 15, 18, 19, 20)
"""The five best of the paper's synthetic experiments, evaluated on the bins."""

BEYOND: tuple[int, ...] = (21, 22, 23)
"""svd9d e_RE, svd9d chordal L2, sym10d e_RE."""

SYMMETRIC: tuple[int, ...] = (24,)
"""Heads for 2-fold-symmetric objects only (the bins): binsym9d L2 (the bin's pose class,
continuous); not part of the cube benchmark, whose cube has no symmetry."""

_BY_NAME = {cfg.name: cfg for cfg in CONFIGS.values()}


def get_config(key: int | str | RotationConfig) -> RotationConfig:
    """The configuration with id ``key`` (int or digits, e.g. ``"18"``) or name.

    Raises:
        ValueError: for an unknown id or name, listing the valid ones.
    """
    if isinstance(key, RotationConfig):
        return key
    if not isinstance(key, bool):
        if isinstance(key, int) and key in CONFIGS:
            return CONFIGS[key]
        if isinstance(key, str):
            k = key.strip()
            if k.isdigit() and int(k) in CONFIGS:
                return CONFIGS[int(k)]
            if k.lower() in _BY_NAME:
                return _BY_NAME[k.lower()]
    valid = ", ".join(f"{c.id} ({c.name})" for c in CONFIGS.values())
    raise ValueError(f"unknown rotation config {key!r}; valid ids/names: {valid}")
