"""Lazy, configured imports of the heavy optional-at-import-time libraries.

- OpenCV reads and writes EXR only when ``OPENCV_IO_ENABLE_OPENEXR=1`` is set before its
  first EXR call; :func:`import_cv2` guarantees that.
- open3d-cpu links against ``libusb-1.0.so.0``, which a bare machine may lack; the
  ``libusb-package`` wheel ships one, and :func:`import_open3d` preloads it first.
"""

from __future__ import annotations

import ctypes
import os
from types import ModuleType

_cv2: ModuleType | None = None
_o3d: ModuleType | None = None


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
