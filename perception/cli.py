"""``tmw dataset ...`` and ``tmw experiment ...``: thin commands over the perception library.

``tmw`` mounts :data:`dataset_app` and :data:`experiment_app` from the ``tactile_mw.commands`` entry points.
User errors print one line and exit with code 1.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any, Literal

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from perception import experiments
from perception.calibration import load_calibration
from perception.dataset import load_dataset, save_dataset
from perception.defaults import default_dataset_paths
from perception.episode import DEFAULT_MAX_TAPS
from perception.sensor import SensorParams, synthesize_pair
from perception.strategies import ADAPTIVE, StrategyConfig
from tactile_mw.errors import ConfigError, TmwError

dataset_app = typer.Typer(
    help="Tactile datasets (.npz): synthesise a pair (synth), summarise a file (info), draw its taps (plot).",
    no_args_is_help=True,
)
experiment_app = typer.Typer(help="The thesis's offline experiments (chapters 3 to 6).", no_args_is_help=True)


def _fail(error: Exception) -> typer.Exit:
    typer.echo(f"error: {error}", err=True)
    return typer.Exit(code=1)


# --- tmw dataset --------------------------------------------------------------------------------------------
@dataset_app.command("synth")
def synth(
    out: Annotated[Path, typer.Option("--out", help="folder to write train.npz and test.npz into")],
    seed: Annotated[int, typer.Option(help="seed of the sensor and of both sessions")] = 0,
    angle_step: Annotated[float, typer.Option(help="degrees between edge angles (must divide 360)")] = 5.0,
    positions: Annotated[int, typer.Option(help="position classes per angle")] = 18,
    taps_per_position: Annotated[int, typer.Option(help="taps per position class")] = 5,
    sensor: Annotated[
        list[str] | None,
        typer.Option(
            "--sensor",
            metavar="NAME=VALUE",
            help="another value for one of the sensor's parameters (perception.sensor.SensorParams), e.g. "
            "depth_jitter_mm=0.2 for a harder dataset; repeat for several",
        ),
    ] = None,
) -> None:
    """Synthesise a training and a test session of the synthetic iCub fingertip."""
    try:
        params = replace(
            SensorParams(),
            angle_step_deg=angle_step,
            n_positions=positions,
            taps_per_position=taps_per_position,
            **_sensor_overrides(sensor or []),
        )
        train, test = synthesize_pair(params, seed=seed)
        for name, dataset in (("train", train), ("test", test)):
            path = save_dataset(dataset, out / f"{name}.npz")
            typer.echo(f"wrote {path}  {' x '.join(str(n) for n in dataset.taps.shape)}")
    except (TmwError, OSError) as error:
        raise _fail(error) from None


def _sensor_overrides(items: list[str]) -> dict[str, Any]:
    """``NAME=VALUE`` items for :class:`SensorParams`'s numeric fields; the sensor checks the values."""
    as_options = {"angle_step_deg": "--angle-step", "n_positions": "--positions",
                  "taps_per_position": "--taps-per-position"}  # fmt: skip
    numeric = {
        name: type(value)
        for name, value in vars(SensorParams()).items()
        if isinstance(value, int | float) and not isinstance(value, bool) and name not in as_options
    }
    overrides: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if name in as_options:
            raise ConfigError(f"--sensor {name}: give it with {as_options[name]}")
        if not sep or name not in numeric:
            raise ConfigError(
                f"--sensor {item!r}: give NAME=VALUE with NAME one of {', '.join(sorted(numeric))}"
            )
        try:
            overrides[name] = numeric[name](text.strip())
        except ValueError:
            kind = "an integer" if numeric[name] is int else "a number"
            raise ConfigError(f"--sensor {name}: must be {kind}, got {text.strip()!r}") from None
    return overrides


@dataset_app.command("info")
def info(
    file: Annotated[Path, typer.Argument(help="a dataset .npz file")],
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as JSON")] = False,
) -> None:
    """Summarise a dataset file (shapes, class grid, value range, generator)."""
    try:
        summary = load_dataset(file).summary()
    except TmwError as error:
        raise _fail(error) from None
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
        return
    meta = summary.pop("meta")
    typer.echo(f"{file}")
    shape = " x ".join(str(n) for n in summary["shape"])
    typer.echo(f"  taps       {shape} (angles x taps x taxels x samples), uint8")
    typer.echo(
        f"  classes    {summary['n_classes']} = {summary['n_angles']} angles"
        f" x {summary['n_positions']} positions of {summary['taps_per_position']} taps"
    )
    first, last = summary["angles_deg"]
    typer.echo(f"  angles     {first:g} .. {last:g} deg")
    first, last = summary["offsets_mm"]
    typer.echo(
        f"  offsets    {first:g} .. {last:g} mm, position classes {summary['position_width_mm']:g} mm wide,"
        f" edge under the centre at {summary['edge_offset_mm']:g} mm"
    )
    typer.echo(f"  sampling   {summary['sample_rate_hz']:g} Hz, {summary['tap_duration_s']:g} s per tap")
    typer.echo(
        f"  values     mean {summary['value_mean']:.1f}, max {summary['value_max']},"
        f" {100 * summary['fraction_zero']:.1f}% zero"
    )
    if meta:
        described = {key: meta[key] for key in ("sensor", "session", "seed") if key in meta}
        typer.echo(f"  meta       {json.dumps(described)}")


@dataset_app.command("plot")
def plot(
    file: Annotated[Path, typer.Argument(help="a dataset .npz file")],
    out: Annotated[Path, typer.Option("--out", help="folder for the PNG files")] = Path("out/dataset"),
    all_angles: Annotated[
        bool, typer.Option("--all-angles", help="every angle row, 24 per page (thesis Appendix A)")
    ] = False,
) -> None:
    """Draw taps like the thesis's Fig. 3.8 (or Appendix A with --all-angles)."""
    from perception.plotting import plot_dataset

    try:
        dataset = load_dataset(file)
        paths = plot_dataset(dataset, out, all_angles=all_angles, stem=file.stem)
    except (TmwError, OSError) as error:
        raise _fail(error) from None
    for path in paths:
        typer.echo(f"wrote {path}")


@dataset_app.command("calibrate")
def calibrate_command(
    train: Annotated[Path, typer.Argument(help="the training dataset .npz (the test set is never read)")],
    out: Annotated[
        Path | None, typer.Option("--out", help="the calibration file (default: <train>.calibration.json)")
    ] = None,
    threshold: Annotated[float, typer.Option(help="the belief threshold you will run at")] = 0.9,
    trials: Annotated[int, typer.Option(help="held-out Monte Carlo trials per candidate")] = 2000,
    folds: Annotated[
        int | None, typer.Option(help="folds (default: min(5, taps per position class))")
    ] = None,
    seed: Annotated[int, typer.Option(help="seed of the held-out draws")] = 0,
    taps_budget: Annotated[
        str,
        typer.Option(
            "--taps-budget",
            help="held-out mean taps the search may spend: default (no slower than the defaults), a number, "
            "or none (accuracy alone)",
        ),
    ] = "default",
) -> None:
    """Choose histogram bins, floor, fixation point and tap cap by cross-validation within TRAIN."""
    from perception.calibration import calibrate, save_calibration

    try:
        budget = _budget(taps_budget)
        dataset = load_dataset(train)
        calibration = calibrate(
            dataset,
            threshold=threshold,
            folds=folds,
            trials=trials,
            seed=seed,
            taps_budget=budget,
            train_name=str(train),
            progress=lambda stage: typer.echo(f"  searching {stage} ...", err=True),
        )
        path = save_calibration(calibration, out or train.with_suffix(".calibration.json"))
    except (TmwError, OSError) as error:
        raise _fail(error) from None
    chosen, default = calibration.held_out, calibration.default
    typer.echo(
        f"chosen     bins {calibration.n_bins}, floor {calibration.floor:g}, fixation "
        f"{calibration.target_position_mm:g} mm, cap {calibration.max_taps} taps (threshold {threshold:g})"
    )
    for label, score in (("held out", chosen), ("defaults", default)):
        typer.echo(
            f"{label:<10} angle {score.angle_error_deg:.2f} deg, position {score.position_error_mm:.3f} mm, "
            f"{score.taps:.1f} taps, {100 * score.capped:.0f}% capped"
        )
    typer.echo(f"wrote {path}  (use: tmw experiment ... --calibration {path}, or calibration: in the app)")


def _budget(text: str) -> float | Literal["default"] | None:
    if text == "default":
        return "default"
    if text == "none":
        return None
    try:
        return float(text)
    except ValueError:
        raise ConfigError(
            f"--taps-budget: expected default, none or a number of taps, got {text!r}"
        ) from None


# --- tmw experiment -----------------------------------------------------------------------------------------
TrainOption = Annotated[
    Path | None, typer.Option("--train", help="training dataset (default: the generated synthetic pair)")
]
TestOption = Annotated[
    Path | None, typer.Option("--test", help="test dataset (default: the generated synthetic pair)")
]
CalibrationOption = Annotated[
    Path | None,
    typer.Option(
        "--calibration",
        help="a file of `tmw dataset calibrate`: its histogram bins, floor, fixation point and tap cap",
    ),
]
TrialsOption = Annotated[int, typer.Option("--trials", help="Monte Carlo trials per threshold")]
SeedOption = Annotated[int, typer.Option("--seed", help="seed of every random draw")]
OutOption = Annotated[Path, typer.Option("--out", help="folder for the JSON, PNG and markdown results")]
StrategyOption = Annotated[
    str, typer.Option("--strategy", help="contour-following's strategy: none, smc1 or smc2 (chapter 5)")
]
AlphaOption = Annotated[
    str, typer.Option("--alpha", help="the strategy's confidence factor in [0, 1], or adaptive")
]
ObjectOption = Annotated[
    str,
    typer.Option(
        "--object",
        help="the chapter 5-6 experiments' object: class-circle (the thesis's circle built from the "
        "dataset's classes) or circle (contour-following's geometric circle)",
    ),
]
LandingOption = Annotated[
    str,
    typer.Option(
        "--landing",
        help="where each step on the class-built circle lands: random (Algorithm 2) or carried",
    ),
]
DeltaOption = Annotated[
    str | None,
    typer.Option(
        "--delta", help="forward model shift in angle classes per step, or adaptive (default: known)"
    ),
]
AssessmentOption = Annotated[
    str,
    typer.Option(
        "--assessment",
        help="how an adaptive alpha judges the predictions (adaptive, and --alpha adaptive): evidence "
        "(ours), posterior or as-written, the rejected readings of eqs. 6.11-6.15 to compare",
    ),
]
DEFAULT_OUT = Path("out/experiments")


class _Bars:
    """The experiments' progress hook, drawn as rich progress bars."""

    def __init__(self, progress: Progress) -> None:
        self.progress = progress
        self.task: Any = None

    def start(self, description: str, total: int) -> None:
        self.task = self.progress.add_task(description, total=total)

    def advance(self, amount: int) -> None:
        if self.task is not None:
            self.progress.advance(self.task, amount)


def _context(train: Path | None, test: Path | None, calibration: Path | None) -> experiments.Context:
    if (train is None) != (test is None):
        raise TmwError("give both --train and --test, or neither (the default synthetic pair)")
    if train is None or test is None:
        train, test = default_dataset_paths()
    train_set = load_dataset(train)
    sources = {"train": str(train), "test": str(test)}
    if calibration is not None:
        sources["calibration"] = str(calibration)
    chosen = None if calibration is None else load_calibration(calibration, train_set)
    return experiments.prepare(train_set, load_dataset(test), sources, chosen)


def write_results(result: experiments.ExperimentResult, out: Path) -> list[Path]:
    """``<experiment>.json``, its PNG figures and ``<experiment>.md`` in ``out``."""
    from perception.plotting import plot_experiment
    from perception.reporting import experiment_report

    out.mkdir(parents=True, exist_ok=True)
    json_path = experiments.results_path(out, result.experiment)
    json_path.write_text(json.dumps(result.to_json(), indent=1))
    figures = plot_experiment(result, out)
    report = out / f"{result.experiment}.md"
    report.write_text(experiment_report(result, figures))
    return [json_path, *figures, report]


def strategy_config(
    strategy: str, alpha: str, delta: str | None, assessment: str = "evidence"
) -> StrategyConfig:
    """The command line's ``--strategy --alpha --delta --assessment`` as a validated configuration."""
    mapping: dict[str, Any] = {
        "strategy": strategy,
        "alpha": alpha if alpha == ADAPTIVE else _number(alpha),
        "assessment": assessment,
    }
    if delta is not None:
        mapping["delta"] = delta if delta == ADAPTIVE else _integer(delta)
    return StrategyConfig.from_mapping(mapping)


def _number(text: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        return text  # StrategyConfig rejects it, naming the field


def _integer(text: str) -> int | str:
    try:
        return int(text)
    except ValueError:
        return text


def run_experiments(
    names: list[str],
    train: Path | None,
    test: Path | None,
    *,
    trials: int,
    seed: int,
    out: Path,
    strategy: StrategyConfig | None = None,
    strategy_object: str = "class-circle",
    landing: str = "random",
    calibration: Path | None = None,
) -> list[experiments.ExperimentResult]:
    """Run experiments by name and write their results; a plain function the commands share."""
    context = _context(train, test, calibration)
    options = experiments.ExperimentOptions(
        trials=trials,
        seed=seed,
        max_taps=context.calibration.max_taps if context.calibration else DEFAULT_MAX_TAPS,
        strategy=strategy or StrategyConfig(),
        strategy_object=strategy_object,  # type: ignore[arg-type]  # validated by ExperimentOptions
        class_landing=landing,  # type: ignore[arg-type]
    )
    results = []
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    with Progress(*columns, transient=False) as progress:
        for name in names:
            result = experiments.run(name, context, options, _Bars(progress))
            for path in write_results(result, out):
                progress.console.print(f"wrote {path}")
            results.append(result)
    return results


MoreArgument = Annotated[
    list[str] | None,
    typer.Argument(
        help="further experiments to run after this one in the same process (sharing the trained model, "
        "the likelihood table and, for adaptive, the smc1/smc2 sweeps)",
        show_default=False,
    ),
]


def _experiment_command(name: str) -> Callable[..., None]:
    def command(
        more: MoreArgument = None,
        train: TrainOption = None,
        test: TestOption = None,
        trials: TrialsOption = 10_000,
        seed: SeedOption = 0,
        out: OutOption = DEFAULT_OUT,
        strategy: StrategyOption = "none",
        alpha: AlphaOption = "0",
        delta: DeltaOption = None,
        strategy_object: ObjectOption = "class-circle",
        landing: LandingOption = "random",
        calibration: CalibrationOption = None,
        assessment: AssessmentOption = "evidence",
    ) -> None:
        names = [name, *(more or [])]
        unknown = [other for other in names if other not in experiments.EXPERIMENTS]
        if unknown:
            choices = ", ".join(experiments.EXPERIMENTS)
            raise _fail(TmwError(f"experiment: unknown {', '.join(unknown)}; choose from {choices}"))
        try:
            config = strategy_config(strategy, alpha, delta, assessment)
            run_experiments(
                names,
                train,
                test,
                trials=trials,
                seed=seed,
                out=out,
                strategy=config,
                strategy_object=strategy_object,
                landing=landing,
                calibration=calibration,
            )
        except (TmwError, OSError) as error:
            raise _fail(error) from None

    from perception.reporting import TITLES

    command.__doc__ = f"{TITLES[name]}."
    return command


for _name in experiments.EXPERIMENTS:
    experiment_app.command(_name)(_experiment_command(_name))


@experiment_app.command("all")
def run_all(
    train: TrainOption = None,
    test: TestOption = None,
    trials: TrialsOption = 10_000,
    seed: SeedOption = 0,
    out: OutOption = DEFAULT_OUT,
    strategy_object: ObjectOption = "class-circle",
    landing: LandingOption = "random",
    calibration: CalibrationOption = None,
) -> None:
    """Run every experiment and write a summary page beside their results."""
    from perception.reporting import summary_report

    try:
        results = run_experiments(
            list(experiments.EXPERIMENTS),
            train,
            test,
            trials=trials,
            seed=seed,
            out=out,
            strategy_object=strategy_object,
            landing=landing,
            calibration=calibration,
        )
        summary = out / "summary.md"
        summary.write_text(summary_report(results))
    except (TmwError, OSError) as error:
        raise _fail(error) from None
    typer.echo(f"wrote {summary}")
