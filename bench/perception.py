"""Perception benchmarks: likelihood speed, memory, and the full experiment run.

``python -m bench perception`` prints medians and ratios measured side by side in this run and writes
``bench/results/perception.json``. Targets (issue 3): one tap's likelihood over 1296 classes in at most
0.2 ms (median); ``tmw experiment all`` at 10,000 trials in at most 60 s; model and tables under 500 MB.
"""

from __future__ import annotations

import json
import math
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from perception import experiments
from perception.cli import run_experiments
from perception.dataset import load_dataset
from perception.defaults import default_dataset_paths
from perception.model import MeasurementModel, bin_lookup
from perception.montecarlo import simulate_trajectories

RESULTS = Path(__file__).parent / "results" / "perception.json"


def naive_log_likelihood(model: MeasurementModel, tap: np.ndarray) -> np.ndarray:
    """Eq. 3.5 as written: a loop over classes, taxels and samples."""
    lookup = bin_lookup(model.n_bins)
    bins = [[int(lookup[value]) for value in row] for row in tap]
    log_prob = model.log_prob.tolist()
    out = np.zeros(model.class_shape)
    for a in range(model.n_angles):
        for p in range(model.n_positions):
            table = log_prob[a][p]
            total = 0.0
            for k, row in enumerate(bins):
                taxel = table[k]
                for b in row:
                    total += taxel[b]
            out[a, p] = total / (len(bins) * len(bins[0]))
    return out


def _median_ms(function, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def main() -> None:
    train_path, test_path = default_dataset_paths()
    train, test = load_dataset(train_path), load_dataset(test_path)
    model = MeasurementModel.from_dataset(train)
    rng = np.random.default_rng(0)
    taps = [test.taps[rng.integers(test.n_angles), rng.integers(test.n_taps)] for _ in range(2000)]

    fast_ms = statistics.median([_median_ms(lambda tap=tap: model.log_likelihood(tap), 1) for tap in taps])
    naive_ms = _median_ms(lambda: naive_log_likelihood(model, taps[0]), 3)
    np.testing.assert_allclose(naive_log_likelihood(model, taps[1]), model.log_likelihood(taps[1]), rtol=1e-5)
    print(f"likelihood of one tap over {model.n_angles * model.n_positions} classes: {fast_ms:.3f} ms median")
    print(f"  naive loop {naive_ms:.0f} ms: {naive_ms / fast_ms:.0f}x slower")

    start = time.perf_counter()
    table = model.log_likelihood_table(test)
    table_s = time.perf_counter() - start
    print(f"likelihood table of all {test.n_angles * test.n_taps} test taps: {table_s:.2f} s")

    context = experiments.prepare(train, test)
    n_trials, max_taps = 10_000, experiments.DEFAULT_MAX_TAPS
    starts = rng.integers(0, model.n_angles, n_trials), rng.integers(0, model.n_positions, n_trials)
    uniforms = rng.random((n_trials, max_taps))
    engine = {}
    for mode in ("passive", "active"):
        start = time.perf_counter()
        trajectories = simulate_trajectories(
            model, table, test, *starts, uniforms=uniforms, mode=mode, target_position_mm=context.target_mm
        )
        elapsed = time.perf_counter() - start
        trial_taps = int((trajectories.last_tap + 1).sum())
        engine[mode] = {
            "seconds": elapsed,
            "trial_taps": trial_taps,
            "us_per_trial_tap": 1e6 * elapsed / trial_taps,
        }
        print(
            f"engine, {mode}: {n_trials} trials to threshold 0.99 in {elapsed:.2f} s "
            f"({engine[mode]['us_per_trial_tap']:.1f} us per trial-tap)"
        )

    memory = {
        "model_mb": model.nbytes / 1e6,
        "likelihood_table_mb": table.nbytes / 1e6,
        "datasets_mb": (train.taps.nbytes + test.taps.nbytes) / 1e6,
    }
    memory["total_mb"] = math.fsum(memory.values())
    print(
        f"memory: model {memory['model_mb']:.0f} MB, table {memory['likelihood_table_mb']:.0f} MB, "
        f"datasets {memory['datasets_mb']:.0f} MB: {memory['total_mb']:.0f} MB (target < 500)"
    )

    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        results = run_experiments(
            list(experiments.EXPERIMENTS), train_path, test_path, trials=10_000, seed=0, out=Path(folder)
        )
        all_s = time.perf_counter() - start
    per_experiment = {result["experiment"]: result["elapsed_s"] for result in results}
    print(f"tmw experiment all, 10,000 trials: {all_s:.1f} s (target <= 60 s)")
    for name, seconds in per_experiment.items():
        print(f"  {name}: {seconds:.1f} s")

    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(
        json.dumps(
            {
                "likelihood_ms_median": fast_ms,
                "likelihood_naive_ms_median": naive_ms,
                "likelihood_speedup": naive_ms / fast_ms,
                "likelihood_table_s": table_s,
                "engine": engine,
                "memory": memory,
                "experiment_all_s": all_s,
                "experiment_s": per_experiment,
                "targets": {"likelihood_ms": 0.2, "experiment_all_s": 60.0, "memory_mb": 500.0},
            },
            indent=2,
        )
    )
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
