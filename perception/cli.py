"""``tmw dataset ...`` and ``tmw experiment ...``: thin commands over the perception library.

``tmw`` mounts :data:`dataset_app` and :data:`experiment_app` from the ``tactile_mw.commands`` entry points.
User errors print one line and exit with code 1.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer

from perception.dataset import load_dataset, save_dataset
from perception.sensor import SensorParams, synthesize_pair
from tactile_mw.errors import TmwError

dataset_app = typer.Typer(help="Tactile datasets: synthesise, inspect, plot.", no_args_is_help=True)
experiment_app = typer.Typer(
    help="The thesis's offline experiments (chapters 3 and 4).", no_args_is_help=True
)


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
) -> None:
    """Synthesise a training and a test session of the synthetic iCub fingertip."""
    try:
        params = replace(
            SensorParams(),
            angle_step_deg=angle_step,
            n_positions=positions,
            taps_per_position=taps_per_position,
        )
        train, test = synthesize_pair(params, seed=seed)
        for name, dataset in (("train", train), ("test", test)):
            path = save_dataset(dataset, out / f"{name}.npz")
            typer.echo(f"wrote {path}  {' x '.join(str(n) for n in dataset.taps.shape)}")
    except (TmwError, OSError) as error:
        raise _fail(error) from None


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
