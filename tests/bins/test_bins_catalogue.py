"""The bin catalogue: ``binpose bins`` round trip, refusals, and the built-in classes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from binpose.bins.catalogue import BinCatalogue, check_bin_mesh
from binpose.bins.shapes import BIN_CLASSES, make_bin_mesh, open_box_spec, write_bin_stl
from binpose.cli import main
from binpose.errors import BinposeError, ScanFormatError
from binpose.scans.stl import read_stl_vertices


@pytest.fixture()
def catalogue(tmp_path, monkeypatch):
    folder = tmp_path / "bins"
    monkeypatch.setenv("BINPOSE_BINS", str(folder))
    return folder


def _files(folder) -> list[str]:
    """The catalogue's files (its ``.lock`` left out)."""
    return sorted(p.name for p in folder.iterdir() if not p.name.startswith("."))


def _listing(capsys) -> dict:
    assert main(["bins", "list", "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_round_trip_through_the_cli(catalogue, capsys, tmp_path):
    argv = ["bins", "add", "my_crate", "--size", "600", "400", "300", "--wall", "12"]
    assert main([*argv, "--draft", "3", "--lip", "10"]) == 0
    assert "added my_crate" in capsys.readouterr().out
    listing = _listing(capsys)
    assert listing["folder"] == str(catalogue)
    names = [b["name"] for b in listing["bins"]]
    assert names == [*BIN_CLASSES, "my_crate"]  # the six built-ins first, read-only
    assert main(["bins", "show", "my_crate", "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["source"] == "size" and shown["size_mm"] == [600.0, 400.0, 300.0]
    assert shown["params"]["wall_mm"] == 12.0 and shown["params"]["lip_mm"] == 10.0
    # the STL written is the open box in the bin frame: origin at the outer box's centre
    v = read_stl_vertices(catalogue / "my_crate.stl")
    np.testing.assert_allclose(v.min(axis=0), [-300, -200, -150], atol=1e-3)
    np.testing.assert_allclose(v.max(axis=0), [300, 200, 150], atol=1e-3)
    # the same mesh added again from its file, then both removed
    copy = tmp_path / "crate.stl"
    copy.write_bytes((catalogue / "my_crate.stl").read_bytes())
    assert main(["bins", "add", "crate_mesh", "--stl", str(copy)]) == 0
    model = BinCatalogue().get("crate_mesh").model()
    assert model.name == "crate_mesh" and model.info["size_mm"] == [600.0, 400.0, 300.0]
    for name in ("my_crate", "crate_mesh"):
        assert main(["bins", "remove", name]) == 0
    assert capsys.readouterr().out.endswith("removed my_crate\nremoved crate_mesh\n")
    assert [b["name"] for b in _listing(capsys)["bins"]] == list(BIN_CLASSES)
    assert _files(catalogue) == ["bins.json"]  # the STLs are gone


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["add", "grey_box", "--size", "600", "400", "100"], "built-in dataset class"),
        (["add", "Bad Name", "--size", "600", "400", "100"], "lower-case letters"),
        (["add", "auto", "--size", "600", "400", "100"], "reserved"),
        (["add", "wide", "--size", "300", "400", "100"], "length >= width"),
        (["add", "thin", "--size", "600", "400", "100", "--wall", "250"], "no cavity"),
        (["add", "mesh", "--stl", "missing.stl"], "not found"),
        (["add", "mesh", "--stl", "x.stl", "--wall", "5"], "describe a --size box"),
        (["remove", "grey_box"], "cannot be removed"),
        (["remove", "nothing"], "unknown bin 'nothing'"),
        (["show", "nothing"], "the catalogue has: grey_box"),
    ],
)
def test_bad_requests_are_one_line_errors_and_write_nothing(catalogue, capsys, argv, message):
    assert main(["bins", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1, err
    assert not catalogue.exists() or _files(catalogue) in ([], ["bins.json"])


def test_a_duplicate_name_is_refused(catalogue, capsys):
    assert main(["bins", "add", "crate", "--size", "500", "300", "200"]) == 0
    assert main(["bins", "add", "crate", "--size", "500", "300", "200"]) == 2
    assert "already in the catalogue" in capsys.readouterr().err


def _stl(tmp_path, name, vertices):
    """A binary STL of a triangle soup (3F, 3)."""
    from binpose.bins.mesh import TriMesh

    mesh = TriMesh(vertices, np.arange(len(vertices)).reshape(-1, 3))
    return write_bin_stl(mesh, tmp_path / name)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda v: v / 1000.0, "looks like metres"),
        (lambda v: v * np.array([1.0, -1.0, -1.0]), "opening faces down"),
        (lambda v: v[:, [1, 0, 2]], "runs along the long side"),
        (lambda v: v + np.array([250.0, 0.0, 0.0]), "vertical axis"),
    ],
)
def test_a_mesh_in_another_unit_or_frame_is_refused(catalogue, tmp_path, capsys, change, message):
    mesh = make_bin_mesh(open_box_spec("b", 600, 400, 200))
    soup = mesh.vertices[mesh.triangles].reshape(-1, 3)
    path = _stl(tmp_path, "bad.stl", change(soup))
    assert main(["bins", "add", "bad", "--stl", str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err and str(path) in err, err
    assert not (catalogue / "bad.stl").exists()
    # the right mesh passes the same check
    check_bin_mesh(soup, path)


def test_a_closed_box_has_no_opening(tmp_path):
    from binpose.bins.mesh import box_mesh

    box = box_mesh((-300, -200, -50), (300, 200, 50))
    with pytest.raises(ScanFormatError, match="no opening"):
        check_bin_mesh(box.vertices[box.triangles].reshape(-1, 3), tmp_path / "box.stl")


def test_builtin_bins_are_the_simulators_meshes(catalogue):
    for name, spec in BIN_CLASSES.items():
        model = BinCatalogue().get(name).model()
        mesh = make_bin_mesh(spec)
        np.testing.assert_array_equal(model.vertices, mesh.vertices)
        assert model.info["source"] == "built-in" and model.name == name


def test_an_unreadable_index_names_its_file(catalogue):
    catalogue.mkdir(parents=True)
    (catalogue / "bins.json").write_text("{not json")
    with pytest.raises(BinposeError, match=r"bins\.json: unreadable"):
        BinCatalogue().bins()


def test_an_unknown_bin_on_predict_lists_the_known_ones(catalogue, capsys, tmp_path):
    assert main(["predict", "pretrained", str(tmp_path), "--bin", "nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown bin 'nope'" in err and "small_white_basket" in err


def test_a_file_of_that_name_not_in_the_index_is_not_overwritten(catalogue, capsys):
    catalogue.mkdir(parents=True)
    (catalogue / "crate.stl").write_bytes(b"someone's file")
    assert main(["bins", "add", "crate", "--size", "500", "300", "200"]) == 2
    assert "does not list it" in capsys.readouterr().err
    assert (catalogue / "crate.stl").read_bytes() == b"someone's file"


def test_a_malformed_index_row_is_a_clear_error(catalogue):
    catalogue.mkdir(parents=True)
    row = {"source": "size", "file": "x.stl", "size_mm": [600, 400]}
    (catalogue / "bins.json").write_text(
        json.dumps({"format": "binpose-bins/1", "bins": {"x": row}})
    )
    with pytest.raises(BinposeError, match="bin 'x' is malformed"):
        BinCatalogue().bins()


def test_bin_file_on_predict_is_checked_like_bins_add(tmp_path, capsys):
    mesh = make_bin_mesh(open_box_spec("b", 600, 400, 200))
    path = _stl(tmp_path, "metres.stl", mesh.vertices[mesh.triangles].reshape(-1, 3) / 1000)
    assert main(["predict", "pretrained", str(tmp_path), "--bin", str(path)]) == 2
    assert "looks like metres" in capsys.readouterr().err
