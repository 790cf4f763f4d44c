"""Run one application several times over a grid of parameters and gather the results.

``tmw sweep APP --vary params.alpha=0,0.7,1 --vary params.seed=1,2 --out DIR`` launches the application
once per combination, each run in ``DIR/<name>/`` (its ``${out}``), one after the other, and writes
``DIR/sweep.json`` (every run's parameters, exit code, seconds and the scalar fields of its
``results.json``) and ``DIR/sweep.md`` (the same as a table). The application must write ``results.json``
into ``${out}``.

With ``--parallel N`` up to N runs go at once. Each launch has its own namespace; runs of one machine get
a router port each, picked free by the sweep (two launchers starting at the same instant could otherwise
both find the application's port free). ``--hosts A,B,C`` places every module of run *k* on host
``hosts[k % len(hosts)]``, started there through its daemon (``tmw daemon``), so the runs spread over the
machines; ``--network FILE`` is then the launching machine's profile (``tmw launch --network``).
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import yaml

from tactile_mw.application import LOCAL
from tactile_mw.errors import ConfigError
from tactile_mw.launcher import free_endpoint, load_application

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
    parallel: int = 1,
    hosts: Iterable[str] = (),
    network: Path | None = None,
) -> list[dict[str, Any]]:
    """Launch ``app`` once per combination of ``grid``, up to ``parallel`` at once; returns (and writes)
    one row per run, in the order of the combinations."""
    if parallel < 1:
        raise ConfigError(f"--parallel {parallel}: run at least 1 at a time")
    out.mkdir(parents=True, exist_ok=True)
    sets = list(sets)
    hosts = list(hosts)
    keys = [key for key, _ in grid]
    combinations = [dict(zip(keys, v, strict=True)) for v in itertools.product(*(v for _, v in grid))]
    placement = _placements(app, sets, hosts, len(combinations))
    told = any(item.replace(" ", "").startswith("router.listen=") for item in sets)
    ports = _router_ports(app, sets, len(combinations)) if parallel > 1 and not hosts and not told else None
    report = threading.Lock()

    def one(index: int) -> dict[str, Any]:
        combination = combinations[index]
        name = run_name(combination)
        run_out = out / name
        run_out.mkdir(parents=True, exist_ok=True)
        args = [sys.executable, "-m", "tactile_mw.cli.main", "launch", str(app), "--out", str(run_out)]
        if network is not None:
            args += ["--network", str(network)]
        for item in [*sets, *placement[index], *(ports[index] if ports else [])]:
            args += ["--set", item]
        for key, value in combination.items():
            args += ["--set", f"{key}={json.dumps(value)}"]
        started = time.monotonic()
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
        row["seconds"] = round(time.monotonic() - started, 1)
        results_file = run_out / RESULTS
        if results_file.is_file():
            results = json.loads(results_file.read_text())
            row.update(
                {k: v for k, v in results.items() if isinstance(v, str | int | float | bool) or v is None}
            )
        if on_run is not None:
            with report:
                on_run(name, code)
        return row

    with ThreadPoolExecutor(max_workers=parallel) as pool:
        rows = list(pool.map(one, range(len(combinations))))
    (out / "sweep.json").write_text(json.dumps(rows, indent=2))
    (out / "sweep.md").write_text(markdown_table(rows))
    metrics = list(plot)
    if metrics:
        plot_sweep(rows, keys, metrics, out / "sweep.png")
    return rows


def _placements(app: Path, sets: list[str], hosts: list[str], runs: int) -> list[list[str]]:
    """Per run, the ``--set`` lines that put every module on its host (round robin over ``hosts``)."""
    if not hosts:
        return [[] for _ in range(runs)]
    modules = list(load_application(app, sets).modules)
    return [[f"modules.{m}.host={hosts[k % len(hosts)]}" for m in modules] for k in range(runs)]


def _router_ports(app: Path, sets: list[str], runs: int) -> list[list[str]] | None:
    """Per run, a ``--set router.listen=...`` with ports of its own, for runs on this one machine."""
    application = load_application(app, sets)
    router = application.router
    on_one_host = all(e.host == LOCAL for e in application.modules.values())
    if router is None or router.host != LOCAL or not on_one_host:
        return None
    picked: set[str] = set()
    lines = []
    for _ in range(runs):
        endpoints = []
        for endpoint in router.listen:
            if endpoint.partition("/")[0] not in ("tcp", "tls"):
                endpoints.append(endpoint)
                continue
            chosen = free_endpoint(endpoint)
            while chosen in picked:  # the system may hand back a port just released
                chosen = free_endpoint(endpoint)
            picked.add(chosen)
            endpoints.append(chosen)
        lines.append([f"router.listen={json.dumps(endpoints)}"])
    return lines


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
