"""Training protocols: named presets of ``binpose train`` options (``--protocol``).

A :class:`TrainPreset` is data: the :class:`~binpose.training.runs.TrainOptions` fields it
sets and the notes a run prints at start. An option the user gives explicitly always wins
over the preset (:meth:`TrainPreset.apply`); ``TrainOptions.for_protocol`` builds the
options, and every run records ``{"name", "settings", "overridden"}`` in its checkpoints'
``meta["protocol"]``.

- ``default``: binpose's recipe, the defaults of ``TrainOptions`` themselves (it sets
  nothing).
- ``paper``: the bin experiment of the rotation paper, as its public bin code runs it
  (github.com/kiwaikiki/3Drot, ``siet_for_bins/``: ``train.py``, ``dataset.py``,
  ``network.py``, ``loss.py``): batch 32; input 258 x 193; the raw XYZ point cloud in mm,
  3 channels, not standardised; no translation head; no augmentation (its augmentation is
  the identity by default); Adam at a constant learning rate of 1e-3, no warm-up; 200
  epochs (the script runs 201, the paper says 200); the loss against the canonical
  symmetry label; ResNet18 cut after layer3 with linear heads; the epoch of lowest
  validation loss kept (``is_best = min(val_loss_all) == last``). Its bin code has no
  binned heads; the preset decodes them by argmax as the cube code's test script does
  (``siet/my_infer.py``), for a user who trains one.

Importable without torch (``binpose train --help`` reads it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from binpose.errors import BinposeError
from binpose.jsontypes import JsonDict

if TYPE_CHECKING:
    from binpose.training.runs import TrainOptions

__all__ = ["DEFAULT_PROTOCOL", "PAPER_PROTOCOL", "PROTOCOLS", "TrainPreset", "get_protocol"]

IMAGENET_NOTE_RANDOM = (
    "the paper started from ImageNet weights (torchvision resnet18); binpose downloads "
    "nothing: without --weights FILE this run starts from random initialisation"
)
IMAGENET_NOTE_GIVEN = "the paper started from ImageNet weights; this run starts from {start}"


@dataclass(frozen=True)
class TrainPreset:
    """A named preset of training options.

    Attributes:
        name: the ``--protocol`` value.
        summary: one line: what the preset reproduces.
        settings: ``TrainOptions`` field -> value (read-only).
        differences: what the preset cannot reproduce, one line each (printed at start and
            listed in ``--help``).
    """

    name: str
    summary: str
    settings: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    differences: tuple[str, ...] = ()

    def apply(self, explicit: Mapping[str, Any]) -> tuple[dict[str, Any], tuple[str, ...]]:
        """The option values of this preset with the user's explicit ones on top.

        Args:
            explicit: the options the user gave (field -> value); only these, never the
                defaults of the ones not given.

        Returns:
            ``(values, overridden)``: ``values`` the preset's settings updated by
            ``explicit``; ``overridden`` the preset's keys given another value, in the
            preset's order.
        """
        values = {**self.settings, **explicit}
        overridden = tuple(
            k for k, v in self.settings.items() if k in explicit and explicit[k] != v
        )
        return values, overridden

    def record(self, opts: TrainOptions) -> JsonDict:
        """The JSON-able ``meta["protocol"]`` of a run with the resolved options ``opts``:
        ``{"name", "settings": {key: the run's value}, "overridden": [keys]}``."""
        return {
            "name": self.name,
            "settings": {k: getattr(opts, k) for k in self.settings},
            "overridden": list(getattr(opts, "protocol_overrides", ())),
        }

    def describe(self, opts: TrainOptions) -> list[str]:
        """The start-up block of a run with the resolved options ``opts`` (one line each):
        the name, every preset value as the run uses it (marked where the user overrode
        it), the ImageNet note and the known differences. Empty for a preset that sets
        nothing."""
        if not self.settings:
            return []
        overridden = set(getattr(opts, "protocol_overrides", ()))
        width = max(len(k) for k in self.settings)
        lines = [f"protocol {self.name}: {self.summary}"]
        for key, preset in self.settings.items():
            value = getattr(opts, key)
            mark = f"  (yours; the preset's is {preset!r})" if key in overridden else ""
            lines.append(f"  {key.ljust(width)}  {value!r}{mark}")
        if not overridden:
            lines.append("  no preset value overridden")
        weights, init = getattr(opts, "weights", None), getattr(opts, "init", None)
        note = IMAGENET_NOTE_RANDOM
        if weights or init:
            start = f"--weights {weights}" if weights else f"--init {init}"
            note = IMAGENET_NOTE_GIVEN.format(start=start)
        lines.append(f"  note: {note}")
        lines += [f"  note: {d}" for d in self.differences]
        return lines


DEFAULT_PROTOCOL = TrainPreset(name="default", summary="binpose's recipe (the flags' defaults)")

PAPER_PROTOCOL = TrainPreset(
    name="paper",
    summary="the rotation paper's bin experiment (github.com/kiwaikiki/3Drot, siet_for_bins)",
    settings=MappingProxyType(
        {
            "batch_size": 32,
            "width": 258,
            "height": 193,
            "channels": "xyz",
            "standardize": False,
            "translation": False,
            "augment": False,
            "trunk": "layer3",
            "head_type": "linear",
            "lr": 1e-3,
            "schedule": "constant",
            "warmup_epochs": 0.0,
            "epochs": 200,
            "symmetry_loss": "canonical",
            "select_by": "loss",
            "bin_decode": "argmax",
        }
    ),
    differences=(
        "the reference resizes with cv2.resize(xyz, (w, h), cv2.INTER_NEAREST_EXACT), which "
        "passes the flag as dst and so resizes bilinearly; binpose keeps its validity-aware "
        "area resize",
        "the reference's GS 6D heads regress the bin's z and y columns (binpose's: x and y, "
        "the paper's definition), and for GS e_TE+e_TE its validation loss takes the y "
        "angle up to sign (|cos|) where its training loss does not; binpose's validation "
        "loss is its training loss",
    ),
)

PROTOCOLS: Mapping[str, TrainPreset] = MappingProxyType(
    {p.name: p for p in (DEFAULT_PROTOCOL, PAPER_PROTOCOL)}
)
"""The protocols by name (``binpose train --protocol NAME``)."""


def get_protocol(name: str) -> TrainPreset:
    """The protocol called ``name``.

    Raises:
        BinposeError: an unknown name, listing the known ones.
    """
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise BinposeError(
            f"unknown protocol {name!r}; choose one of {', '.join(PROTOCOLS)}"
        ) from None
