"""Typed experiment results: the JSON round trip, and random streams keyed by name, not registry order."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from perception import experiments
from perception.experiments import registry
from perception.experiments.results import ActiveDiscriminationResult, EdgeDetectionResult, load_result
from perception.sensor import SensorParams, synthesize_pair
from tactile_mw.errors import ConfigError, DataError

SMALL = SensorParams(angle_step_deg=30.0, n_positions=6, taps_per_position=3)
OPTIONS = experiments.ExperimentOptions(trials=120, seed=4, thresholds=(0.0, 0.5, 0.9), examples=3)


@pytest.fixture(scope="module")
def context() -> experiments.Context:
    return experiments.prepare(*synthesize_pair(SMALL, seed=2))


def test_result_json_round_trips_through_its_model(context: experiments.Context, tmp_path: Path) -> None:
    result = experiments.run("edge-detection", context, OPTIONS)
    assert isinstance(result, EdgeDetectionResult)
    path = experiments.results_path(tmp_path, result.experiment)
    path.write_text(json.dumps(result.to_json()))
    loaded = load_result(path)
    assert isinstance(loaded, EdgeDetectionResult)
    assert loaded.to_json() == json.loads(path.read_text())
    record = loaded.modes["active"][1]
    assert record.threshold == 0.5 and record.edge_reached_fraction is not None
    assert loaded.example("active", "high").threshold == OPTIONS.high_threshold
    # A field an experiment does not measure stays out of its JSON.
    assert "offset_error_mm" not in result.to_json()["modes"]["active"][0]


def test_streams_do_not_depend_on_the_registry_order(
    context: experiments.Context, monkeypatch: pytest.MonkeyPatch
) -> None:
    first = experiments.run("active-discrimination", context, OPTIONS)
    monkeypatch.setattr(registry, "EXPERIMENTS", dict(reversed(list(registry.EXPERIMENTS.items()))))
    again = experiments.run("active-discrimination", context, OPTIONS)
    assert isinstance(first, ActiveDiscriminationResult) and isinstance(again, ActiveDiscriminationResult)
    assert first.modes == again.modes
    # infogain's fixation curve is active-discrimination's active curve: the same named stream.
    infogain = experiments.run("infogain", context, OPTIONS)
    assert infogain.modes["active"] == first.modes["active"]


def test_unknown_stream_and_bad_result_file_fail_clearly(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="STREAM_KEYS"):
        experiments.experiment_stream(0, "fusion")
    bad = tmp_path / "bad.json"
    bad.write_text('{"modes": {}}')
    with pytest.raises(DataError, match="not an experiment result"):
        load_result(bad)
