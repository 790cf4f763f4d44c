"""The thesis architecture live: every module a process, and the same decisions as in-process."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perception.defaults import load_default_datasets
from perception.exploration import ContourFollower, PerceptionSettings, fixation_target_mm
from perception.infogain import InformationGainPolicy
from perception.model import MeasurementModel
from perception.strategies import StrategyConfig
from perception.world import Circle, DatasetTapSource, World
from tests.conftest import REPO
from tests.modules.apps import launch_app

APP = REPO / "configs" / "contour_following.yaml"


def launch(out: Path, *sets: str) -> dict:  # type: ignore[type-arg]
    return launch_app(APP, out, *sets)


def in_process(  # type: ignore[no-untyped-def]
    mode: str,
    threshold: float,
    seed: int,
    steps: int,
    radius: float = 22.9,
    step_mm: float = 2.0,
    strategy: str = "none",
    alpha: float | str = 0.0,
    repositioning: str = "fixation",
):
    train, test = load_default_datasets()
    model = MeasurementModel.from_dataset(train)
    world = World.for_dataset(Circle(radius), test)
    settings = PerceptionSettings(
        threshold=threshold,
        mode=mode,
        target_position_mm=fixation_target_mm(model, train.edge_offset_mm),  # type: ignore[arg-type]
    )
    follower = ContourFollower(
        model,
        world,
        DatasetTapSource(test),
        settings,
        step_mm=step_mm,
        strategy=StrategyConfig(strategy=strategy, alpha=alpha),  # type: ignore[arg-type]
        policy=InformationGainPolicy(model) if repositioning == "infogain" else None,
    )
    return follower.run(np.array([radius, 0.0]), steps, np.random.default_rng(seed))


@pytest.mark.parametrize(
    ("mode", "threshold", "seed", "strategy", "alpha", "repositioning"),
    [
        ("active", 0.9, 5, "none", 0.0, "fixation"),
        ("passive", 0.6, 2, "none", 0.0, "fixation"),
        ("active", 0.9, 3, "smc2", 0.7, "fixation"),
        ("active", 0.6, 4, "smc1", "adaptive", "fixation"),
        ("active", 0.9, 6, "none", 0.0, "infogain"),
    ],
)
def test_distributed_run_makes_the_in_process_decisions(
    tmp_path: Path,
    mode: str,
    threshold: float,
    seed: int,
    strategy: str,
    alpha: float | str,
    repositioning: str,
) -> None:
    n = 8 if strategy != "none" else 6
    results = launch(
        tmp_path,
        f"params.mode={mode}",
        f"params.threshold={threshold}",
        f"params.seed={seed}",
        f"params.max_steps={n}",
        f"params.strategy={strategy}",
        f"params.alpha={alpha}",
        f"params.repositioning={repositioning}",
    )
    assert results["reason"] == f"step budget of {n} spent"
    expected = in_process(
        mode, threshold, seed, n, strategy=strategy, alpha=alpha, repositioning=repositioning
    )
    got = results["steps"]
    assert len(got) == n
    for step, (live, reference) in enumerate(zip(got, expected, strict=True)):
        decision = reference.perception.decision
        where = f"step {step}"
        assert live["taps"] == decision.taps, where
        assert live["perceived_angle_deg"] == decision.angle_deg, where
        assert live["perceived_position_mm"] == decision.position_mm, where
        assert (live["x_mm"], live["y_mm"]) == tuple(reference.perception.pose), where
        assert live["angle_error_deg"] == pytest.approx(reference.angle_error_deg, abs=1e-9), where
    assert results["total_taps"] == sum(s.perception.decision.taps for s in expected)


def test_the_demo_follows_the_whole_circle(tmp_path: Path) -> None:
    results = launch(tmp_path)
    assert results["completed"] and results["reason"].startswith("contour closed")
    assert results["angle_error_deg"] < 10 and results["position_error_mm"] < 1.5
    assert (tmp_path / "contour.png").stat().st_size > 10_000
