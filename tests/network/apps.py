"""The main application split over the lab's two hosts."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import yaml

from tactile_mw.config import read_yaml
from tests.conftest import REPO
from tests.network.lab import ADDRESSES, Lab
from tests.network.profiles import profile

APP = REPO / "configs" / "contour_following.yaml"
SETS = ("params.max_steps=6", "params.seed=5")
HUB = f"{ADDRESSES['A']}:7447"
TCP_HUB = f"tcp/{HUB}"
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
    path.write_text(yaml.safe_dump(app, sort_keys=False))  # the modules start in the file's order
    return path


def start_daemons(lab: Lab, network: Path) -> dict[str, subprocess.Popen[str]]:
    """`tmw router` (the hub) on A, then `tmw daemon --host H` on every host, each returned once it serves."""
    lab.router("A", "--network", str(network.parent / "lab-router.yaml"), "--listen", TCP_HUB)
    daemons = {
        host: lab.tmw(host, "daemon", "--host", host, "--network", str(network), log=f"daemon-{host}.log")
        for host in lab.netns
    }
    for proc in daemons.values():
        assert lab.wait_log(proc, r"serving launches", timeout=60), lab.log(proc)
    return daemons


def lab_profiles(folder: Path, lease_ms: int | None = None) -> Path:
    """lab.yaml and lab-router.yaml in ``folder`` (lab.yaml with a shorter lease if asked); lab.yaml's path."""
    client = profile("lab.yaml")
    if lease_ms is not None:
        client["zenoh"] = {"transport/link/tx/lease": lease_ms}
    (folder / "lab.yaml").write_text(yaml.safe_dump(client))
    (folder / "lab-router.yaml").write_text(yaml.safe_dump(profile("lab-router.yaml")))
    return folder / "lab.yaml"


def three_host_app(folder: Path) -> Path:
    lab_profile = profile("lab.yaml")
    return split_app(
        folder,
        {host: lab_profile for host in ("A", "B", "C")},
        router={"host": "A", "listen": [TCP_HUB]},
        placement=PLACEMENT3,
    )
