"""The description of the network's input that travels inside every checkpoint.

An :class:`InputSpec` fixes everything :func:`binpose.data.prepare_input` needs to turn a
:class:`~binpose.scans.Scan` into the network's input: the size, the channels, the
normalisation statistics of the training split and the resize rule. Training writes it into
the checkpoint; the Predictor, the service and the viewer read it back from there, so no
consumer ever re-derives a preprocessing parameter from a command-line flag.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any

from binpose.data.resize import DEFAULT_RULE, RESIZE_METHODS, ResizeRule

__all__ = ["CHANNEL_SETS", "RESIZE_METHODS", "InputSpec", "ResizeRule"]

CHANNEL_SETS: dict[str, tuple[str, ...]] = {
    "xyz": ("x_mm", "y_mm", "z_mm"),
    "xyzi": ("x_mm", "y_mm", "z_mm", "intensity"),
    "xyzn": ("x_mm", "y_mm", "z_mm", "nx", "ny", "nz"),
    "xyzin": ("x_mm", "y_mm", "z_mm", "intensity", "nx", "ny", "nz"),
}
"""The channel sets a network can take: the paper's XYZ, XYZ + gray intensity, and either
with the surface normal (camera frame, unit, facing the camera) computed from the organised
cloud (:func:`binpose.data.normals.organised_normals`)."""

SPEC_VERSION = 1


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


@dataclass(frozen=True)
class InputSpec:
    """Size, channels, normalisation and resize rule of a network's input.

    Attributes:
        width: input width in pixels (the scan is resized to it).
        height: input height in pixels.
        channels: ``"xyz"`` (the paper: camera-frame X, Y, Z in mm), ``"xyzi"`` (XYZ and the
            gray intensity in [0, 1]), ``"xyzn"`` / ``"xyzin"`` (the same plus the unit
            surface normal, camera frame).
        mean: per-channel mean over the **valid** pixels of the resized training split
            (mm for x, y, z; intensity units for i), one value per channel.
        std: per-channel standard deviation over the same pixels; every value > 0.
        resize: ``"area"`` (default) or ``"nearest"``: :attr:`ResizeRule.method`.
        min_valid_fraction: :attr:`ResizeRule.min_valid_fraction`.
        max_depth_spread_mm: :attr:`ResizeRule.max_depth_spread_mm` (finite, or None).

    The last three are the :class:`~binpose.data.ResizeRule` that :attr:`resize_rule`
    returns, kept as flat fields because checkpoints store them so (the keys of
    :meth:`to_dict`), and validated by it.

    Example:
        >>> spec = InputSpec(64, 48, "xyz", mean=(0.0, 0.0, 1200.0), std=(200.0, 150.0, 300.0))
        >>> InputSpec.from_dict(spec.to_dict()) == spec
        True
    """

    width: int
    height: int
    channels: str
    mean: tuple[float, ...]
    std: tuple[float, ...]
    resize: str = DEFAULT_RULE.method
    min_valid_fraction: float = DEFAULT_RULE.min_valid_fraction
    max_depth_spread_mm: float | None = DEFAULT_RULE.max_depth_spread_mm

    def __post_init__(self) -> None:
        if not _is_int(self.width) or self.width < 1:
            raise ValueError(f"InputSpec.width must be a positive int, got {self.width!r}")
        if not _is_int(self.height) or self.height < 1:
            raise ValueError(f"InputSpec.height must be a positive int, got {self.height!r}")
        if self.channels not in CHANNEL_SETS:
            raise ValueError(
                f"InputSpec.channels must be one of {sorted(CHANNEL_SETS)}, got {self.channels!r}"
            )
        n = len(CHANNEL_SETS[self.channels])
        for name in ("mean", "std"):
            raw = getattr(self, name)
            try:
                values = tuple(float(v) for v in raw)
            except (TypeError, ValueError):
                raise ValueError(
                    f"InputSpec.{name} must be a sequence of {n} numbers, got {raw!r}"
                ) from None
            if len(values) != n:
                raise ValueError(
                    f"InputSpec.{name} needs one value per channel of {self.channels!r} ({n}), "
                    f"got {len(values)}: {values}"
                )
            if not all(math.isfinite(v) for v in values):
                raise ValueError(f"InputSpec.{name} must be finite, got {values}")
            object.__setattr__(self, name, values)
        if any(s <= 0 for s in self.std):
            raise ValueError(f"InputSpec.std must be > 0 in every channel, got {self.std}")
        try:
            rule = ResizeRule(self.resize, self.min_valid_fraction, self.max_depth_spread_mm)
        except ValueError as exc:
            raise ValueError(f"InputSpec: {exc}") from None
        if not rule.is_finite:
            raise ValueError(
                "InputSpec.max_depth_spread_mm must be a finite number of mm or None (a "
                f"checkpoint stores it), got {self.max_depth_spread_mm!r}"
            )
        object.__setattr__(self, "min_valid_fraction", rule.min_valid_fraction)
        object.__setattr__(self, "max_depth_spread_mm", rule.max_depth_spread_mm)

    @property
    def num_channels(self) -> int:
        """C, the network's ``in_channels``."""
        return len(CHANNEL_SETS[self.channels])

    @property
    def channel_names(self) -> tuple[str, ...]:
        """Names of the C channels, in order (``x_mm``, ``y_mm``, ``z_mm`` [, ``intensity``])."""
        return CHANNEL_SETS[self.channels]

    @property
    def uses_intensity(self) -> bool:
        return "i" in self.channels

    @property
    def uses_normals(self) -> bool:
        return "n" in self.channels

    @property
    def shape(self) -> tuple[int, int, int]:
        """(C, H, W) of one input."""
        return (self.num_channels, self.height, self.width)

    @property
    def resize_rule(self) -> ResizeRule:
        """The :class:`~binpose.data.ResizeRule` of this spec (from its flat fields)."""
        return ResizeRule(self.resize, self.min_valid_fraction, self.max_depth_spread_mm)

    @property
    def standardized(self) -> bool:
        """Whether the channels are standardised (some mean != 0 or std != 1); False for
        :meth:`unstandardized`'s raw channels."""
        return any(m != 0.0 for m in self.mean) or any(s != 1.0 for s in self.std)

    def unstandardized(self) -> InputSpec:
        """A copy that feeds the channels as they are: mean 0 and std 1 in every channel.

        The rotation paper's input (raw camera-frame XYZ in mm); invalid pixels still
        become exactly 0, as its zeros of missing points. Every consumer of the spec
        (training, the Predictor, the service) applies it unchanged.

        Example:
            >>> spec = InputSpec(64, 48, "xyz", mean=(0.0, 0.0, 1200.0), std=(200.0, 150.0, 300.0))
            >>> raw = spec.unstandardized()
            >>> raw.mean, raw.std, raw.standardized
            ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), False)
        """
        n = self.num_channels
        return dataclasses.replace(self, mean=(0.0,) * n, std=(1.0,) * n)

    def with_channels(self, channels: str) -> InputSpec:
        """A copy that takes only ``channels``, a subset of this spec's, keeping each kept
        channel's mean and std (``--init`` of an ``xyzin`` model for an ``xyzn`` run).

        Example:
            >>> spec = InputSpec(64, 48, "xyzi", mean=(0.0, 0.0, 1200.0, 90.0),
            ...                  std=(200.0, 150.0, 300.0, 40.0))
            >>> spec.with_channels("xyz").mean
            (0.0, 0.0, 1200.0)

        Raises:
            ValueError: ``channels`` is unknown or names a channel this spec lacks.
        """
        keep = self.channel_indices(channels)
        return dataclasses.replace(
            self,
            channels=channels,
            mean=tuple(self.mean[k] for k in keep),
            std=tuple(self.std[k] for k in keep),
        )

    def channel_indices(self, channels: str) -> tuple[int, ...]:
        """Where each channel of the set ``channels`` sits in this spec's channels.

        Raises:
            ValueError: ``channels`` is unknown or names a channel this spec lacks.
        """
        if channels not in CHANNEL_SETS:
            raise ValueError(f"channels must be one of {sorted(CHANNEL_SETS)}, got {channels!r}")
        own = self.channel_names
        lacking = [c for c in CHANNEL_SETS[channels] if c not in own]
        if lacking:
            raise ValueError(
                f"{channels} needs {', '.join(lacking)}, which {self.channels} does not have"
            )
        return tuple(own.index(c) for c in CHANNEL_SETS[channels])

    def with_resize_rule(self, rule: ResizeRule) -> InputSpec:
        """A copy of this spec that resizes by ``rule``."""
        return dataclasses.replace(
            self,
            resize=rule.method,
            min_valid_fraction=rule.min_valid_fraction,
            max_depth_spread_mm=rule.max_depth_spread_mm,
        )

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (plain ints, floats, strings, lists); inverse of :meth:`from_dict`."""
        return {
            "version": SPEC_VERSION,
            "width": self.width,
            "height": self.height,
            "channels": self.channels,
            "mean": list(self.mean),
            "std": list(self.std),
            "resize": self.resize,
            "min_valid_fraction": self.min_valid_fraction,
            "max_depth_spread_mm": self.max_depth_spread_mm,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> InputSpec:
        """Rebuild a spec from :meth:`to_dict`'s output (e.g. read from a checkpoint).

        Raises:
            ValueError: ``d`` is not a dict, has unknown keys, misses a required key, has a
                newer version, or holds invalid values.
        """
        if not isinstance(d, dict):
            raise ValueError(f"InputSpec.from_dict expects a dict, got {type(d).__name__}")
        d = dict(d)
        version = d.pop("version", SPEC_VERSION)
        if not _is_int(version) or version > SPEC_VERSION:
            raise ValueError(
                f"InputSpec version {version!r} is not supported (this binpose reads "
                f"up to {SPEC_VERSION})"
            )
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"InputSpec.from_dict: unknown keys {unknown}")
        missing = [k for k in ("width", "height", "channels", "mean", "std") if k not in d]
        if missing:
            raise ValueError(f"InputSpec.from_dict: missing keys {missing}")
        return cls(**d)
