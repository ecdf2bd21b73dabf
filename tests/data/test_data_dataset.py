"""BinScanDataset on real files: the one-path guarantee, caching, seeding, DataLoader
workers, and errors that name the file."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from binpose.data import (
    AugmentConfig,
    BinScanDataset,
    InputSpec,
    ResizedScans,
    compute_normalisation,
    compute_spec,
    make_label,
    prepare_input,
)
from binpose.errors import ScanFormatError
from binpose.scans import read_scan, write_scan

W, H = 32, 24


@pytest.fixture(scope="module")
def scan_paths(tmp_path_factory, make_bin_scan):
    """Six real scans (EXR + PNG + annotation) of 64 x 48 pixels in two scenes."""
    root = tmp_path_factory.mktemp("root")
    rng = np.random.default_rng(0)
    paths = []
    for k in range(6):
        scan = make_bin_scan(rng, 64, 48)
        scene = root / ("real" if k < 4 else "dataset0")
        paths.append(
            write_scan(scene, k, scan.xyz, scan.intensity, scan.T_cam_bin, synthetic=k >= 4)
        )
    return paths


@pytest.fixture(scope="module")
def spec(scan_paths):
    return compute_spec(scan_paths, W, H, "xyzi", workers=2)


def test_dataset_gives_exactly_prepare_input(scan_paths, spec):
    ds = BinScanDataset(scan_paths, spec)
    assert len(ds) == 6 and ds.paths == scan_paths
    for i, path in enumerate(scan_paths):
        item = ds[i]
        assert set(item) == {"input", "R", "t", "index"} and item["index"] == i
        x = item["input"]
        assert isinstance(x, torch.Tensor) and x.dtype == torch.float32
        assert tuple(x.shape) == (4, H, W)
        scan = read_scan(path)
        np.testing.assert_array_equal(x.numpy(), prepare_input(scan, spec))  # one path
        R, t = make_label(scan)
        assert item["R"].dtype == torch.float32 and tuple(item["R"].shape) == (3, 3)
        np.testing.assert_array_equal(item["R"].numpy(), R.astype(np.float32))
        np.testing.assert_array_equal(item["t"].numpy(), t.astype(np.float32))
    np.testing.assert_array_equal(ds[-1]["input"], ds[5]["input"])
    with pytest.raises(IndexError, match="out of range"):
        ds[6]


def test_in_memory_scans_and_cache_give_the_same_dataset(scan_paths, spec):
    scans = [read_scan(p) for p in scan_paths]
    by_scans = BinScanDataset(scans, spec, workers=0)
    cache = ResizedScans.for_spec(scan_paths, spec)
    by_cache = BinScanDataset(cache, spec)
    for i in range(6):
        np.testing.assert_array_equal(by_scans[i]["input"], by_cache[i]["input"])
    assert cache.synthetic.tolist() == [False] * 4 + [True] * 2


def test_compute_spec_uses_valid_pixels_of_the_resized_training_scans(scan_paths, spec):
    scans = [read_scan(p) for p in scan_paths]
    mean, std = compute_normalisation(scans, "xyzi", W, H)
    assert spec.mean == pytest.approx(mean, rel=1e-12) and spec.std == pytest.approx(std)
    assert spec.shape == (4, H, W) and spec.resize == "area"
    cache = ResizedScans.from_items(scan_paths, W, H, with_intensity=True)
    assert compute_spec(cache, W, H, "xyzi") == spec  # no file read again
    xyz_only = compute_spec(cache, W, H, "xyz")
    assert xyz_only.mean == spec.mean[:3]
    with pytest.raises(ValueError, match="32x24 but the spec is 16x12"):
        compute_spec(cache, 16, 12, "xyz")


def test_augmentation_is_seeded_per_epoch_and_index(scan_paths, spec):
    ds = BinScanDataset(scan_paths, spec, augment=AugmentConfig(), seed=3)
    a, b = ds[2], ds[2]
    np.testing.assert_array_equal(a["input"], b["input"])
    np.testing.assert_array_equal(a["R"], b["R"])
    plain = BinScanDataset(scan_paths, spec)[2]
    assert not torch.equal(a["input"], plain["input"])
    ds.set_epoch(1)
    assert ds.epoch == 1
    c = ds[2]
    assert not torch.equal(a["input"], c["input"]) and not torch.equal(a["R"], c["R"])
    other_seed = BinScanDataset(scan_paths, spec, augment=AugmentConfig(), seed=4)
    other_seed.set_epoch(1)
    assert not torch.equal(other_seed[2]["input"], c["input"])
    # Augmented labels are canonical and the points stay where the label says (noise off).
    R = c["R"].numpy()
    assert R[0, 1] >= 0
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-5)


def test_dataloader_workers_reproduce_the_single_process_batches(scan_paths, spec):
    cfg = AugmentConfig()
    reference = BinScanDataset(scan_paths, spec, augment=cfg, seed=1)
    expected = {}
    for epoch in (0, 1):
        reference.set_epoch(epoch)
        expected[epoch] = torch.stack([reference[i]["input"] for i in range(6)])

    ds = BinScanDataset(scan_paths, spec, augment=cfg, seed=1)
    loader = DataLoader(ds, batch_size=3, num_workers=2, persistent_workers=True)
    for epoch in (0, 1):
        ds.set_epoch(epoch)  # reaches the running workers through shared memory
        batches = list(loader)
        got = torch.cat([b["input"] for b in batches])
        assert torch.cat([b["index"] for b in batches]).tolist() == list(range(6))
        torch.testing.assert_close(got, expected[epoch], rtol=0, atol=0)
    assert not torch.equal(expected[0], expected[1])


def test_errors_name_the_file(tmp_path, scan_paths, spec, make_bin_scan):
    scan = make_bin_scan(np.random.default_rng(9), 64, 48)
    exr = write_scan(tmp_path / "s", 3, scan.xyz, scan.intensity)  # no annotation
    with pytest.raises(ScanFormatError, match=r"scan_003_positions\.exr.*no annotation"):
        BinScanDataset([*scan_paths[:2], exr], spec)
    no_texture = write_scan(tmp_path / "s", 4, scan.xyz, None, scan.T_cam_bin)
    with pytest.raises(ScanFormatError, match=r"scan_004\.txt.*no intensity"):
        BinScanDataset([no_texture], spec, workers=0)
    with pytest.raises(ScanFormatError, match=r"scan_005\.txt"):
        BinScanDataset([tmp_path / "s" / "scan_005.txt"], spec)
    cache = ResizedScans.from_items(scan_paths[:2], W, H)  # no intensity cached
    with pytest.raises(ValueError, match="intensity"):
        BinScanDataset(cache, spec)
    other = InputSpec(W, H, "xyz", spec.mean[:3], spec.std[:3], resize="nearest")
    with pytest.raises(ValueError, match="resized with"):
        BinScanDataset(cache, other)
    with pytest.raises(ValueError, match="items must be"):
        BinScanDataset([42], spec)
    with pytest.raises(ValueError, match="at least one"):
        BinScanDataset([], spec)


def test_caching_shows_a_progress_bar(scan_paths, spec, capsys):
    BinScanDataset(scan_paths, spec, progress=True, workers=0)
    assert "caching scans" in capsys.readouterr().err
