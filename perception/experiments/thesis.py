"""The thesis's headline numbers (real iCub data), set beside ours in the reports."""

from __future__ import annotations

from typing import Any

#: Headline numbers of the thesis (real iCub data), for the reports.
THESIS: dict[str, dict[str, Any]] = {
    "passive-discrimination": {
        "best_position_mm": 9,
        "best_angle_error_deg": 3.7,
        "at_threshold": 0.45,
        "reaction_time_taps": 5,
    },
    "active-discrimination": {
        "passive_angle_error_deg": 12.2,
        "active_angle_error_deg": 3.3,
        "passive_position_error_mm": 0.8,
        "active_position_error_mm": 0.2,
        "taps_to_minimum_error": 5,
    },
    "edge-detection": {
        "low_threshold_taps": {"passive": 1, "active": 2},
        "high_threshold_taps": {"active": 4},
        "high_threshold_active": "edge reached in most trials",
        "passive": "edge not reached in most trials",
    },
    "smc1": {
        "best_angle_error_deg": 2.6,
        "best_alpha": "0.1-1",
        "best_threshold": 0.5,
        "best_reaction_time_taps": "~1",
        "best_position_error_mm": 0.15,
        "chapter4_angle_error_deg": 4,
        "chapter4_position_error_mm": 0.2,
    },
    "smc2": {
        "best_angle_error_deg": 1.4,
        "best_alpha": "> 0",
        "best_threshold": 0.45,
        "best_reaction_time_taps": "2-3",
        "best_position_error_mm": 0.04,
        "chapter4_angle_error_deg": 4,
        "chapter4_position_error_mm": 0.2,
    },
    "adaptive": {
        "smc1": {
            "angle_error_deg": 2.8,
            "at_threshold": 0.5,
            "reaction_time_taps": "~1",
            "position_error_mm": 0.18,
            "alpha": "rises along the exploration",
            "delta": "largest error in the first ~10 taps, then small",
        },
        "smc2": {
            "angle_error_deg": 4.1,
            "reaction_time_taps": "not faster than chapter 4",
            "position_error_mm": 0.16,
            "alpha": "falls along the exploration",
            "delta": "small error after ~14 taps",
        },
    },
    "infogain": {"note": "beyond the thesis: no thesis figures"},
    "fingertips": {"note": "future work (chapter 7): several fingertips, no figures"},
    "contour-following": {
        "passive_angle_error_deg": 20,
        "active_angle_error_deg": 4,
        "passive_position_error_mm": 4,
        "active_position_error_mm": 0.2,
        "active_best_angle_taps": "2-3",
        "passive_best_taps": 10,
    },
}
