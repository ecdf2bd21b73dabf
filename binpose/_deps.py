"""Lazy, configured imports of the heavy libraries, and the optional ones' extras.

- OpenCV reads and writes EXR only when ``OPENCV_IO_ENABLE_OPENEXR=1`` is set before its
  first EXR call; :func:`import_cv2` guarantees that.
- open3d-cpu links against ``libusb-1.0.so.0``, which a bare machine may lack; the
  ``libusb-package`` wheel ships one, and :func:`import_open3d` preloads it first.
- The packages of pyproject's extras (``serve``, ``viz``, ``calibrate``, ``export``) may be
  absent: :func:`require` imports one or raises a :class:`MissingExtraError` naming the extra
  to install (the CLI prints it as one line and exits 2); :func:`optional` imports one or
  notes once on stderr what is skipped without it.

Deferring imports in general (lazy package names, lazy modules, registries of optional
parts) is :mod:`binpose._lazy`.
"""

from __future__ import annotations

import ctypes
import os
import sys
from types import ModuleType

from binpose._lazy import load
from binpose.errors import BinposeError

_cv2: ModuleType | None = None
_o3d: ModuleType | None = None

# module -> (its distribution, the extra of pyproject.toml that installs it)
OPTIONAL: dict[str, tuple[str, str]] = {
    "fastapi": ("fastapi", "serve"),
    "uvicorn": ("uvicorn", "serve"),
    "pydantic": ("pydantic", "serve"),
    "pydantic_settings": ("pydantic-settings", "serve"),
    "python_multipart": ("python-multipart", "serve"),
    "prometheus_client": ("prometheus_client", "serve"),
    "rerun": ("rerun-sdk", "viz"),
    "matplotlib": ("matplotlib", "viz"),
    "sklearn": ("scikit-learn", "calibrate"),
    "onnxscript": ("onnxscript", "export"),
}
SERVE_MODULES = (
    "fastapi",
    "uvicorn",
    "pydantic",
    "pydantic_settings",
    "python_multipart",
    "prometheus_client",
)

_noted: set[str] = set()


class MissingExtraError(BinposeError, ImportError):
    """An optional package is not installed; the message names the extra that brings it."""


def require(module: str, what: str) -> ModuleType:
    """Import an optional module (a key of :data:`OPTIONAL`).

    Args:
        module: the module to import, e.g. ``"rerun"``.
        what: who needs it, for the message: ``"binpose view"``.

    Raises:
        MissingExtraError: the module (or a module it imports) is not installed; the
            message reads ``"binpose view needs rerun-sdk: pip install 'binpose[viz]'"``.
    """
    try:
        return load(module)
    except ModuleNotFoundError as exc:
        dist, extra = OPTIONAL[module]
        # the package may be there with one of its own dependencies missing
        broken = exc.name is not None and exc.name.partition(".")[0] != module
        detail = f" (its import failed: {exc})" if broken else ""
        raise MissingExtraError(
            f"{what} needs {dist}{detail}: pip install 'binpose[{extra}]'"
        ) from None


def optional(module: str, what: str, *, note: str) -> ModuleType | None:
    """Import an optional module, or return None after one line on stderr (once per note).

    For by-products a command can do without (a plot beside the tables): ``note`` says what
    is skipped, e.g. ``"not drawing curves.png"``.
    """
    try:
        return require(module, what)
    except MissingExtraError as exc:
        if note not in _noted:
            _noted.add(note)
            print(f"note: {note} ({exc})", file=sys.stderr)
        return None


def import_cv2() -> ModuleType:
    """OpenCV with EXR support switched on."""
    global _cv2
    if _cv2 is None:
        os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
        import cv2

        cv2.setNumThreads(max(1, min(4, os.cpu_count() or 1)))
        _cv2 = cv2
    return _cv2


def import_open3d() -> ModuleType:
    """open3d, with the bundled libusb preloaded so the import works on a bare machine."""
    global _o3d
    if _o3d is None:
        try:
            import libusb_package

            path = libusb_package.get_library_path()
            if path is not None:
                ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
        except (ImportError, OSError):  # fall back to a system libusb, if any
            pass
        import open3d

        open3d.utility.set_verbosity_level(open3d.utility.VerbosityLevel.Error)
        _o3d = open3d
    return _o3d
