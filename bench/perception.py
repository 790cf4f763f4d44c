"""Perception benchmarks: likelihood speed, memory, the strategies' costs, and the experiment runs.

``python -m bench perception`` prints medians and ratios measured side by side in this run and writes
``bench/results/perception.json``. Targets: one tap's likelihood over 1296 classes in at most 0.2 ms
(median); the chapter 3-4 experiments at 10,000 trials in at most 60 s; model and tables under 500 MB
(issue 3); ``tmw experiment smc1 smc2 adaptive`` at 10,000 trials in at most 180 s (issue 5). Also: the
contour engine's cost per run-tap with each strategy against none (ratios), the stepwise strategy's cost per
exploration step (what the live module adds) and the information-gain policy's cost per move.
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
from perception.bayes import Perceiver
from perception.cli import run_experiments
from perception.dataset import load_dataset
from perception.defaults import default_dataset_paths
from perception.exploration import ContourFollower, PerceptionSettings
from perception.infogain import InformationGainPolicy
from perception.model import MeasurementModel, bin_lookup
from perception.montecarlo import simulate_contours, simulate_trajectories
from perception.strategies import RunStrategies, StrategyConfig
from perception.world import DatasetTapSource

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


EXPERIMENT_GROUPS = {
    "chapters 3-4": [
        "passive-discrimination",
        "active-discrimination",
        "edge-detection",
        "contour-following",
    ],
    "smc1 smc2 adaptive": ["smc1", "smc2", "adaptive"],
    "infogain": ["infogain"],
}
TARGETS_S = {"chapters 3-4": 60.0, "smc1 smc2 adaptive": 180.0}
STRATEGY_CONFIGS = {
    "none": StrategyConfig(),
    "smc1 alpha 0.5": StrategyConfig("smc1", 0.5),
    "smc2 alpha 0.5": StrategyConfig("smc2", 0.5),
    "smc1 adaptive": StrategyConfig("smc1", "adaptive"),
    "smc2 adaptive": StrategyConfig("smc2", "adaptive"),
}


def strategy_costs(context: experiments.Context) -> dict[str, dict[str, float]]:
    """Contour engine on the chapter 5-6 object (the class-built circle), one strategy at a time on the
    same runs at every threshold (as the experiments run them: full batches): microseconds per run-tap and
    the ratio to no strategy; and the stepwise :class:`Strategy`'s own work per exploration step."""
    options = experiments.ExperimentOptions(trials=3_000)
    runs = experiments.contour_runs(context, options, options.strategy_object)
    step_mm = experiments.contour_step_mm(context, options)
    thresholds = np.asarray(experiments.THRESHOLDS)
    run_of = np.tile(np.arange(runs.n_runs), thresholds.size)
    n_runs = run_of.size
    out: dict[str, dict[str, float]] = {}
    for label, config in STRATEGY_CONFIGS.items():
        start = time.perf_counter()
        batch = simulate_contours(
            context.model,
            context.table,
            context.test,
            runs.bundle(context, run_of),
            runs.starts[run_of],
            uniforms=runs.uniforms,
            uniform_rows=run_of,
            thresholds=np.repeat(thresholds, runs.n_runs),
            active=np.ones(n_runs, dtype=bool),
            n_steps=options.contour_steps,
            step_mm=step_mm,
            target_position_mm=context.target_mm,
            max_taps=options.max_taps,
            strategies=RunStrategies.from_configs([config] * n_runs),
        )
        elapsed = time.perf_counter() - start
        out[label] = {
            "us_per_run_tap": 1e6 * elapsed / int(batch.taps.sum()),
            "us_per_run_step": 1e6 * elapsed / batch.taps.size,
            "taps_per_step": float(batch.taps.mean()),
        }
    for figures in out.values():
        figures["ratio_to_none"] = figures["us_per_run_tap"] / out["none"]["us_per_run_tap"]
        figures["step_ratio_to_none"] = figures["us_per_run_step"] / out["none"]["us_per_run_step"]
    # The live module's extra work per exploration step: finish_step and start_step, medians.
    settings = PerceptionSettings(0.9, "active", context.target_mm)
    for label, config in STRATEGY_CONFIGS.items():
        follower = ContourFollower(
            context.model, runs.worlds[0], DatasetTapSource(context.test), settings, step_mm, config
        )
        perceiver, strategy = follower.perceiver, follower.strategy
        timings = []
        pose = runs.starts[0]
        rng = np.random.default_rng(0)
        for _ in range(40):
            step, pose = follower.step(pose, rng)
            start = time.perf_counter()
            strategy.finish_step(perceiver, step.perception.decision)
            strategy.start_step(perceiver)
            timings.append(time.perf_counter() - start)
        out[label]["stepwise_ms_per_step"] = 1e3 * statistics.median(timings)
    for label, figures in out.items():
        print(
            f"strategy {label}: engine {figures['us_per_run_tap']:.1f} us per run-tap "
            f"({figures['ratio_to_none']:.2f}x none), {figures['us_per_run_step']:.0f} us per run-step "
            f"({figures['step_ratio_to_none']:.2f}x none, {figures['taps_per_step']:.1f} taps per step); "
            f"stepwise {figures['stepwise_ms_per_step']:.2f} ms per step"
        )
    return out


def policy_cost(context: experiments.Context) -> dict[str, float]:
    """The information-gain policy's move for one belief (the live module's cost per tap), median ms,
    against the fixation move's."""
    policy = InformationGainPolicy(context.model)
    perceiver = Perceiver(context.model)
    rng = np.random.default_rng(1)
    timings = []
    for _ in range(60):
        perceiver.reset()
        perceiver.update(
            context.test.taps[rng.integers(context.test.n_angles), rng.integers(context.test.n_taps)]
        )
        start = time.perf_counter()
        policy.move(perceiver)
        timings.append(time.perf_counter() - start)
    figures = {"move_ms_median": 1e3 * statistics.median(timings)}
    print(f"information-gain move for one belief: {figures['move_ms_median']:.2f} ms median")
    return figures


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

    strategies = strategy_costs(context)
    policy = policy_cost(context)

    runs: dict[str, float] = {}
    per_experiment: dict[str, float] = {}
    for label, names in EXPERIMENT_GROUPS.items():
        with tempfile.TemporaryDirectory() as folder:
            start = time.perf_counter()
            results = run_experiments(names, train_path, test_path, trials=10_000, seed=0, out=Path(folder))
            runs[label] = time.perf_counter() - start
        per_experiment.update({result.experiment: result.elapsed_s for result in results})
        target = TARGETS_S.get(label)
        print(
            f"tmw experiment {label}, 10,000 trials: {runs[label]:.1f} s"
            + (f" (target <= {target:g} s)" if target else "")
        )
        for result in results:
            print(f"  {result.experiment}: {result.elapsed_s:.1f} s")
    all_s = runs["chapters 3-4"]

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
                "experiment_runs_s": runs,
                "experiment_s": per_experiment,
                "strategies": strategies,
                "infogain_policy": policy,
                "targets": {
                    "likelihood_ms": 0.2,
                    "experiment_all_s": 60.0,
                    "experiment_smc1_smc2_adaptive_s": 180.0,
                    "memory_mb": 500.0,
                },
            },
            indent=2,
        )
    )
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
