"""The cached default datasets and the ``tmw dataset`` commands."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from perception.cli import dataset_app, experiment_app
from perception.dataset import load_dataset
from perception.defaults import default_dataset_paths, load_default_datasets
from perception.sensor import SensorParams, synthesize_pair

from .test_dataset import flip_byte_in_member

TINY = replace(SensorParams(), angle_step_deg=90.0, n_positions=3, taps_per_position=2)
TINY_OPTIONS = ["--angle-step", "90", "--positions", "3", "--taps-per-position", "2"]


def test_default_pair_is_generated_once_and_cached(tmp_path: Path) -> None:
    train_path, test_path = default_dataset_paths(params=TINY, seed=3, cache_dir=tmp_path)
    assert train_path.parent.parent == tmp_path
    stamp = train_path.stat().st_mtime_ns
    again = default_dataset_paths(params=TINY, seed=3, cache_dir=tmp_path)
    assert again == (train_path, test_path)
    assert train_path.stat().st_mtime_ns == stamp
    other, _ = default_dataset_paths(params=TINY, seed=4, cache_dir=tmp_path)
    assert other.parent != train_path.parent


def test_damaged_cache_is_regenerated(tmp_path: Path) -> None:
    train_path, _ = default_dataset_paths(params=TINY, seed=3, cache_dir=tmp_path)
    train_path.write_bytes(b"broken")
    train, test = load_default_datasets(params=TINY, seed=3, cache_dir=tmp_path)
    assert train.taps.shape == (4, 6, 12, 100)
    assert test.meta["session"] == "test"


def test_synth_info_plot(tmp_path: Path) -> None:
    runner = CliRunner()
    result = runner.invoke(dataset_app, ["synth", "--out", str(tmp_path), "--seed", "2", *TINY_OPTIONS])
    assert result.exit_code == 0, result.output
    train = load_dataset(tmp_path / "train.npz")
    assert train.taps.shape == (4, 6, 12, 100)
    assert train.meta["seed"] == 2

    result = runner.invoke(dataset_app, ["info", str(tmp_path / "test.npz")])
    assert result.exit_code == 0
    assert "classes    12 = 4 angles x 3 positions of 2 taps" in result.output

    result = runner.invoke(dataset_app, ["plot", str(tmp_path / "train.npz"), "--out", str(tmp_path / "png")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "png" / "train.png").stat().st_size > 10_000
    result = runner.invoke(
        dataset_app, ["plot", str(tmp_path / "train.npz"), "--out", str(tmp_path / "all"), "--all-angles"]
    )
    assert result.exit_code == 0, result.output
    assert [p.name for p in (tmp_path / "all").iterdir()] == ["train-1.png"]


def test_user_errors_are_one_line_and_exit_1(tmp_path: Path) -> None:
    runner = CliRunner()
    result = runner.invoke(dataset_app, ["info", str(tmp_path / "missing.npz")])
    assert result.exit_code == 1
    assert "no such dataset file" in result.output
    result = runner.invoke(dataset_app, ["synth", "--out", str(tmp_path), "--angle-step", "7"])
    assert result.exit_code == 1
    assert "angle_step_deg: must divide 360" in result.output
    for sensor, says in (
        ("jitter=0.2", "NAME one of"),
        ("depth_jitter_mm", "NAME one of"),
        ("depth_jitter_mm=lots", "depth_jitter_mm: must be a number"),
        ("n_samples=1.5", "n_samples: must be an integer"),
        ("depth_jitter_mm=-1", "sensor.depth_jitter_mm: must be a non-negative number"),
        ("n_positions=4", "give it with --positions"),
    ):
        result = runner.invoke(dataset_app, ["synth", "--out", str(tmp_path), "--sensor", sensor])
        assert result.exit_code == 1 and says in result.output, (sensor, result.output)
        assert len(result.output.strip().splitlines()) == 1


def test_synth_takes_other_sensor_parameters_and_records_them(tmp_path: Path) -> None:
    """A harder sensor from the command line: the datasets differ from the default's, as generated in
    Python with the same parameters, and their meta says which parameters made them."""
    args = ["synth", "--out", str(tmp_path), *TINY_OPTIONS, "--sensor", "depth_jitter_mm=0.35"]
    result = CliRunner().invoke(dataset_app, [*args, "--sensor", "noise_counts=2"])
    assert result.exit_code == 0, result.output
    train = load_dataset(tmp_path / "train.npz")
    expected, _ = synthesize_pair(replace(TINY, depth_jitter_mm=0.35, noise_counts=2.0), seed=0)
    default, _ = synthesize_pair(TINY, seed=0)
    assert np.array_equal(train.taps, expected.taps) and not np.array_equal(train.taps, default.taps)
    assert train.meta["sensor_params"]["depth_jitter_mm"] == 0.35
    assert train.meta["sensor_params"]["noise_counts"] == 2.0


def test_a_damaged_dataset_is_a_one_line_error_with_what_to_do(tmp_path: Path) -> None:
    runner = CliRunner()
    assert runner.invoke(dataset_app, ["synth", "--out", str(tmp_path), *TINY_OPTIONS]).exit_code == 0
    damaged = flip_byte_in_member(tmp_path / "train.npz", "taps.npy")
    for args in (
        ["info", str(damaged)],
        ["plot", str(damaged), "--out", str(tmp_path / "png")],
    ):
        result = runner.invoke(dataset_app, args)
        assert result.exit_code == 1 and isinstance(result.exception, SystemExit), result.output
        lines = result.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), result.output
        assert "is not a readable dataset" in lines[0] and "tmw dataset synth" in lines[0]
    result = runner.invoke(
        experiment_app,
        ["edge-detection", "--train", str(damaged), "--test", str(tmp_path / "test.npz"), "--trials", "10"],
    )
    assert result.exit_code == 1 and isinstance(result.exception, SystemExit), result.output
    assert result.output.strip().splitlines()[-1].startswith("error: ")
    assert "train.npz is not a readable dataset" in result.output


def test_the_group_help_names_what_each_command_does() -> None:
    result = CliRunner().invoke(dataset_app, ["--help"])
    assert result.exit_code == 0
    assert "inspect" not in result.output
    for what in ("synthesise a pair (synth)", "summarise a file (info)", "draw its taps (plot)"):
        assert what in " ".join(result.output.split()), result.output
