"""Short markdown reports that set our experiment results beside the thesis's (plain text, no plotting)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

TITLES = {
    "passive-discrimination": "Passive discrimination over every class (thesis Fig. 3.12)",
    "active-discrimination": "Passive vs active discrimination (thesis Fig. 3.14, 3.15)",
    "edge-detection": "Edge detection, Algorithm 1 (thesis Fig. 4.2, 4.3)",
    "contour-following": "Contour following, Algorithm 2 (thesis Fig. 4.7-4.9)",
}

SHOWN_THRESHOLDS = (0.0, 0.5, 0.9, 0.99)


def _format(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 100 else f"{value:.0f}"
    if isinstance(value, dict):
        return ", ".join(f"{key} {_format(item)}" for key, item in value.items())
    return str(value)


def _headline_rows(result: dict[str, Any]) -> list[tuple[str, str, str]]:
    ours, thesis = result["ours"], result["thesis"]
    keys = list(dict.fromkeys([*thesis, *ours]))
    return [
        (key.replace("_", " "), _format(ours.get(key, "-")), _format(thesis.get(key, "-"))) for key in keys
    ]


def _threshold_table(modes: dict[str, list[dict[str, float]]], extra: tuple[str, ...] = ()) -> list[str]:
    columns = ("angle_error_deg", "position_error_mm", "reaction_time_taps", "capped_fraction", *extra)
    lines = [
        "| mode | threshold | " + " | ".join(column.replace("_", " ") for column in columns) + " |",
        "| --- | --- |" + " --- |" * len(columns),
    ]
    for mode, records in modes.items():
        for record in records:
            if not any(abs(record["threshold"] - shown) < 1e-9 for shown in SHOWN_THRESHOLDS):
                continue
            cells = " | ".join(_format(record.get(column, float("nan"))) for column in columns)
            lines.append(f"| {mode} | {record['threshold']:g} | {cells} |")
    return lines


def experiment_report(result: dict[str, Any], figures: list[Path]) -> str:
    """The markdown report of one experiment."""
    name = result["experiment"]
    config = result["config"]
    datasets = config.get("datasets", {})
    lines = [
        f"# {TITLES.get(name, name)}",
        "",
        f"{config['trials']} trials per threshold, seed {config['seed']}, tap cap {config['max_taps']}, "
        f"fixation target {config['target_position_mm']:g} mm, "
        f"histogram floor {config['histogram_floor']:g}; "
        f"train `{datasets.get('train', '?')}`, test `{datasets.get('test', '?')}`; "
        f"{result['elapsed_s']:.1f} s.",
        "",
        "Our figures come from synthetic data (`perception.sensor`), the thesis's from a real iCub "
        "fingertip: compare shapes, not digits.",
        "",
        "| quantity | ours | thesis |",
        "| --- | --- | --- |",
        *(f"| {key} | {ours} | {thesis} |" for key, ours, thesis in _headline_rows(result)),
        "",
    ]
    if name == "contour-following":
        for object_name, data in result["objects"].items():
            lines += [f"## {object_name} ({data['runs']} runs)", ""]
            lines += _threshold_table(data["modes"], ("on_edge_fraction", "offset_error_mm"))
            lines.append("")
    else:
        extra = ("edge_reached_fraction",) if name == "edge-detection" else ()
        lines += ["## Against threshold", "", *_threshold_table(result["modes"], extra), ""]
    lines += ["## Figures", "", *(f"![{path.stem}]({path.name})" for path in figures), ""]
    return "\n".join(lines)


def summary_report(results: list[dict[str, Any]]) -> str:
    """One page with every experiment's headline table (for ``tmw experiment all``)."""
    lines = ["# Experiments: ours beside the thesis", ""]
    for result in results:
        lines += [
            f"## {TITLES.get(result['experiment'], result['experiment'])}",
            "",
            "| quantity | ours | thesis |",
            "| --- | --- | --- |",
            *(f"| {key} | {ours} | {thesis} |" for key, ours, thesis in _headline_rows(result)),
            "",
            f"Details: [{result['experiment']}.md]({result['experiment']}.md)",
            "",
        ]
    total = sum(result["elapsed_s"] for result in results)
    lines.append(f"Total experiment time {total:.1f} s.")
    return "\n".join(lines) + "\n"
