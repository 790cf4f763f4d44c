"""Run one application several times over a grid of parameters and gather the results.

``tmw sweep APP --vary params.alpha=0,0.7,1 --vary params.seed=1,2 --out DIR`` launches the application
once per combination, each run in ``DIR/<name>/`` (its ``${out}``), one after the other, and writes
``DIR/sweep.json`` (every run's parameters, exit code and the scalar fields of its ``results.json``) and
``DIR/sweep.md`` (the same as a table). The application must write ``results.json`` into ``${out}``.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import yaml

from tactile_mw.errors import ConfigError

RESULTS = "results.json"


def parse_vary(items: Iterable[str]) -> list[tuple[str, list[Any]]]:
    """``key=a,b,c`` -> (key, [a, b, c]) with each value read as YAML (numbers stay numbers)."""
    grid: list[tuple[str, list[Any]]] = []
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key or not raw:
            raise ConfigError(f"--vary {item!r} must look like key=value1,value2")
        grid.append((key, [yaml.safe_load(v) for v in raw.split(",")]))
    return grid


def run_name(combination: dict[str, Any]) -> str:
    return "_".join(f"{key.rsplit('.', 1)[-1]}-{value}" for key, value in combination.items()) or "run"


def sweep(
    app: Path,
    grid: list[tuple[str, list[Any]]],
    out: Path,
    sets: Iterable[str] = (),
    timeout_s: float = 600,
    on_run: Callable[[str, int], None] | None = None,
    plot: Iterable[str] = (),
) -> list[dict[str, Any]]:
    """Launch ``app`` once per combination of ``grid``; returns (and writes) one row per run."""
    out.mkdir(parents=True, exist_ok=True)
    keys = [key for key, _ in grid]
    rows: list[dict[str, Any]] = []
    for values in itertools.product(*(values for _, values in grid)):
        combination = dict(zip(keys, values, strict=True))
        name = run_name(combination)
        run_out = out / name
        run_out.mkdir(parents=True, exist_ok=True)
        args = [sys.executable, "-m", "tactile_mw.cli.main", "launch", str(app), "--out", str(run_out)]
        for item in sets:
            args += ["--set", item]
        for key, value in combination.items():
            args += ["--set", f"{key}={json.dumps(value)}"]
        with (run_out / "launch.log").open("w") as log:
            try:
                code = subprocess.run(
                    args,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    timeout=timeout_s,
                    check=False,
                    env=dict(os.environ),
                ).returncode
            except subprocess.TimeoutExpired:
                code = -1
        row: dict[str, Any] = {"run": name, **combination, "exit_code": code}
        results_file = run_out / RESULTS
        if results_file.is_file():
            results = json.loads(results_file.read_text())
            row.update(
                {k: v for k, v in results.items() if isinstance(v, str | int | float | bool) or v is None}
            )
        rows.append(row)
        if on_run is not None:
            on_run(name, code)
    (out / "sweep.json").write_text(json.dumps(rows, indent=2))
    (out / "sweep.md").write_text(markdown_table(rows))
    metrics = list(plot)
    if metrics:
        plot_sweep(rows, keys, metrics, out / "sweep.png")
    return rows


def plot_sweep(rows: list[dict[str, Any]], keys: list[str], metrics: list[str], path: Path) -> Path:
    """One panel per metric against the last varied key, one line per combination of the others."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x_key, line_keys = keys[-1], keys[:-1]
    lines: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        label = ", ".join(f"{k.rsplit('.', 1)[-1]} {row[k]}" for k in line_keys) or "runs"
        lines.setdefault(label, []).append(row)
    figure, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.6), squeeze=False)
    for ax, metric in zip(axes[0], metrics, strict=True):
        for label, members in lines.items():
            points = [(r[x_key], r[metric]) for r in members if isinstance(r.get(metric), int | float)]
            if points:
                xs, ys = zip(*points, strict=True)
                ax.plot(xs, ys, "o-", label=label)
        ax.set_xlabel(x_key.rsplit(".", 1)[-1])
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def markdown_table(rows: list[dict[str, Any]]) -> str:
    if not rows:
        return "no runs\n"
    columns = list(dict.fromkeys(key for row in rows for key in row))

    def cell(value: Any) -> str:
        return f"{value:.3g}" if isinstance(value, float) else str(value)

    lines = ["| " + " | ".join(columns) + " |", "|" + " --- |" * len(columns)]
    lines += ["| " + " | ".join(cell(row.get(c, "")) for c in columns) + " |" for row in rows]
    return "\n".join(lines) + "\n"
