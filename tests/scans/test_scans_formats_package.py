"""binpose.scans.formats is a package (one module per format); every name that was
importable from the former single module still is, and is the same object."""

from __future__ import annotations

import importlib

import pytest

import binpose.scans
import binpose.scans.formats as formats

NAMES = [
    "SCAN_SUFFIXES",
    "MissingSizeError",
    "Size",
    "collect_scan_paths",
    "decode_any_scan",
    "intensity_beside",
    "intensity_to_unit",
    "parse_size",
    "read_any_scan",
    "read_pcd",
    "read_ply",
    "scan_kind",
]

HOME = {
    "read_any_scan": "dispatch",
    "decode_any_scan": "dispatch",
    "intensity_beside": "dispatch",
    "read_pcd": "pcd",
    "read_ply": "ply",
    "collect_scan_paths": "collect",
    "SCAN_SUFFIXES": "collect",
    "parse_size": "_common",
    "scan_kind": "_common",
    "MissingSizeError": "_common",
}


def test_the_former_names_are_importable_from_the_package():
    assert sorted(formats.__all__) == sorted(NAMES)
    for name in NAMES:
        assert getattr(formats, name) is not None
    namespace: dict[str, object] = {}
    exec(f"from binpose.scans.formats import {', '.join(NAMES)}", namespace)
    assert all(name in namespace for name in NAMES)


@pytest.mark.parametrize(("name", "module"), sorted(HOME.items()))
def test_each_name_lives_in_its_format_module(name, module):
    home = importlib.import_module(f"binpose.scans.formats.{module}")
    assert getattr(home, name) is getattr(formats, name)


def test_binpose_scans_re_exports_the_same_objects():
    for name in ("SCAN_SUFFIXES", "MissingSizeError", "collect_scan_paths", "decode_any_scan",
                 "parse_size", "read_any_scan", "scan_kind"):  # fmt: skip
        assert getattr(binpose.scans, name) is getattr(formats, name)
    from binpose.scans.images import intensity_to_unit

    assert formats.intensity_to_unit is intensity_to_unit
    from binpose.errors import ScanFormatError

    assert issubclass(formats.MissingSizeError, ScanFormatError)
