"""Calibration from the training set: folds, out-of-fold likelihoods, the search, the file and the command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from typer.testing import CliRunner

from modules.active_perception import ActivePerception
from perception.calibration import (
    Calibration,
    calibrate,
    clearly_better,
    fold_of_taps,
    load_calibration,
    out_of_fold_table,
    save_calibration,
    subset,
)
from perception.cli import dataset_app, experiment_app
from perception.dataset import TactileDataset, save_dataset
from perception.defaults import DEFAULT_SEED, load_default_datasets
from perception.exploration import DEFAULT_MAX_TAPS, fixation_target_mm
from perception.model import DEFAULT_BINS, DEFAULT_FLOOR, MeasurementModel
from perception.montecarlo import decisions_at, random_starts, simulate_trajectories
from perception.sensor import SensorParams, synthesize_pair
from tactile_mw.errors import ConfigError, DataError
from tactile_mw.module import build_module
from tactile_mw.testing import MockRuntime
from tests.perception.conftest import SECOND_SEED, SECOND_SENSOR, SMALL

Pair = tuple[TactileDataset, TactileDataset]


@pytest.fixture(scope="module")
def small_pair() -> Pair:
    return synthesize_pair(SMALL, seed=5)


def test_folds_hold_the_same_share_of_every_class(small_pair: Pair) -> None:
    train, _ = small_pair
    fold = fold_of_taps(train, 3)
    per_class = fold.reshape(train.n_positions, train.taps_per_position)
    for row in per_class:
        assert sorted(row.tolist()) == [0, 1, 2]
    held = subset(train, fold == 1)
    assert held.taps_per_position == 1
    assert np.array_equal(held.taps, train.taps[:, fold == 1])


def test_bad_folds_and_single_tap_sessions_say_what_to_do(small_pair: Pair) -> None:
    train, _ = small_pair
    with pytest.raises(ConfigError, match=r"folds: must be an integer in 2\.\.3"):
        fold_of_taps(train, 4)
    one_tap = subset(train, fold_of_taps(train, 3) == 0)
    with pytest.raises(ConfigError, match="at least 2 taps per position class"):
        fold_of_taps(one_tap, 2)


def test_every_tap_is_scored_by_a_model_that_never_saw_it(small_pair: Pair) -> None:
    train, _ = small_pair
    fold = fold_of_taps(train, 3)
    table = out_of_fold_table(train, fold, DEFAULT_BINS, DEFAULT_FLOOR)
    tap = int(np.flatnonzero(fold == 2)[0])
    without = MeasurementModel.from_dataset(subset(train, fold != 2))
    assert np.array_equal(
        table[0, tap], without.log_likelihood(train.taps[0, tap]).ravel().astype(np.float32)
    )
    seen = MeasurementModel.from_dataset(train).log_likelihood(train.taps[0, tap]).ravel()
    # A model that saw the tap finds it likelier: in-sample scoring would flatter every candidate.
    assert seen.max() > table[0, tap].max()


def test_clearly_better_needs_more_than_one_paired_standard_error() -> None:
    rng = np.random.default_rng(0)
    base = rng.random(400)
    assert not clearly_better(base + rng.normal(0, 0.01, 400) - 0.0001, base)
    assert clearly_better(base - 0.05, base)
    assert not clearly_better(base + 0.05, base)


def test_the_search_is_deterministic_and_reports_every_candidate(small_pair: Pair) -> None:
    train, _ = small_pair
    first = calibrate(train, trials=120, seed=3)
    again = calibrate(train, trials=120, seed=3)
    assert first == again
    stages = {candidate.stage for candidate in first.searched}
    assert stages == {"histogram", "target", "cap"}
    assert first.max_taps >= DEFAULT_MAX_TAPS
    assert first.target_position_mm in set(train.position_centres_mm.tolist())
    # Under the default budget the chosen setting decides no slower than the defaults on held-out trials.
    assert first.taps_budget == pytest.approx(first.default.taps)
    assert first.held_out.taps <= first.default.taps + 1e-9
    unbounded = calibrate(train, trials=120, seed=3, taps_budget=None)
    assert unbounded.taps_budget is None
    assert unbounded.held_out.angle_error_deg <= first.held_out.angle_error_deg + 1e-9


def test_the_file_round_trips_and_refuses_a_bad_or_foreign_one(tmp_path: Path, small_pair: Pair) -> None:
    train, test = small_pair
    calibration = calibrate(train, trials=60, seed=1, train_name="train.npz")
    path = save_calibration(calibration, tmp_path / "cal.json")
    assert load_calibration(path, train) == calibration
    model = calibration.build_model(train)
    assert model.n_bins == calibration.n_bins and model.floor == calibration.floor
    with pytest.raises(ConfigError, match="another training session"):
        load_calibration(path, test)
    with pytest.raises(ConfigError, match="tmw dataset calibrate TRAIN"):
        load_calibration(tmp_path / "missing.json")
    (tmp_path / "cut.json").write_text(path.read_text()[:40])
    with pytest.raises(DataError, match="is not JSON"):
        load_calibration(tmp_path / "cut.json")
    record = json.loads(path.read_text())
    record["n_bins"] = 0
    (tmp_path / "bad.json").write_text(json.dumps(record))
    with pytest.raises(DataError, match="n_bins"):
        load_calibration(tmp_path / "bad.json")
    record["n_bins"], record["surprise"] = 50, 1
    (tmp_path / "extra.json").write_text(json.dumps(record))
    with pytest.raises(DataError, match="surprise"):
        load_calibration(tmp_path / "extra.json")


def test_the_command_writes_the_file_and_reports_the_choice(tmp_path: Path, small_pair: Pair) -> None:
    train, _ = small_pair
    train_path = save_dataset(train, tmp_path / "train.npz")
    runner = CliRunner()
    result = runner.invoke(
        dataset_app, ["calibrate", str(train_path), "--trials", "60", "--threshold", "0.8"]
    )
    assert result.exit_code == 0, result.output
    written = load_calibration(tmp_path / "train.calibration.json", train)
    assert written.threshold == 0.8
    assert f"cap {written.max_taps} taps" in result.output
    assert "held out" in result.output and "defaults" in result.output
    bad = runner.invoke(dataset_app, ["calibrate", str(train_path), "--taps-budget", "fast"])
    assert bad.exit_code == 1
    assert "--taps-budget: expected default, none or a number" in bad.output
    missing = runner.invoke(dataset_app, ["calibrate", str(tmp_path / "none.npz")])
    assert missing.exit_code == 1 and "error:" in missing.output


def _test_set_errors(
    train: TactileDataset, test: TactileDataset, n_bins: int, floor: float, target: float, cap: int,
    threshold: float,
) -> npt.NDArray[np.float64]:  # fmt: skip
    model = MeasurementModel.from_dataset(train, n_bins=n_bins, floor=floor)
    table = model.log_likelihood_table(test)
    # Drawn at the widest cap and cut, so every setting sees the same starts and taps.
    start_angle, start_position, uniforms = random_starts(model, np.random.default_rng(11), 1500, 50)
    trajectories = simulate_trajectories(
        model, table, test, start_angle, start_position, uniforms=uniforms[:, :cap], mode="active",
        target_position_mm=target, stop_threshold=threshold,
    )  # fmt: skip
    return np.asarray(decisions_at(trajectories, threshold, model, test).angle_error_deg, dtype=np.float64)


@pytest.mark.slow
@pytest.mark.parametrize(("params", "seed"), [(SensorParams(), DEFAULT_SEED), (SECOND_SENSOR, SECOND_SEED)])
@pytest.mark.parametrize("threshold", [0.5, 0.9])
def test_calibrated_perception_is_at_least_as_accurate_as_the_defaults_on_the_test_set(
    params: SensorParams, seed: int, threshold: float
) -> None:
    train, test = load_default_datasets(params=params, seed=seed)
    calibration = calibrate(train, threshold=threshold, trials=800)
    default_target = fixation_target_mm(MeasurementModel.from_dataset(train), train.edge_offset_mm)
    default = _test_set_errors(
        train, test, DEFAULT_BINS, DEFAULT_FLOOR, default_target, DEFAULT_MAX_TAPS, threshold
    )
    chosen = _test_set_errors(
        train, test, calibration.n_bins, calibration.floor, calibration.target_position_mm,
        calibration.max_taps, threshold,
    )  # fmt: skip
    # Same starts and draws: compared trial by trial, the calibrated error is not clearly the larger.
    assert not clearly_better(default, chosen), (chosen.mean(), default.mean(), calibration)
    assert isinstance(calibration, Calibration)


def test_experiments_run_with_the_calibrated_model_and_record_it(tmp_path: Path, small_pair: Pair) -> None:
    train, test = small_pair
    train_path, test_path = (
        save_dataset(train, tmp_path / "train.npz"),
        save_dataset(test, tmp_path / "test.npz"),
    )
    calibration = calibrate(train, trials=60, seed=2, taps_budget=None, train_name=str(train_path))
    calibration = calibration.model_copy(update={"n_bins": 50, "max_taps": 30})  # differ from the defaults
    cal_path = save_calibration(calibration, tmp_path / "cal.json")
    args = ["active-discrimination", "--train", str(train_path), "--test", str(test_path), "--trials", "40"]
    result = CliRunner().invoke(
        experiment_app, [*args, "--calibration", str(cal_path), "--out", str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    config = json.loads((tmp_path / "active-discrimination.json").read_text())["config"]
    assert config["histogram_bins"] == 50 and config["max_taps"] == 30
    assert config["target_position_mm"] == calibration.target_position_mm
    assert config["calibration"]["n_bins"] == 50 and config["datasets"]["calibration"] == str(cal_path)
    # A calibration of another session is refused in one line.
    swapped = [
        *args[:1],
        "--train",
        str(test_path),
        "--test",
        str(train_path),
        "--calibration",
        str(cal_path),
    ]
    refused = CliRunner().invoke(experiment_app, swapped)
    assert refused.exit_code == 1 and "another training session" in refused.output


def test_the_live_module_reads_the_calibration_and_explicit_settings_win(
    tmp_path: Path, small_pair: Pair
) -> None:
    train, test = small_pair
    train_path = save_dataset(train, tmp_path / "train.npz")
    calibration = calibrate(train, trials=60, seed=2).model_copy(update={"n_bins": 64, "max_taps": 30})
    cal_path = save_calibration(calibration, tmp_path / "cal.json")
    config = {"train": str(train_path), "calibration": str(cal_path)}
    status = MockRuntime(build_module(ActivePerception, config)).command("status").data
    assert status["histogram"] == {"bins": 64, "floor": calibration.floor}
    assert status["max_taps"] == 30 and status["target_mm"] == calibration.target_position_mm
    given = MockRuntime(build_module(ActivePerception, {**config, "max_taps": 7, "target_mm": 3.0}))
    status = given.command("status").data
    assert status["max_taps"] == 7 and status["target_mm"] == 3.0 and status["histogram"]["bins"] == 64
    other = save_dataset(test, tmp_path / "test.npz")
    with pytest.raises(ConfigError, match="another training session"):
        MockRuntime(build_module(ActivePerception, {"train": str(other), "calibration": str(cal_path)}))
