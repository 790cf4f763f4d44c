"""End to end: ``tmw experiment all`` on a tiny synthetic pair writes the documented results, and the
thesis's findings hold even at this size."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from perception.cli import dataset_app, experiment_app
from perception.experiments import EXPERIMENTS, THRESHOLDS

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("data")
    synth = ["synth", "--out", str(folder), "--seed", "4", "--angle-step", "30", "--positions", "9"]
    assert CliRunner().invoke(dataset_app, [*synth, "--taps-per-position", "3"]).exit_code == 0
    return folder


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory, data: Path) -> Path:
    out = tmp_path_factory.mktemp("results")
    runner = CliRunner()
    arguments = ["all", "--train", str(data / "train.npz"), "--test", str(data / "test.npz")]
    result = runner.invoke(experiment_app, [*arguments, "--trials", "300", "--seed", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


def _record(result: dict, mode: str, threshold: float) -> dict:
    return next(r for r in result["modes"][mode] if abs(r["threshold"] - threshold) < 1e-9)


CHAPTERS_3_4 = ("passive-discrimination", "active-discrimination", "edge-detection", "contour-following")


def test_every_experiment_writes_json_png_and_markdown(results: Path) -> None:
    for name in EXPERIMENTS:
        result = json.loads((results / f"{name}.json").read_text())
        assert result["experiment"] == name
        modes = {
            "adaptive": ("smc1", "smc2"),
            "infogain": ("active", "infogain"),
            "fingertips": ("1 fingertip", "2 fingertips", "3 fingertips"),
        }.get(name, ("passive", "active") if name in CHAPTERS_3_4 else ("active",))
        for mode in modes:
            thresholds = [r["threshold"] for r in result["modes"][mode]]
            repeats = len(thresholds) // len(THRESHOLDS)  # one curve per alpha (chapter 5) or variant (6)
            assert thresholds == list(THRESHOLDS) * repeats and repeats >= 1
            for record in result["modes"][mode]:
                for key in ("angle_error_deg", "position_error_mm", "reaction_time_taps"):
                    assert record[key] >= 0.0
                if name in ("smc1", "smc2", "adaptive"):
                    assert "alpha" in record
        report = (results / f"{name}.md").read_text()
        assert "| quantity | ours | thesis |" in report
        for line in report.splitlines():
            if line.startswith("!["):
                assert (results / line.split("(")[1].rstrip(")")).stat().st_size > 5_000
    assert "Passive vs active discrimination" in (results / "summary.md").read_text()


def test_findings_active_beats_passive_and_threshold_trades_speed(results: Path) -> None:
    discrimination = json.loads((results / "active-discrimination.json").read_text())
    passive, active = _record(discrimination, "passive", 0.9), _record(discrimination, "active", 0.9)
    assert active["angle_error_deg"] < 0.5 * passive["angle_error_deg"]
    assert active["reaction_time_taps"] < passive["reaction_time_taps"]
    low, high = _record(discrimination, "active", 0.0), _record(discrimination, "active", 0.99)
    assert high["angle_error_deg"] < low["angle_error_deg"]
    assert high["reaction_time_taps"] > low["reaction_time_taps"]

    edges = json.loads((results / "edge-detection.json").read_text())
    assert (
        _record(edges, "active", 0.99)["edge_reached_fraction"]
        > _record(edges, "passive", 0.99)["edge_reached_fraction"]
    )

    contours = json.loads((results / "contour-following.json").read_text())
    assert (
        _record(contours, "active", 0.99)["angle_error_deg"]
        < _record(contours, "passive", 0.99)["angle_error_deg"]
    )


def test_centre_of_the_fingertip_perceives_best(results: Path) -> None:
    passive = json.loads((results / "passive-discrimination.json").read_text())["by_position"]["passive"]
    errors = passive["best_angle_error_deg"]
    middle = len(errors) // 2
    assert min(errors[middle - 2 : middle + 3]) < min(errors[0], errors[-1])


def test_one_sided_dataset_options_are_a_user_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(experiment_app, ["edge-detection", "--train", str(tmp_path / "t.npz")])
    assert result.exit_code == 1
    assert "give both --train and --test" in result.output


def _chapter4(result: dict) -> list[dict]:
    return [
        {k: v for k, v in r.items() if k != "alpha"} for r in result["modes"]["active"] if r["alpha"] == 0.0
    ]


def test_alpha_zero_is_chapter_4_exactly_and_smc1_is_faster(
    data: Path, results: Path, tmp_path: Path
) -> None:
    smc1, smc2 = (json.loads((results / f"{name}.json").read_text()) for name in ("smc1", "smc2"))
    assert smc1["object"] == smc2["object"] == "class-circle"
    assert _chapter4(smc1) == _chapter4(smc2)  # the same runs of the class-built circle
    taps = smc1["ours"]["mean_reaction_time_taps_by_alpha"]
    assert taps["1"] < taps["0.5"] < taps["0"]
    # On the geometric circle the runs are contour-following's: alpha 0 is its active curve exactly.
    datasets = ["--train", str(data / "train.npz"), "--test", str(data / "test.npz")]
    common = [*datasets, "--trials", "300", "--seed", "1", "--out", str(tmp_path), "--object", "circle"]
    result = CliRunner().invoke(experiment_app, ["smc2", *common])
    assert result.exit_code == 0, result.output
    geometric = json.loads((tmp_path / "smc2.json").read_text())
    assert geometric["object"] == "circle"
    contour = json.loads((results / "contour-following.json").read_text())["objects"]["circle"]["modes"]
    assert _chapter4(geometric) == contour["active"]


def test_adaptive_reports_the_forward_model_and_alpha_along_the_exploration(results: Path) -> None:
    adaptive = json.loads((results / "adaptive.json").read_text())
    for strategy in ("smc1", "smc2"):
        along = adaptive["along_exploration"][strategy]
        assert len(along["alpha"]) == len(along["forward_model_error_deg"]) == len(THRESHOLDS)
        steps = adaptive["config"]["contour_steps"]
        assert all(len(trace) == steps for trace in along["alpha"])
        assert all(0.0 <= value <= 1.0 for trace in along["alpha"] for value in trace)
        assert {r["variant"] for r in adaptive["modes"][strategy]} == {"non-adaptive", "ideal", "adaptive"}


def test_contour_following_runs_with_a_strategy_from_the_command_line(
    data: Path, results: Path, tmp_path: Path
) -> None:
    datasets = ["--train", str(data / "train.npz"), "--test", str(data / "test.npz")]
    common = [*datasets, "--trials", "300", "--seed", "1", "--out", str(tmp_path)]
    result = CliRunner().invoke(
        experiment_app, ["contour-following", *common, "--strategy", "smc1", "--alpha", "0.7"]
    )
    assert result.exit_code == 0, result.output
    with_strategy = json.loads((tmp_path / "contour-following.json").read_text())
    assert with_strategy["config"]["strategy"] == {
        "strategy": "smc1",
        "alpha": 0.7,
        "delta_classes": None,
        "assessment": "evidence",
    }
    plain = json.loads((results / "contour-following.json").read_text())
    assert plain["config"]["strategy"]["strategy"] == "none"
    faster = _record(with_strategy, "active", 0.9)["reaction_time_taps"]
    assert faster < _record(plain, "active", 0.9)["reaction_time_taps"]


def test_adaptive_runs_a_rejected_reading_and_says_so(data: Path, tmp_path: Path) -> None:
    datasets = ["--train", str(data / "train.npz"), "--test", str(data / "test.npz")]
    common = [*datasets, "--trials", "300", "--seed", "1", "--out", str(tmp_path)]
    result = CliRunner().invoke(experiment_app, ["adaptive", *common, "--assessment", "posterior"])
    assert result.exit_code == 0, result.output
    adaptive = json.loads((tmp_path / "adaptive.json").read_text())
    assert adaptive["config"]["strategy"]["assessment"] == "posterior"
    report = (tmp_path / "adaptive.md").read_text()
    assert "alpha_t judged by the `posterior` reading of eqs. 6.11-6.15, not ours." in report


def test_bad_strategy_options_are_a_user_error(data: Path, tmp_path: Path) -> None:
    datasets = ["--train", str(data / "train.npz"), "--test", str(data / "test.npz"), "--out", str(tmp_path)]
    result = CliRunner().invoke(
        experiment_app, ["contour-following", *datasets, "--strategy", "smc1", "--alpha", "2"]
    )
    assert result.exit_code == 1
    assert "alpha" in result.output
    result = CliRunner().invoke(experiment_app, ["smc1", *datasets, "--object", "square"])
    assert result.exit_code == 1
    assert "object" in result.output
    result = CliRunner().invoke(experiment_app, ["adaptive", *datasets, "--assessment", "guess"])
    assert result.exit_code == 1
    assert "assessment: must be one of evidence, posterior, as-written, got 'guess'" in result.output
