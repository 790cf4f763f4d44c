"""The other applications of configs/: data collection, edge detection, a straight edge."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perception.dataset import load_dataset
from perception.model import MeasurementModel
from tactile_mw.errors import ConfigError
from tactile_mw.launcher import load_application
from tests.conftest import REPO
from tests.modules.apps import launch_app


def test_collect_dataset_writes_a_dataset_the_perception_library_trains_on(tmp_path: Path) -> None:
    results = launch_app(
        REPO / "configs" / "collect_dataset.yaml",
        tmp_path,
        "params.n_angles=4",
        "params.n_taps=20",
        "params.taps_per_position=5",
    )
    assert results["completed"], results["reason"]
    assert results["total_taps"] == 4 * 20
    dataset = load_dataset(tmp_path / "dataset.npz")
    assert dataset.taps.shape == (4, 20, 12, 100) and dataset.n_positions == 4
    assert dataset.angles_deg.tolist() == [0.0, 90.0, 180.0, 270.0]
    # On the flat (first taps) the pad presses everywhere; in the air (last taps) nothing does.
    assert dataset.taps[:, 0].mean() > dataset.taps[:, -1].mean()
    model = MeasurementModel.from_dataset(dataset)
    likelihood = model.log_likelihood(dataset.taps[2, 0])
    assert likelihood.shape == (4, 4) and np.isfinite(likelihood).all()


def test_edge_detection_ends_with_a_decision(tmp_path: Path) -> None:
    results = launch_app(REPO / "configs" / "edge_detection.yaml", tmp_path)
    assert results["completed"] and results["reason"].startswith("edge detected")
    (step,) = results["steps"]
    assert step["taps"] >= 1 and step["true_position_mm"] is not None


def test_contour_of_a_line_keeps_its_angle(tmp_path: Path) -> None:
    results = launch_app(REPO / "configs" / "contour_line.yaml", tmp_path, "params.max_steps=8")
    assert results["reason"] == "step budget of 8 spent"
    assert results["angle_error_deg"] < 10
    # The distance from the edge (along its 45-degree normal) stays in the band while the steps go along it.
    across = [(s["x_mm"] + s["y_mm"]) / 2**0.5 for s in results["steps"]]
    along = [(s["y_mm"] - s["x_mm"]) / 2**0.5 for s in results["steps"]]
    assert max(across) - min(across) < 3.0 and along[-1] - along[0] > 8.0


def test_ground_truth_without_a_world_is_refused_at_load() -> None:
    # Replay has no simulated world: asking its controller for ground truth would make every decision
    # wait for a truth that never comes. The load says which field and what to do instead.
    replay = REPO / "configs" / "replay.yaml"
    assert load_application(replay).modules["controller"].config["ground_truth"] is False
    with pytest.raises(
        ConfigError, match=r"modules\.controller\.config\.ground_truth: true, but inputs\.world"
    ):
        load_application(replay, ["modules.controller.config.ground_truth=true"])
