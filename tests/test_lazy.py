"""binpose._lazy: the one lazy-import mechanism (package exports, module stand-ins, the
CLI's registries), and what it promises: light imports, every public name reachable."""

from __future__ import annotations

import importlib
import importlib.util
import json
import subprocess
import sys
import textwrap

import pytest

from binpose._lazy import import_present, lazy_exports, lazy_module

LAZY_PACKAGES = {
    "binpose.data": {"BinScanDataset", "ResizedScans", "compute_spec", "load_item"},
    "binpose.model": {"PoseNet", "build_model", "load_imagenet_state_dict"},
    "binpose.viz": {
        "PredictionLogger",
        "ReviewRecording",
        "ReviewThresholds",
        "ScanReview",
        "ViewOptions",
        "ViewResult",
        "run_view",
    },
}


def run_python(code: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_importing_the_light_packages_loads_no_heavy_library():
    got = run_python(
        """
        import json, sys
        import binpose.cli, binpose.data, binpose.model, binpose.rotations, binpose.scans
        import binpose.viz
        heavy = ("torch", "cv2", "open3d", "rerun", "roma", "binpose.data.dataset",
                 "binpose.model.network", "binpose.viz.pipeline",
                 "binpose.rotations.conversions")
        print(json.dumps({"loaded": [m for m in heavy if m in sys.modules]}))
        """
    )
    assert got["loaded"] == []


@pytest.mark.parametrize("package", sorted(LAZY_PACKAGES))
def test_every_public_name_resolves_and_is_listed(package):
    module = importlib.import_module(package)
    assert LAZY_PACKAGES[package] <= set(module.__all__)
    listed = set(dir(module))
    for name in module.__all__:
        assert name in listed, f"{package}.{name} missing from dir()"
        value = getattr(module, name)
        assert value is not None
    for name in LAZY_PACKAGES[package]:
        value = getattr(module, name)
        assert value.__module__.startswith(package + "."), (name, value.__module__)
        assert vars(module)[name] is value  # stored: the next access is a plain lookup


@pytest.mark.parametrize("package", sorted(LAZY_PACKAGES))
def test_an_unknown_name_raises_attribute_error(package):
    module = importlib.import_module(package)
    with pytest.raises(AttributeError, match=rf"module '{package}' has no attribute 'nope'"):
        module.nope  # noqa: B018
    assert not hasattr(module, "nope")


def test_lazy_exports_load_on_first_access(tmp_path, monkeypatch):
    pkg = tmp_path / "lazypkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        "from binpose._lazy import lazy_exports\n"
        "__getattr__, __dir__ = lazy_exports(__name__, {'VALUE': '.heavy', 'OTHER': "
        "'lazypkg.heavy'})\n"
    )
    (pkg / "heavy.py").write_text("VALUE = 42\nOTHER = 'x'\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "lazypkg", raising=False)
    monkeypatch.delitem(sys.modules, "lazypkg.heavy", raising=False)
    mod = importlib.import_module("lazypkg")
    assert "lazypkg.heavy" not in sys.modules
    assert {"VALUE", "OTHER"} <= set(dir(mod))
    assert mod.VALUE == 42 and mod.OTHER == "x"
    assert "lazypkg.heavy" in sys.modules


def test_lazy_exports_returns_module_hooks():
    get, listing = lazy_exports("binpose.model", {"PoseNet": ".network"})
    from binpose.model.network import PoseNet

    assert get("PoseNet") is PoseNet
    assert "PoseNet" in listing() and "TRUNKS" in listing()
    with pytest.raises(AttributeError):
        get("build_model")  # not in this table


def test_lazy_module_imports_on_first_attribute_and_follows_the_module(monkeypatch, tmp_path):
    (tmp_path / "lazytarget.py").write_text("def f():\n    return 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "lazytarget", raising=False)
    stand_in = lazy_module("lazytarget")
    assert "lazytarget" not in sys.modules
    assert "not loaded" in repr(stand_in)
    assert stand_in.f() == 1
    real = sys.modules["lazytarget"]
    assert "loaded" in repr(stand_in) and "not loaded" not in repr(stand_in)
    monkeypatch.setattr(real, "f", lambda: 2)
    assert stand_in.f() == 2  # nothing copied: a patched attribute is seen
    assert "f" in dir(stand_in)
    with pytest.raises(AttributeError):
        stand_in.missing  # noqa: B018


def test_lazy_module_of_a_missing_module_fails_at_first_use():
    stand_in = lazy_module("binpose_no_such_module_xyz")
    with pytest.raises(ModuleNotFoundError):
        stand_in.anything  # noqa: B018


def test_import_present_skips_missing_modules_and_raises_broken_ones(tmp_path, monkeypatch):
    (tmp_path / "reg_ok.py").write_text("X = 1\n")
    (tmp_path / "reg_broken.py").write_text("import binpose_missing_dependency_xyz\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    for name in ("reg_ok", "reg_broken"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    modules = import_present(["reg_ok", "reg_absent_xyz"])
    assert [m.__name__ for m in modules] == ["reg_ok"]
    with pytest.raises(ModuleNotFoundError, match="binpose_missing_dependency_xyz"):
        import_present(["reg_ok", "reg_broken"])


def test_the_cli_registries_build_every_subcommand():
    import argparse

    from binpose.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) == {
        "demo",
        "data",
        "bins",
        "train",
        "evaluate",
        "calibrate",
        "predict",
        "view",
        "serve",
        "export",
    }
    data = sub.choices["data"]
    data_sub = next(a for a in data._actions if isinstance(a, argparse._SubParsersAction))
    assert set(data_sub.choices) == {"check", "index", "simulate"}


def test_representations_use_stand_ins_not_local_imports():
    from binpose.rotations import representations

    source = importlib.util.find_spec(representations.__name__).loader.get_source(
        representations.__name__
    )
    body = source.split("__all__", 1)[1]
    assert "    import torch" not in body and "import conversions" not in body
    rep = representations.get_representation("aa_bin")
    torch = pytest.importorskip("torch")
    R = torch.eye(3, dtype=torch.float64)[None]
    assert rep.classes(R).shape == (1,)


def test_building_every_cli_parser_loads_no_heavy_library():
    # `binpose --help` builds every subcommand's parser: none may import torch (the
    # training choices live in binpose.training.choices for that reason)
    got = run_python(
        """
        import json, sys
        from binpose.cli import build_parser
        build_parser().format_help()
        heavy = ("torch", "cv2", "open3d", "rerun", "roma", "binpose.training.loop")
        print(json.dumps({"loaded": [m for m in heavy if m in sys.modules]}))
        """
    )
    assert got["loaded"] == []
