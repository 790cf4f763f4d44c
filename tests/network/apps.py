"""The main application split over the lab's two hosts."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from tactile_mw.config import read_yaml
from tests.conftest import REPO
from tests.network.lab import ADDRESSES

APP = REPO / "configs" / "contour_following.yaml"
SETS = ("params.max_steps=6", "params.seed=5")
HUB = f"{ADDRESSES['A']}:7447"
# The controller machine decides and commands; the robot machine senses and moves.
PLACEMENT = {
    "sim_world": "B",
    "motor_command": "B",
    "tactile_sensor": "B",
    "active_perception": "A",
    "action_generation": "A",
    "controller": "A",
}
# Over three machines: the world and the robot's drivers, the perception and decisions, the controller.
PLACEMENT3 = {
    "sim_world": "B",
    "motor_command": "B",
    "tactile_sensor": "C",
    "active_perception": "C",
    "action_generation": "A",
    "controller": "A",
}


def split_app(
    folder: Path,
    networks: dict[str, dict[str, Any]],
    router: dict[str, Any] | None,
    placement: dict[str, str] = PLACEMENT,
) -> Path:
    """contour_following.yaml with hosts A and B (or those of ``placement``), each host's network a
    profile's settings."""
    app = read_yaml(APP)
    app["router"] = router
    app["hosts"] = {host: {"network": network} for host, network in networks.items()}
    for name, entry in app["modules"].items():
        entry["host"] = placement[name]
    path = folder / "split.yaml"
    path.write_text(yaml.safe_dump(app))
    return path
