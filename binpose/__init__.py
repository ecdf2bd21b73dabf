"""binpose: 6D pose estimation of industrial bins from structured 3D scans.

Heavy dependencies (torch, open3d, rerun) are imported lazily by the modules that need
them, so ``import binpose`` and ``binpose --help`` stay fast.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("binpose")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
