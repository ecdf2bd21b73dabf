"""The registry of rotation representations: what the network head outputs and how it
becomes a rotation.

Each representation is one small object::

    rep = get_representation("gs6d")
    rep.name, rep.label, rep.dim      # "gs6d", "GS 6D", 6
    R = rep.decode(raw)               # (..., dim) -> (..., 3, 3) proper rotations
    target = rep.encode(R)            # (..., 3, 3) -> (..., dim) training target
    rep.confidence(raw)               # (...) or None
    rep.with_bin_decode("argmax")     # the binned ones: the reference's decoding

``decode`` returns a proper rotation (det +1, orthonormal to float precision) for every
finite raw output, degenerate ones included (zeros, huge, tiny values); it is
differentiable with finite gradients. NaN input stays NaN (a diverged network must be
seen). For the regression representations ``decode(encode(R)) == R`` to float
precision; for the binned ones see :class:`EulerBin` and :class:`AxisAngleBin`.

Importing this module does not import torch (the CLI lists representations and
configs in its ``--help``); the tensor code lives in :mod:`.conversions`,
:mod:`.binning` and :mod:`.losses`, imported on first use (the module-level names
``torch``, ``C``, ``binning`` and ``_numerics`` are :func:`binpose._lazy.lazy_module`
stand-ins).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from binpose._lazy import lazy_module

if TYPE_CHECKING:
    import torch

    from binpose.rotations import _numerics, binning
    from binpose.rotations import conversions as C
else:  # loaded on first use (binpose._lazy): importing this module stays free of torch
    torch = lazy_module("torch")
    C = lazy_module("binpose.rotations.conversions")
    binning = lazy_module("binpose.rotations.binning")
    _numerics = lazy_module("binpose.rotations._numerics")

__all__ = [
    "BIN_DECODES",
    "REPRESENTATIONS",
    "AxisAngle3D",
    "AxisAngle4D",
    "AxisAngleBin",
    "BinSym9D",
    "Euler",
    "EulerBin",
    "GramSchmidt6D",
    "Quaternion",
    "Representation",
    "Stereo5D",
    "Svd9D",
    "Sym10D",
    "get_representation",
]


BIN_DECODES: tuple[str, ...] = ("soft", "argmax")
"""How a binned head (Euler bin, A-A bin) turns its class logits into angles:

- ``soft`` (binpose's default): the softmax-weighted circular mean of the bin centres for
  the Euler angles (no seam at +-180 deg), the weighted mean for the axis-angle angle; the
  same in training (config 3's e_RE) and at test time;
- ``argmax``: the rotation paper's public code: the most likely class at test time, and
  config 3 trained through the plain weighted mean of the Euler bins' centres over
  [0, 360) deg (:meth:`binpose.rotations.binning.AngleBins.linear_angle`).
"""


def check_bin_decode(mode: str) -> str:
    """``mode`` if it is one of :data:`BIN_DECODES`, else a ValueError naming them."""
    if mode not in BIN_DECODES:
        raise ValueError(f"bin decode must be one of {', '.join(BIN_DECODES)}; got {mode!r}")
    return mode


def _tensor(x: Any, name: str) -> torch.Tensor:
    if not isinstance(x, torch.Tensor):
        x = torch.as_tensor(x)
    if not x.is_floating_point():
        raise ValueError(f"{name} must hold floating-point values, got {x.dtype}")
    return x


class Representation:
    """Base class: a rotation representation of the paper (or beyond it).

    Attributes:
        name: registry key, lower case (``"gs6d"``).
        label: the paper's table name (``"GS 6D"``).
        dim: size of the raw network output.
        continuous: continuous in the sense of Zhou et al. 2019 (a continuous map from
            SO(3) to the representation exists), which the paper tests.
        binned: part of the output are class logits.
    """

    name: str = ""
    label: str = ""
    dim: int = 0
    continuous: bool = False
    binned: bool = False
    symmetric: str | None = None
    """The name of the symmetry group it is invariant under (``"c2z"``), or None: such a
    representation encodes a pose *class*, and ``decode(encode(R))`` is ``R`` or one of its
    symmetric twins."""

    def decode(self, raw: torch.Tensor) -> torch.Tensor:
        """Raw network output (..., dim) -> (..., 3, 3) proper rotations R_cam_obj."""
        raw = _tensor(raw, f"{self.name} raw output")
        if raw.dim() < 1 or raw.shape[-1] != self.dim:
            raise ValueError(
                f"{self.name} decodes (..., {self.dim}) raw outputs, got {tuple(raw.shape)}"
            )
        return self._decode(raw)

    def encode(self, R: torch.Tensor) -> torch.Tensor:
        """(..., 3, 3) rotations -> (..., dim) training target (see the class docstring)."""
        R = _tensor(R, "R")
        if R.dim() < 2 or tuple(R.shape[-2:]) != (3, 3):
            raise ValueError(f"{self.name}.encode expects (..., 3, 3) rotations, got {R.shape}")
        return self._encode(R)

    def confidence(self, raw: torch.Tensor) -> torch.Tensor | None:
        """(...) a confidence per raw output (higher: more certain), or None."""
        return None

    bin_decode: str = "soft"
    """How class logits become angles (:data:`BIN_DECODES`); only binned ones differ."""

    def decode_for_loss(self, raw: torch.Tensor) -> torch.Tensor:
        """The rotation a decoding loss (e_RE, chordal) compares: :meth:`decode`, except for
        a binned head's ``argmax`` decoding, which is not differentiable and trains through
        the reference's soft decoding instead."""
        return self.decode(raw)

    def with_bin_decode(self, mode: str) -> Representation:
        """This representation decoding class logits the ``mode`` way (see
        :data:`BIN_DECODES`); a representation without class logits is returned as is."""
        check_bin_decode(mode)
        if not self.binned or mode == self.bin_decode:
            return self
        return _BIN_VARIANTS[(self.name, mode)]

    def _decode(self, raw: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def _encode(self, R: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def __repr__(self) -> str:
        decode = f", {self.bin_decode} decode" if self.binned else ""
        return f"<{type(self).__name__} {self.name!r} ({self.label}, dim {self.dim}{decode})>"


class Euler(Representation):
    """Euler angles ``(alpha, beta, gamma)`` in radians, ``R = Z(alpha) Y(beta) X(gamma)``.

    The paper's eq. euler2matrix (intrinsic ZYX). ``encode`` gives alpha, gamma in
    [-pi, pi] and beta in [-pi/2, pi/2] (gamma = 0 at gimbal lock); ``decode`` accepts any
    angles. Discontinuous: the L2 target jumps where an angle wraps.
    """

    name, label, dim = "euler", "Euler", 3

    def _decode(self, raw: torch.Tensor) -> torch.Tensor:
        return C.euler_zyx_to_rotmat(raw)

    def _encode(self, R: torch.Tensor) -> torch.Tensor:
        return C.rotmat_to_euler_zyx(R)


class EulerBin(Representation):
    """Euler angles as classes: 3 x 360 logits (alpha's 360 first, then beta, gamma).

    Class ``k`` of an angle is the 1-degree bin ``[-180 + k, -179 + k)`` degrees, taken
    modulo 360 (see :data:`binpose.rotations.binning.EULER_BINS`); beta in [-90, 90] uses
    classes 90..270.

    - ``classes(R)``: (..., 3) int64 class indices of ``rotmat_to_euler_zyx(R)``.
    - ``encode(R)``: (..., 1080) the three one-hot distributions (the CE target), in the
      layout of the raw output. It is a target, not logits: ``decode(encode(R))`` is not a
      round trip (softmax of a one-hot is nearly uniform); ``decode(50 * encode(R))``
      returns R to within half a bin per angle.
    - ``decode(raw)``: softmax per angle, circular mean of the bin centres (angles wrap),
      then eq. euler2matrix. Used where the loss needs a rotation (config 3).
    - ``EulerBin("argmax")`` (``with_bin_decode("argmax")``): ``decode`` takes each
      angle's most likely class centre, ``decode_for_loss`` the plain weighted mean of the
      centres over [0, 360) deg (the reference's config 3).
    """

    name, label, dim, binned = "euler_bin", "Euler bin", 1080, True

    def __init__(self, bin_decode: str = "soft") -> None:
        self.bin_decode = check_bin_decode(bin_decode)

    def angles(self, raw: torch.Tensor) -> torch.Tensor:
        """(..., 1080) logits -> (..., 3) angles ``(alpha, beta, gamma)``, radians: soft
        (circular mean) or the argmax class centres, as :attr:`bin_decode` says."""
        logits = raw.reshape(*raw.shape[:-1], 3, 360)
        if self.bin_decode == "argmax":
            return binning.EULER_BINS.argmax_angle(logits)
        return binning.EULER_BINS.soft_angle(logits)

    def decode_for_loss(self, raw: torch.Tensor) -> torch.Tensor:
        """Soft: :meth:`decode`; argmax: the reference's linear mean over [0, 360) deg."""
        if self.bin_decode != "argmax":
            return self.decode(raw)
        raw = _tensor(raw, f"{self.name} raw output")
        logits = raw.reshape(*raw.shape[:-1], 3, 360)
        return C.euler_zyx_to_rotmat(binning.EULER_BINS.linear_angle(logits))

    def classes(self, R: torch.Tensor) -> torch.Tensor:
        """(..., 3, 3) rotations -> (..., 3) int64 classes of (alpha, beta, gamma)."""
        return binning.EULER_BINS.classes(C.rotmat_to_euler_zyx(_tensor(R, "R")))

    def _decode(self, raw: torch.Tensor) -> torch.Tensor:
        return C.euler_zyx_to_rotmat(self.angles(raw))

    def _encode(self, R: torch.Tensor) -> torch.Tensor:
        one_hot = binning.EULER_BINS.one_hot(C.rotmat_to_euler_zyx(R))  # (..., 3, 360)
        return one_hot.reshape(*R.shape[:-2], 1080)


class Quaternion(Representation):
    """Unit quaternion (x, y, z, w); ``decode`` normalises any non-zero output.

    ``encode`` is sign-canonical (``w >= 0``), so the paper's plain L2 (config 6) has one
    target per rotation; ``q`` and ``-q`` decode to the same rotation. The target jumps
    from ``q`` to ``-q`` at 180 deg (w = 0): the discontinuity the paper discusses.
    """

    name, label, dim = "quat", "Quaternion", 4

    def _decode(self, raw: torch.Tensor) -> torch.Tensor:
        return C.quat_to_rotmat(raw)

    def _encode(self, R: torch.Tensor) -> torch.Tensor:
        return C.rotmat_to_quat(R)


class AxisAngle3D(Representation):
    """The rotation vector (axis times angle, radians); ``encode`` has norm in [0, pi]."""

    name, label, dim = "aa3d", "A-A 3D", 3

    def _decode(self, raw: torch.Tensor) -> torch.Tensor:
        return C.rotvec_to_rotmat(raw)

    def _encode(self, R: torch.Tensor) -> torch.Tensor:
        return C.rotmat_to_rotvec(R)


class AxisAngle4D(Representation):
    """Axis (3, any length, normalised in ``decode``) and a separate angle (1, radians).

    The angle output is used as is (unbounded, 2 pi-periodic in ``decode``), as in the
    paper. A bounded map such as ``pi * sigmoid`` was considered and not taken: it makes
    the L2 target at 0 and pi unreachable, and bin poses sit near pi (the bin faces the
    scanner). ``encode`` gives the unit axis and the angle in [0, pi] (``e_z`` for the
    identity, which has no axis).
    """

    name, label, dim = "aa4d", "A-A 4D", 4

    def _decode(self, raw: torch.Tensor) -> torch.Tensor:
        return C.axisangle_to_rotmat(raw[..., :3], raw[..., 3])

    def _encode(self, R: torch.Tensor) -> torch.Tensor:
        axis, angle = C.rotmat_to_axisangle(R)
        return torch.cat((axis, angle[..., None]), dim=-1)


class AxisAngleBin(Representation):
    """Axis (3 outputs) and the angle as 180 classes of 1 degree over [0, 180].

    Class ``k`` is ``[k, k + 1)`` degrees (180 itself in class 179; see
    :data:`binpose.rotations.binning.AA_BINS`).

    - ``classes(R)``: (...) int64 angle classes.
    - ``encode(R)``: (..., 183) the unit axis followed by the one-hot angle distribution;
      a target, not logits (``decode(cat(axis, 50 * one_hot))`` returns R to within half a
      degree).
    - ``decode(raw)``: the normalised axis and the softmax-weighted mean of the bin centres.
    - ``AxisAngleBin("argmax")``: the angle is the most likely class's centre (the
      reference's test-time decoding); its losses (configs 13, 14) use no decoding.
    """

    name, label, dim, binned = "aa_bin", "A-A bin", 183, True

    def __init__(self, bin_decode: str = "soft") -> None:
        self.bin_decode = check_bin_decode(bin_decode)

    def angle(self, raw: torch.Tensor) -> torch.Tensor:
        """(..., 183) raw -> (...) angle in radians: soft or argmax (:attr:`bin_decode`)."""
        if self.bin_decode == "argmax":
            return binning.AA_BINS.argmax_angle(raw[..., 3:])
        return binning.AA_BINS.soft_angle(raw[..., 3:])

    def decode_for_loss(self, raw: torch.Tensor) -> torch.Tensor:
        """The soft decoding in either mode (argmax has no gradient; the angle bins are
        linear, so the soft mean is the reference's too). Configs 13 and 14 do not decode
        in their losses; this serves a decoding loss on this representation."""
        raw = _tensor(raw, f"{self.name} raw output")
        return C.axisangle_to_rotmat(raw[..., :3], binning.AA_BINS.soft_angle(raw[..., 3:]))

    def classes(self, R: torch.Tensor) -> torch.Tensor:
        """(..., 3, 3) rotations -> (...) int64 angle classes."""
        return binning.AA_BINS.classes(C.rotmat_to_axisangle(_tensor(R, "R"))[1])

    def _decode(self, raw: torch.Tensor) -> torch.Tensor:
        return C.axisangle_to_rotmat(raw[..., :3], self.angle(raw))

    def _encode(self, R: torch.Tensor) -> torch.Tensor:
        axis, angle = C.rotmat_to_axisangle(R)
        return torch.cat((axis, binning.AA_BINS.one_hot(angle)), dim=-1)


class Stereo5D(Representation):
    """5D stereographic projection of the GS 6D vector (Zhou et al. 2019, official code).

    ``(R11, R21, P(R31, R12, R22, R32) / s)`` with the official constant scaling
    ``s = (sqrt2 + 1, sqrt2 + 1, sqrt2)``; see :func:`.conversions.rotmat_to_stereo5d`.
    """

    name, label, dim, continuous = "stereo5d", "Stereo 5D", 5, True

    def _decode(self, raw: torch.Tensor) -> torch.Tensor:
        return C.stereo5d_to_rotmat(raw)

    def _encode(self, R: torch.Tensor) -> torch.Tensor:
        return C.rotmat_to_stereo5d(R)


class GramSchmidt6D(Representation):
    """The first two columns of R, decoded by Gram-Schmidt (Zhou et al. 2019, eq. fGS)."""

    name, label, dim, continuous = "gs6d", "GS 6D", 6, True

    def _decode(self, raw: torch.Tensor) -> torch.Tensor:
        return C.gs6d_to_rotmat(raw)

    def _encode(self, R: torch.Tensor) -> torch.Tensor:
        return C.rotmat_to_gs6d(R)


class Svd9D(Representation):
    """A full 3x3 matrix (row-major), projected onto SO(3) by SVD (Levinson et al. 2020)."""

    name, label, dim, continuous = "svd9d", "SVD 9D", 9, True

    def _decode(self, raw: torch.Tensor) -> torch.Tensor:
        return C.matrix9d_to_rotmat(raw)

    def _encode(self, R: torch.Tensor) -> torch.Tensor:
        return C.rotmat_to_matrix9d(R)


class Sym10D(Representation):
    """A symmetric 4x4 matrix (10 numbers) whose smallest eigenvector is the quaternion.

    Peretroukhin et al. 2020. ``encode`` gives ``A = I - q q^T`` (eigenvalues 0, 1, 1, 1);
    ``confidence`` is the gap between the two smallest eigenvalues (larger: more certain).
    """

    name, label, dim, continuous = "sym10d", "Sym 10D", 10, True

    def _decode(self, raw: torch.Tensor) -> torch.Tensor:
        return C.quat_to_rotmat(C.symmat10d_to_quat(raw))

    def _encode(self, R: torch.Tensor) -> torch.Tensor:
        return C.quat_to_symmat10d(C.rotmat_to_quat(R))

    def confidence(self, raw: torch.Tensor) -> torch.Tensor:
        """(...) eigenvalue gap ``lambda_2 - lambda_1`` of A (units of the raw output)."""
        return C.symmat10d_eigengap(_tensor(raw, "sym10d raw output"))


class BinSym9D(Representation):
    """A continuous representation of a 2-fold-symmetric bin's pose class (9D).

    ``R`` and ``R @ diag(-1, -1, 1)`` are one physical pose of a rectangular bin. Any
    regression target that picks one of the two (the bin paper's canonical labels) jumps
    where the rule switches; this one does not: it encodes what the two share,

        ``[z, vech(x x^T)]`` = ``[z_1, z_2, z_3, x_1^2, x_2^2, x_3^2, √2 x_1 x_2, √2 x_1 x_3,
        √2 x_2 x_3]``

    with ``x = R[:, 0]`` (the long side) and ``z = R[:, 2]`` (the bin's up axis); ``x x^T``
    is the same for ``x`` and ``-x`` (the √2 weights make the L2 loss on the 6 numbers the
    Frobenius distance of the matrices). It is a smooth map of SO(3)/C2 into R^9, so the
    network has a continuous function to learn.

    ``decode``: ``z`` = the first 3 numbers normalised; the 6 others as a symmetric matrix
    ``M``, restricted to the plane orthogonal to ``z``; ``x`` = its principal axis in that
    plane (closed form, ``0.5 * atan2``; sign arbitrary: either twin is the same pose);
    ``y = z × x``. ``decode(encode(R))`` is ``R`` or ``R @ diag(-1, -1, 1)``.
    Only meaningful for objects with exactly this symmetry (the bins).
    """

    name, label, dim, continuous, symmetric = "binsym9d", "Bin-sym 9D", 9, True, "c2z"

    def _decode(self, raw: torch.Tensor) -> torch.Tensor:
        ez = torch.tensor([0.0, 0.0, 1.0], dtype=raw.dtype, device=raw.device)
        z = _numerics.safe_normalize(raw[..., :3], ez)
        r2 = 2.0**0.5
        a, b, c = raw[..., 3], raw[..., 4], raw[..., 5]
        d, e, f = raw[..., 6] / r2, raw[..., 7] / r2, raw[..., 8] / r2
        M = torch.stack(
            [torch.stack([a, d, e], -1), torch.stack([d, b, f], -1), torch.stack([e, f, c], -1)],
            -2,
        )
        # M restricted to the plane orthogonal to z, in an in-plane basis (u, v): its
        # principal axis is at angle 0.5 * atan2(2 m_uv, m_uu - m_vv) from u (closed form,
        # finite gradients; the axis does not depend on the basis chosen, up to its sign)
        u = _numerics.any_orthogonal(z)
        v = torch.linalg.cross(z, u, dim=-1)
        Mu, Mv = (M @ u.unsqueeze(-1)).squeeze(-1), (M @ v.unsqueeze(-1)).squeeze(-1)
        m_uu, m_uv, m_vv = (u * Mu).sum(-1), (u * Mv).sum(-1), (v * Mv).sum(-1)
        theta = 0.5 * _numerics.safe_atan2(2.0 * m_uv, m_uu - m_vv)
        x = torch.cos(theta).unsqueeze(-1) * u + torch.sin(theta).unsqueeze(-1) * v
        y = torch.linalg.cross(z, x, dim=-1)
        return torch.stack([x, y, z], -1)

    def _encode(self, R: torch.Tensor) -> torch.Tensor:
        x, z = R[..., :, 0], R[..., :, 2]
        r2 = 2.0**0.5
        return torch.cat(
            [
                z,
                x * x,
                torch.stack(
                    [
                        r2 * x[..., 0] * x[..., 1],
                        r2 * x[..., 0] * x[..., 2],
                        r2 * x[..., 1] * x[..., 2],
                    ],
                    -1,
                ),
            ],
            -1,
        )


REPRESENTATIONS: dict[str, Representation] = {
    rep.name: rep
    for rep in (
        Euler(),
        EulerBin(),
        Quaternion(),
        AxisAngle3D(),
        AxisAngle4D(),
        AxisAngleBin(),
        Stereo5D(),
        GramSchmidt6D(),
        Svd9D(),
        Sym10D(),
        BinSym9D(),
    )
}
"""All representations by name, the paper's eight first (its table order), then beyond
(the binned ones decoding ``soft``)."""

_BIN_VARIANTS: dict[tuple[str, str], Representation] = {
    (rep.name, mode): rep for mode in BIN_DECODES for rep in (EulerBin(mode), AxisAngleBin(mode))
}
"""The binned representations by (name, bin decode); the ``soft`` ones are the registry's."""
_BIN_VARIANTS.update({(n, "soft"): REPRESENTATIONS[n] for n in ("euler_bin", "aa_bin")})


def get_representation(name: str | Representation) -> Representation:
    """The representation called ``name`` (a :class:`Representation` is returned as is).

    Raises:
        ValueError: for an unknown name, listing the valid ones.
    """
    if isinstance(name, Representation):
        return name
    try:
        return REPRESENTATIONS[str(name).strip().lower()]
    except KeyError:
        valid = ", ".join(REPRESENTATIONS)
        raise ValueError(f"unknown rotation representation {name!r}; valid: {valid}") from None
