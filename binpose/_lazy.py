"""The one lazy-import mechanism of binpose: modules load on first use, not at import.

``import binpose``, ``binpose --help`` and the light packages stay fast because torch,
OpenCV, open3d and rerun load only when something needs them. Three helpers do all of it:

- :func:`lazy_exports`: a package's ``__getattr__`` and ``__dir__`` (PEP 562) that import
  a public name's submodule on first access (``binpose.model.build_model``,
  ``binpose.data.BinScanDataset``, ``binpose.viz.run_view``). The package also imports
  the names under ``if TYPE_CHECKING:`` so that type checkers resolve them.
- :func:`lazy_module`: a stand-in for a module that imports it on its first attribute
  access, for a module whose functions need a heavy import (``C = lazy_module(
  "binpose.rotations.conversions")`` instead of an import inside every method).
- :func:`import_present`: the modules of a registry (the CLI's subcommands) that exist,
  in order; a module that is missing is skipped, a module that fails inside raises.

Optional extras (a missing package named with the ``pip install`` that brings it) are
:func:`binpose._deps.require` and :func:`binpose._deps.optional`, built on the same
:func:`load`.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Iterable, Mapping
from types import ModuleType
from typing import Any

__all__ = ["LazyModule", "import_present", "lazy_exports", "lazy_module", "load"]


def load(module: str, package: str | None = None) -> ModuleType:
    """Import ``module`` (absolute, or relative to ``package`` when it starts with ``.``)."""
    return importlib.import_module(module, package)


def lazy_exports(
    package: str, where: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """A package's module-level ``__getattr__`` and ``__dir__`` for names loaded lazily.

    Args:
        package: the package's ``__name__``.
        where: public name -> the module that defines it, absolute or relative to
            ``package`` (``{"BinScanDataset": ".dataset"}``).

    Returns:
        ``(__getattr__, __dir__)``: assign them in the package's ``__init__``. The first
        access of a name imports its module and stores the value in the package, so later
        accesses are plain attribute lookups; an unknown name raises ``AttributeError``
        as Python's own lookup does.

    Example:
        >>> import binpose.model as m
        >>> "build_model" in dir(m) and callable(m.build_model)
        True
    """
    table = dict(where)

    def __getattr__(name: str) -> Any:
        module = table.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(load(module, package), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(table))

    return __getattr__, __dir__


class LazyModule:
    """A stand-in for a module that imports it on its first attribute access.

    A plain object with two slots, not a ``ModuleType``: a missed attribute lookup on it
    reaches :meth:`__getattr__` without building an ``AttributeError`` first, so an access
    costs about as much as the ``from ... import`` statement it replaces.
    """

    __slots__ = ("_lazy_module", "_lazy_name")

    def __init__(self, name: str) -> None:
        self._lazy_name = name
        self._lazy_module: ModuleType | None = None

    def _lazy_load(self) -> ModuleType:
        module = self._lazy_module
        if module is None:
            module = self._lazy_module = load(self._lazy_name)
        return module

    def __getattr__(self, attr: str) -> Any:  # called only for names not in the slots
        return getattr(self._lazy_load(), attr)

    def __dir__(self) -> list[str]:
        return dir(self._lazy_load())

    def __repr__(self) -> str:
        state = "loaded" if self._lazy_module is not None else "not loaded"
        return f"<lazy module {self._lazy_name!r} ({state})>"


def lazy_module(name: str) -> LazyModule:
    """A stand-in for module ``name`` that imports it on first attribute access.

    Every attribute is read from the real module each time (nothing is copied), so a
    module attribute replaced later (a test's ``monkeypatch``) is seen. Use it as::

        if TYPE_CHECKING:
            from binpose.rotations import conversions as C
        else:
            C = lazy_module("binpose.rotations.conversions")

    Args:
        name: the absolute module name.

    Returns:
        The stand-in; ``sys.modules`` is left alone until the first access imports the
        real module.
    """
    return LazyModule(name)


def import_present(names: Iterable[str]) -> list[ModuleType]:
    """The modules of ``names`` that exist, imported, in order.

    A module that does not exist is skipped (a registry may list a part that is not
    built); a module that exists but fails to import (one of its own imports is missing,
    a syntax error) raises, as a plain import would.
    """
    modules = []
    for name in names:
        try:
            modules.append(load(name))
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
    return modules
