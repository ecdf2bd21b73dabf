"""The calibrated confidence: fitting, the verified threshold, files, lookup."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from binpose.refine.confidence import (
    DEFAULT_CALIBRATION_PATH,
    Calibration,
    CalibrationError,
    calibration_for,
    calibration_path_for,
    choose_threshold,
    fit_calibration,
    load_calibration,
)
from binpose.refine.verify import FEATURE_NAMES, Verification


def test_threshold_is_the_longest_prefix_at_the_precision():
    conf = np.array([0.99, 0.95, 0.9, 0.8, 0.7, 0.6])
    correct = np.array([True, True, True, False, True, False])
    t, precision, coverage = choose_threshold(conf, correct, 0.75)
    # prefixes: 1/1, 2/2, 3/3, 3/4=0.75, 4/5=0.8, 4/6: the longest at >= 0.75 is 5 poses
    assert (t, coverage) == (0.7, 5 / 6) and precision == pytest.approx(0.8)
    t, precision, coverage = choose_threshold(conf, correct, 1.0)
    assert (t, precision, coverage) == (0.9, 1.0, 0.5)


def test_threshold_keeps_ties_together_and_can_keep_nothing():
    conf = np.array([0.9, 0.9, 0.5])
    correct = np.array([True, False, True])
    # the first pose alone would be 100 % precise, but it ties with a wrong one
    assert choose_threshold(conf, correct, 1.0)[2] == 0.0
    assert choose_threshold(conf, correct, 1.0)[0] == 1.0


def _features(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Separable toy features: right poses have high inlier and low violation shares."""
    rng = np.random.default_rng(seed)
    correct = rng.random(n) < 0.6
    f = np.zeros((n, len(FEATURE_NAMES)))
    f[:, 0] = np.where(correct, rng.uniform(0.6, 0.95, n), rng.uniform(0.05, 0.7, n))
    f[:, 1] = np.where(correct, rng.uniform(0.0, 0.05, n), rng.uniform(0.02, 0.5, n))
    f[:, 2:6] = rng.uniform(0, 1, (n, 4))
    f[:, 6] = np.where(correct, rng.uniform(0.2, 0.8, n), rng.uniform(-0.5, 0.3, n))
    return f, correct


def test_fit_gives_probabilities_ordered_by_evidence_and_meets_its_precision():
    f, correct = _features(600, seed=1)
    cal = fit_calibration(f, correct, target_precision=0.99, info={"data": "toy"})
    conf = cal.confidence_from_features(f)
    assert np.all((conf >= 0) & (conf <= 1))
    assert conf[correct].mean() > 0.8 > 0.2 > conf[~correct].mean()
    kept = conf >= cal.threshold
    assert correct[kept].mean() >= 0.99
    assert cal.info["precision_at_threshold"] >= 0.99 and 0 < cal.info["coverage_at_threshold"] < 1
    # more inliers, everything else equal, is more confidence
    a, b = f[0].copy(), f[0].copy()
    a[0], b[0] = 0.3, 0.9
    assert cal.confidence_from_features(b)[0] > cal.confidence_from_features(a)[0]


def test_fit_refuses_one_sided_data():
    f, _ = _features(50, seed=2)
    with pytest.raises(CalibrationError, match="correct and wrong"):
        fit_calibration(f, np.ones(50, dtype=bool))


def test_save_load_round_trip_and_use_on_a_verification(tmp_path):
    f, correct = _features(300, seed=3)
    cal = fit_calibration(f, correct)
    path = cal.save(tmp_path / "best.calibration.json")
    back = load_calibration(path)
    assert back.coef == cal.coef and back.threshold == cal.threshold and back.source == str(path)
    v = Verification(
        0.8, 5000, 0.85, 0.05, 0.05, 0.05, 1.2, turn_margin=0.5, slide_margins=(0.1, 0.2, 0.3)
    )
    c = back.confidence(v)
    assert 0.0 <= c <= 1.0 and back.verified(c) == (c >= back.threshold)
    with pytest.raises(ValueError, match="turn_margin"):
        back.confidence(Verification(0.8, 5000, 0.85, 0.05, 0.05, 0.05, 1.2))


def test_a_calibration_of_fewer_features_uses_only_those(tmp_path):
    """A file fitted before a feature was added keeps working: it names its features."""
    f, correct = _features(300, seed=5)
    full = fit_calibration(f, correct)
    names = FEATURE_NAMES[:-1]
    older = dataclasses.replace(
        full,
        features=names,
        mean=full.mean[:-1],
        scale=full.scale[:-1],
        coef=full.coef[:-1],
    )
    back = load_calibration(older.save(tmp_path / "older.calibration.json"))
    assert back.features == names
    moved = f.copy()
    moved[:, -1] += 100.0  # the feature it does not use changes nothing
    assert np.allclose(back.confidence_from_features(f), back.confidence_from_features(moved))
    with pytest.raises(ValueError, match=r"\(N, "):
        back.confidence_from_features(f[:, :-1])
    with pytest.raises(ValueError, match="distinct names"):
        dataclasses.replace(full, features=("bogus", *FEATURE_NAMES[1:]))


@pytest.mark.parametrize(
    "content, match",
    [
        (None, "not found"),
        ("{not json", "not a readable"),
        ('{"format": "other"}', "not a binpose calibration"),
        ('{"format": "binpose-calibration/2", "features": ["x"]}', "invalid calibration"),
        # an earlier binpose's file: its weights mean other features
        ('{"format": "binpose-calibration/1", "features": ["x"]}', "fit it again"),
    ],
)
def test_bad_calibration_files_name_the_file(tmp_path, content, match):
    path = tmp_path / "c.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(CalibrationError, match=match) as info:
        load_calibration(path)
    assert str(path) in str(info.value)


def test_lookup_prefers_the_file_beside_the_checkpoint(tmp_path):
    ckpt = tmp_path / "best.pt"
    assert calibration_path_for(ckpt) == tmp_path / "best.calibration.json"
    shipped = calibration_for(ckpt)  # nothing beside it: binpose's own
    assert shipped.source == str(DEFAULT_CALIBRATION_PATH)
    f, correct = _features(300, seed=4)
    fit_calibration(f, correct).save(calibration_path_for(ckpt))
    assert calibration_for(ckpt).source == str(calibration_path_for(ckpt))
    calibration_path_for(ckpt).write_text("[]")  # a broken own file is an error, not ignored
    with pytest.raises(CalibrationError):
        calibration_for(ckpt)


def test_the_shipped_calibration_is_a_valid_one():
    cal = load_calibration(DEFAULT_CALIBRATION_PATH)
    assert isinstance(cal, Calibration) and 0.5 <= cal.threshold < 1.0
    info = json.loads(DEFAULT_CALIBRATION_PATH.read_text())["info"]
    assert info["precision_at_threshold"] >= info["target_precision"]
    assert "binpose calibrate" in info["command"]
