"""The bin catalogue in the service: ``GET /bins``, ``?bin=``, ``?roi=``, ``serve --bin``."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import wait_client_ready
from fastapi.testclient import TestClient
from pydantic import ValidationError
from svc_helpers import post_predict, scan_upload

from binpose.bins.catalogue import BinCatalogue
from binpose.bins.shapes import BIN_CLASSES
from service.app import create_app
from service.settings import Settings


@pytest.fixture()
def catalogue(tmp_path, monkeypatch):
    monkeypatch.setenv("BINPOSE_BINS", str(tmp_path / "bins"))
    return BinCatalogue()


def test_bins_lists_the_catalogue(client, catalogue):
    catalogue.add_size("my_crate", (600, 400, 300))
    r = client.get("/bins")
    assert r.status_code == 200
    body = r.json()
    assert [b["name"] for b in body["bins"]] == [*BIN_CLASSES, "my_crate"]
    assert body["default"] is None and body["folder"] == str(catalogue.folder)


def test_a_named_bin_is_used_and_named_in_the_answer(client, catalogue, scans):
    catalogue.add_size("my_crate", (600, 400, 300))
    for name, size in (("carton", [472.0, 416.0, 100.0]), ("my_crate", [600.0, 400.0, 300.0])):
        status, body = post_predict(client, scan_upload(scans[0]), {"bin": name})
        assert status == 200, body
        assert body["bin"]["name"] == name and body["bin"]["size_mm"] == size
    status, body = post_predict(client, scan_upload(scans[0]))
    assert status == 200 and body["bin"]["name"] == "default"


@pytest.mark.parametrize(
    ("params", "field", "text"),
    [
        ({"bin": "nope"}, "bin", "the catalogue has: grey_box"),
        ({"roi": "1,2,3"}, "roi", "3 numbers"),
        ({"roi": "5,5,2,9"}, "roi", "empty"),
    ],
)
def test_unknown_bins_and_bad_regions_are_422(client, catalogue, scans, params, field, text):
    status, body = post_predict(client, scan_upload(scans[0]), params)
    assert status == 422 and body["field"] == field and text in body["detail"], body


def test_a_region_of_interest_masks_the_scan(client, catalogue, scans):
    status, full = post_predict(client, scan_upload(scans[0]))
    status2, cut = post_predict(client, scan_upload(scans[0]), {"roi": "0,0,16,24"})
    assert status == status2 == 200
    assert cut["valid_pixel_fraction"] < full["valid_pixel_fraction"]


def test_serve_bin_sets_the_default_and_an_unknown_one_is_refused(
    checkpoint: Path, catalogue, scans
):
    settings = Settings(checkpoint=checkpoint, torch_threads=1, refine="none", bin="golden_bin")
    with TestClient(create_app(settings)) as c:
        wait_client_ready(c)
        assert c.get("/bins").json()["default"] == "golden_bin"
        status, body = post_predict(c, scan_upload(scans[0]))
        assert status == 200 and body["bin"]["name"] == "golden_bin"
    with pytest.raises(ValidationError, match="unknown bin 'nope'"):
        Settings(bin="nope")


def test_the_openapi_schema_documents_bin_and_fill(client):
    schema = client.get("/openapi.json").json()
    props = schema["components"]["schemas"]["PredictResponse"]["properties"]
    assert "bin" in props and "fill" in props
    fill = schema["components"]["schemas"]["FillInfo"]["properties"]
    assert {"level", "empty", "overfilled", "grid"} <= set(fill)
    params = {p["name"] for p in schema["paths"]["/predict"]["post"]["parameters"]}
    assert {"bin", "roi"} <= params
    assert "/bins" in schema["paths"]
