"""The bin catalogue: the bins a user names with ``--bin`` (``binpose bins``).

A catalogue holds the dataset's six bin classes, built in by name and read-only
(:data:`binpose.bins.shapes.BIN_CLASSES`, the very meshes the simulator renders), and the
user's own bins: a mesh given as an STL (``bins add NAME --stl FILE``) or an open box
given by its outer size (``bins add NAME --size L W H``). Industrial bin-localisation
tools keep such a database of load carriers; binpose aligns and verifies the named one.

Storage: the folder ``$BINPOSE_BINS`` names, else ``<user data dir>/binpose/bins``
(platformdirs). It holds ``bins.json`` (the index, format :data:`FORMAT`) and one
``NAME.stl`` per user bin. Every write is atomic (the STL first, then the index), so an
interrupted ``bins add`` leaves the catalogue as it was.

Bin frame of every entry (the dataset's): x along the long side, y along the short side,
z out of the opening, origin on the bin's vertical symmetry axis, mm. ``bins add --stl``
refuses a mesh that breaks it (metres, opening down, x along the short side, an origin
off the axis) with a message saying so.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from binpose.bins.shapes import BIN_CLASSES, BinSpec, make_bin_mesh, open_box_spec, write_bin_stl
from binpose.errors import BinposeError, ScanFormatError
from binpose.io_utils import atomic_write
from binpose.jsontypes import JsonDict
from binpose.refine.bin_model import BinModel, load_bin_model, load_bin_model_cached

__all__ = [
    "AUTO",
    "CATALOGUE_ENV",
    "FORMAT",
    "BinCatalogue",
    "CatalogueBin",
    "UnknownBinError",
    "check_bin_mesh",
    "default_folder",
    "resolve_bin",
]

CATALOGUE_ENV = "BINPOSE_BINS"
FORMAT = "binpose-bins/1"
INDEX_NAME = "bins.json"
AUTO = "auto"
"""``--bin auto``: try every catalogue bin, keep the best-verified one."""

_NAME = re.compile(r"^[a-z0-9][a-z0-9_-]{0,63}$")


class UnknownBinError(BinposeError):
    """A ``--bin`` name the catalogue does not hold (the message lists the known ones)."""

    def __init__(self, name: str, known: list[str]) -> None:
        self.name, self.known = name, known
        super().__init__(f"unknown bin {name!r}; the catalogue has: {', '.join(known)}")


@dataclass(frozen=True)
class CatalogueBin:
    """One bin of the catalogue (or a file named by ``--bin FILE.stl``).

    Attributes:
        name: its name (lower-case letters, digits, ``_`` and ``-``).
        source: ``"built-in"`` (a dataset class), ``"stl"`` (added from a mesh),
            ``"size"`` (added as an open box) or ``"file"`` (an STL path given directly).
        size_mm: (3,) outer length, width, height: the mesh's bounding box, mm.
        spec: the shape of a built-in or ``--size`` bin (None for a mesh).
        path: the STL (None for a built-in bin).
        added: when it was added (ISO 8601, UTC), None for a built-in bin.
    """

    name: str
    source: str
    size_mm: tuple[float, float, float]
    spec: BinSpec | None = None
    path: Path | None = None
    added: str | None = None
    params: dict[str, float] = field(default_factory=dict)

    def model(self) -> BinModel:
        """The bin's mesh as the :class:`BinModel` ICP aligns (bin frame, mm); cached."""
        if self.source == "built-in":
            return _builtin_model(self.name)
        if self.path is None:
            raise BinposeError(f"bin {self.name!r} has no mesh file")
        model = load_bin_model_cached(self.path)
        return model.named(self.name, str(self.path) if self.source == "file" else "catalogue")

    def to_dict(self) -> JsonDict:
        """JSON-able: ``name``, ``source``, ``size_mm`` and, where known, ``file``,
        ``params`` (a ``--size`` bin's arguments) and ``added``."""
        d: JsonDict = {
            "name": self.name,
            "source": self.source,
            "size_mm": [round(float(v), 3) for v in self.size_mm],
        }
        if self.path is not None:
            d["file"] = str(self.path)
        if self.params:
            d["params"] = dict(self.params)
        if self.added is not None:
            d["added"] = self.added
        return d


@functools.cache
def _builtin_model(name: str) -> BinModel:
    mesh = make_bin_mesh(BIN_CLASSES[name])
    return BinModel(mesh.vertices, mesh.triangles, source="built-in", name=name)


def _size_of(spec: BinSpec) -> tuple[float, float, float]:
    lo, hi = spec.bounds
    return (float(hi[0] - lo[0]), float(hi[1] - lo[1]), float(hi[2] - lo[2]))


def default_folder() -> Path:
    """``$BINPOSE_BINS``, else ``<platformdirs user data dir>/binpose/bins``."""
    env = os.environ.get(CATALOGUE_ENV)
    if env:
        return Path(env).expanduser()
    import platformdirs

    return Path(platformdirs.user_data_dir("binpose", appauthor=False)) / "bins"


class BinCatalogue:
    """The built-in bin classes and the user's bins in one folder.

    Args:
        folder: where the user's bins live; None: :func:`default_folder`. Reading a
            catalogue whose folder does not exist yet is fine (only built-ins).
    """

    def __init__(self, folder: str | Path | None = None) -> None:
        self.folder = Path(folder) if folder is not None else default_folder()

    @property
    def index_path(self) -> Path:
        return self.folder / INDEX_NAME

    # ---------------------------------------------------------------- reading
    def _read_index(self) -> dict[str, JsonDict]:
        path = self.index_path
        if not path.is_file():
            return {}
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise BinposeError(f"{path}: unreadable bin catalogue index: {exc}") from exc
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise BinposeError(f"{path}: not a binpose bin catalogue (format {FORMAT})")
        bins = data.get("bins")
        if not isinstance(bins, dict):
            raise BinposeError(f"{path}: the catalogue index has no 'bins' table")
        return bins

    def _entry(self, name: str, row: JsonDict) -> CatalogueBin:
        try:
            size = tuple(float(v) for v in row["size_mm"])
            path = self.folder / str(row["file"])
            params = {str(k): float(v) for k, v in dict(row.get("params") or {}).items()}
            source = str(row["source"])
            if len(size) != 3 or source not in ("stl", "size"):
                raise ValueError(f"size_mm {list(size)} / source {source!r}")
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise BinposeError(f"{self.index_path}: bin {name!r} is malformed: {exc}") from exc
        spec = _spec_from_params(name, params) if source == "size" else None
        return CatalogueBin(
            name, source, (size[0], size[1], size[2]), spec, path, row.get("added"), params
        )

    def builtin(self) -> list[CatalogueBin]:
        """The dataset's six classes (read-only), in the table's order."""
        return [
            CatalogueBin(name, "built-in", _size_of(spec), spec)
            for name, spec in BIN_CLASSES.items()
        ]

    def bins(self) -> list[CatalogueBin]:
        """Every bin: the built-in classes, then the user's by name."""
        index = self._read_index()
        return self.builtin() + [self._entry(n, index[n]) for n in sorted(index)]

    def names(self) -> list[str]:
        return [b.name for b in self.bins()]

    def __iter__(self) -> Iterator[CatalogueBin]:
        return iter(self.bins())

    def get(self, name: str) -> CatalogueBin:
        """The bin called ``name``.

        Raises:
            UnknownBinError: no such bin (the message lists the known ones).
        """
        key = str(name).strip().lower()
        if key in BIN_CLASSES:
            return CatalogueBin(key, "built-in", _size_of(BIN_CLASSES[key]), BIN_CLASSES[key])
        index = self._read_index()
        if key in index:
            return self._entry(key, index[key])
        raise UnknownBinError(str(name), self.builtin_names() + sorted(index))

    @staticmethod
    def builtin_names() -> list[str]:
        return list(BIN_CLASSES)

    # ---------------------------------------------------------------- writing
    def _check_new_name(self, name: str) -> str:
        key = str(name)
        if not _NAME.match(key):
            raise BinposeError(
                f"bin name {name!r}: use 1-64 lower-case letters, digits, '_' or '-', "
                "starting with a letter or digit"
            )
        if key == AUTO:
            raise BinposeError(f"bin name {AUTO!r} is reserved (--bin auto tries every bin)")
        if key in BIN_CLASSES:
            raise BinposeError(f"bin {key!r} is a built-in dataset class; choose another name")
        if key in self._read_index():
            raise BinposeError(
                f"bin {key!r} is already in the catalogue ({self.folder}); "
                f"remove it first (binpose bins remove {key})"
            )
        return key

    def _write_index(self, bins: dict[str, JsonDict]) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        with atomic_write(self.index_path) as f:
            json.dump({"format": FORMAT, "bins": bins}, f, indent=2, sort_keys=True)
            f.write("\n")

    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        """An exclusive lock on the catalogue folder (``.lock``, fcntl): two ``bins add``
        at once cannot lose each other's entry."""
        import fcntl

        self.folder.mkdir(parents=True, exist_ok=True)
        with open(self.folder / ".lock", "a+b") as f:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(f.fileno(), fcntl.LOCK_UN)

    def _add(
        self, name: str, source: str, write_stl: Callable[[Path], object], params: dict[str, float]
    ) -> CatalogueBin:
        with self._locked():
            return self._add_locked(name, source, write_stl, params)

    def _add_locked(
        self, name: str, source: str, write_stl: Callable[[Path], object], params: dict[str, float]
    ) -> CatalogueBin:
        key = self._check_new_name(name)
        stl = self.folder / f"{key}.stl"
        if stl.exists():  # not in the index (checked above): not ours to overwrite
            raise BinposeError(
                f"{stl} exists but the catalogue does not list it (left by an interrupted "
                "add, or put there by hand); move or delete it first"
            )
        write_stl(stl)
        try:
            model = load_bin_model(stl)
            lo, hi = model.bounds
            size = [float(v) for v in hi - lo]
            index = self._read_index()
            index[key] = {
                "source": source,
                "file": stl.name,
                "size_mm": [round(v, 3) for v in size],
                "added": datetime.now(UTC).isoformat(timespec="seconds"),
            }
            if params:
                index[key]["params"] = params
            self._write_index(index)
        except BaseException:
            stl.unlink(missing_ok=True)  # the index does not name it: leave nothing behind
            raise
        return self.get(key)

    def add_stl(self, name: str, mesh: str | Path) -> CatalogueBin:
        """Add the mesh ``mesh`` (an STL in the bin frame, mm) as ``name``.

        Raises:
            BinposeError: a bad or taken name, an unreadable file, or a mesh in another
                unit or frame (:func:`check_bin_mesh` says which).
        """
        src = Path(mesh)
        self._check_new_name(name)
        model = load_bin_model(src)  # ScanFormatError (a BinposeError) names the file
        check_bin_mesh(model.vertices, src)
        data = src.read_bytes()

        def write(path: Path) -> None:
            with atomic_write(path, mode="wb") as f:
                f.write(data)

        return self._add(name, "stl", write, {})

    def add_size(
        self,
        name: str,
        size_mm: tuple[float, float, float],
        wall_mm: float = 15.0,
        floor_mm: float = 15.0,
        draft_deg: float = 0.0,
        lip_mm: float = 0.0,
    ) -> CatalogueBin:
        """Add an open box of outer ``size_mm`` = (length, width, height) mm as ``name``
        (origin at the centre of the outer box; its STL is written beside the index).

        Raises:
            BinposeError: a bad or taken name, or sizes that leave no cavity.
        """
        length, width, height = (float(v) for v in size_mm)
        params = {
            "length_mm": length,
            "width_mm": width,
            "height_mm": height,
            "wall_mm": float(wall_mm),
            "floor_mm": float(floor_mm),
            "draft_deg": float(draft_deg),
            "lip_mm": float(lip_mm),
        }
        self._check_new_name(name)
        spec = _spec_from_params(str(name), params)

        return self._add(name, "size", lambda p: write_bin_stl(make_bin_mesh(spec), p), params)

    def remove(self, name: str) -> CatalogueBin:
        """Remove the user's bin ``name`` (the index first, then its STL).

        Raises:
            BinposeError: a built-in class, or no such bin.
        """
        key = str(name).strip().lower()
        if key in BIN_CLASSES:
            raise BinposeError(f"bin {key!r} is a built-in dataset class and cannot be removed")
        with self._locked():
            entry = self.get(key)
            index = self._read_index()
            del index[key]
            self._write_index(index)
            if entry.path is not None:
                entry.path.unlink(missing_ok=True)
        return entry


def _spec_from_params(name: str, params: dict[str, float]) -> BinSpec:
    try:
        return open_box_spec(
            name,
            params["length_mm"],
            params["width_mm"],
            params["height_mm"],
            wall_mm=params.get("wall_mm", 15.0),
            floor_mm=params.get("floor_mm", 15.0),
            draft_deg=params.get("draft_deg", 0.0),
            lip_mm=params.get("lip_mm", 0.0),
        )
    except (KeyError, ValueError) as exc:
        raise BinposeError(f"bin {name!r}: {exc}") from exc


# Units: a bin in mm is 50 mm .. 5 m long; a mesh whose largest extent is under
# MIN_EXTENT_MM is taken as metres (or cm), one over MAX_EXTENT_MM as another unit.
MIN_EXTENT_MM = 50.0
MAX_EXTENT_MM = 5000.0


def check_bin_mesh(vertices: np.ndarray, path: str | Path) -> None:
    """Refuse a mesh that is not a bin in the bin frame, in mm.

    Checks: the units (largest extent 50..5000 mm), x along the long side, the vertical
    axis through the origin (the box's centre within 5 % of its size of x = y = 0: the
    180-degree symmetry is about that axis), and the opening at +z (the flat faces at the
    top cover little of the footprint; when they cover most of it and those at the bottom
    do not, the mesh is upside down; when both do, it is closed).

    Args:
        vertices: (3F, 3) triangle soup (bin frame, mm).
        path: the file, for the message.

    Raises:
        ScanFormatError: naming the file and what is wrong.
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    lo, hi = v.min(axis=0), v.max(axis=0)
    ext = hi - lo
    big = float(ext.max())
    if big < MIN_EXTENT_MM:
        raise ScanFormatError(
            path,
            f"the mesh is {ext[0]:g} x {ext[1]:g} x {ext[2]:g} units: a bin in mm is at "
            f"least {MIN_EXTENT_MM:g} mm long; it looks like metres: scale it by 1000",
        )
    if big > MAX_EXTENT_MM:
        raise ScanFormatError(
            path,
            f"the mesh is {big:g} units long: a bin in mm is at most {MAX_EXTENT_MM:g} mm; "
            "it is not in millimetres",
        )
    if ext[0] < 0.98 * ext[1]:
        raise ScanFormatError(
            path,
            f"the mesh is {ext[0]:g} mm along x and {ext[1]:g} mm along y: the bin frame's x "
            "runs along the long side; turn it 90 degrees about z",
        )
    centre = (lo + hi) / 2
    if abs(centre[0]) > 0.05 * ext[0] or abs(centre[1]) > 0.05 * ext[1]:
        raise ScanFormatError(
            path,
            f"the mesh's centre is at x = {centre[0]:.1f}, y = {centre[1]:.1f} mm: the bin "
            "frame's origin lies on the bin's vertical axis (its symmetry axis); move it there",
        )
    tri = v[: len(v) // 3 * 3].reshape(-1, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(n, axis=1) / 2
    flat = np.abs(n[:, 2]) > 0.9 * np.maximum(np.linalg.norm(n, axis=1), 1e-12)
    zc = tri[:, :, 2].mean(axis=1)
    footprint = float(ext[0] * ext[1])
    tol = 0.02 * ext[2] + 1e-6
    top = float(area[flat & (zc > hi[2] - tol)].sum()) / footprint
    bottom = float(area[flat & (zc < lo[2] + tol)].sum()) / footprint
    if top > 0.6 and bottom < 0.6:
        raise ScanFormatError(
            path,
            "its opening faces down (-z): the bin frame's z points out of the opening; "
            "turn it 180 degrees about x",
        )
    if top > 0.6:
        raise ScanFormatError(path, "the mesh has no opening at its top (+z): is it closed?")
    # a bottom covering little of the footprint (feet, ribs, a perforated floor) is fine


def resolve_bin(ref: str, catalogue: BinCatalogue | None = None) -> CatalogueBin:
    """The bin ``--bin REF`` names: a catalogue name, or a path to an ``.stl``.

    Raises:
        UnknownBinError: an unknown name; ScanFormatError: an unusable STL.
    """
    ref = str(ref).strip()
    if ref.lower().endswith(".stl"):
        path = Path(ref)
        model = load_bin_model_cached(path)
        check_bin_mesh(model.vertices, path)  # units and frame, as bins add --stl
        lo, hi = model.bounds
        size = hi - lo
        return CatalogueBin(
            path.stem, "file", (float(size[0]), float(size[1]), float(size[2])), path=path
        )
    return (catalogue or BinCatalogue()).get(ref)
