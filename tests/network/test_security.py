"""The secured profile on two machines: who gets in, and who may publish motor commands."""

from __future__ import annotations

import json
import time
import uuid
from pathlib import Path
from typing import Any

import pytest

from tactile_mw.certs import create_bundle
from tests.network.apps import HUB
from tests.network.lab import CONNECT_TIMEOUT_S, REFUSED, START_UP_S, Lab, last_error, timed_runs
from tests.network.profiles import make_certs, profile, write_profile

pytestmark = [pytest.mark.netns, pytest.mark.slow]


@pytest.fixture
def certs(tmp_path: Path) -> Path:
    return make_certs(tmp_path / "certs")


@pytest.fixture
def secured(lab: Lab, tmp_path: Path, certs: Path) -> Lab:
    """Host A runs the secured router of configs/network/secure-router.yaml."""
    router_profile = write_profile(tmp_path, "secure-router.yaml", certs)
    lab.router("A", "--network", str(router_profile), "--listen", f"tls/{HUB}")
    return lab


def test_only_the_right_credentials_and_certificates_get_in(
    secured: Lab, tmp_path: Path, certs: Path
) -> None:
    (tmp_path / "wrong.password").write_text("not-the-password\n")
    strangers = tmp_path / "strangers"
    create_bundle(strangers, ["robot"])  # another CA, a certificate with the right name
    tls = profile("secure-robot.yaml", certs)["tls"]
    variants: dict[str, dict[str, Any]] = {
        "wrong password": {"auth": {"user": "robot", "password_file": str(tmp_path / "wrong.password")}},
        "unknown user": {"auth": {"user": "mallory", "password": "guess"}},
        "no credentials": {"auth": None},
        "certificate of another CA": {
            "tls": {
                **tls,
                "connect_certificate": str(strangers / "robot.pem"),
                "connect_private_key": str(strangers / "robot.key"),
            }
        },
        "no client certificate": {"tls": {"root_ca_certificate": tls["root_ca_certificate"]}},
        "plain tcp to the tls port": {"connect": [f"tcp/{HUB}"], "tls": None},
    }
    robot = write_profile(tmp_path, "secure-robot.yaml", certs)
    runs = {"robot": ("B", "list", "--network", str(robot), "--timeout", "0.5")}
    for i, (name, changes) in enumerate(variants.items()):
        folder = tmp_path / f"variant{i}"
        folder.mkdir()
        path = write_profile(folder, "secure-robot.yaml", certs, **changes)
        runs[name] = ("B", "list", "--network", str(path), "--timeout", "0.5")
    results = timed_runs(secured, runs)
    ok, _ = results.pop("robot")
    assert ok.returncode == 0, ok.stderr
    assert "no modules alive" in ok.stdout
    for name, (result, seconds) in results.items():
        error = last_error(result)
        assert result.returncode == 1, f"{name}: {result.stdout} {result.stderr}"
        assert error.startswith("error: ") and REFUSED in error and HUB in error, f"{name}: {result.stderr}"
        assert seconds < CONNECT_TIMEOUT_S + START_UP_S, f"{name}: refused after {seconds:.1f} s"
    # Refusals do not take the router down: the robot still gets in.
    again = secured.run("B", "list", "--network", str(robot), "--timeout", "0.5")
    assert again.returncode == 0, again.stderr


def motor_status(lab: Lab, network: str, namespace: str) -> dict[str, Any]:
    reply = lab.run(
        "A", "rpc", "motor_command", "status", "--json", "--network", network, "--namespace", namespace
    )
    assert reply.returncode == 0, reply.stderr
    data = json.loads(reply.stdout)["data"]
    assert isinstance(data, dict)
    return data


def test_an_authenticated_user_but_the_controller_cannot_publish_motor_commands(
    secured: Lab, tmp_path: Path, certs: Path
) -> None:
    namespace = f"t{uuid.uuid4().hex[:8]}"
    robot = str(write_profile(tmp_path, "secure-robot.yaml", certs))
    controller = str(write_profile(tmp_path, "secure-controller.yaml", certs))
    # The robot machine: motor command and the simulated world it moves in.
    robot_side = [
        secured.tmw("B", "run", name, "--network", robot, "--namespace", namespace, log=f"{name}.log")
        for name in ("sim_world", "motor_command")
    ]
    for proc, name in zip(robot_side, ("sim_world", "motor_command"), strict=True):
        assert secured.wait_log(proc, rf"{name} running", timeout=30), secured.log(proc)
    move = '{"command_id": %d, "distance_mm": 1.0, "direction_deg": 0.0, "tap": false}'
    publications = [
        # The robot machine's login may publish elsewhere: a reflex reaches motor command...
        ("B", robot, "/tactile_sensor/reflex", "tactile.Reflex", '{"pressure": 1.0, "taxel": 0}'),
        # ...but not a motor command (motor command reads action generation's moves); the controller's may.
        ("B", robot, "/action_generation/moves", "motor.Move", move % 1),
        ("A", controller, "/action_generation/moves", "motor.Move", move % 2),
    ]
    for host, network, port, schema, fields in publications:
        pub = secured.run(
            host,
            "pub",
            port,
            "--json",
            fields,
            "--type",
            schema,
            "--network",
            network,
            "--namespace",
            namespace,
        )
        assert pub.returncode == 0, pub.stderr  # a publisher is not told: the router drops the sample
        assert "nobody subscribes" not in pub.stderr  # it saw motor command's subscription
    deadline = time.monotonic() + 20
    status = motor_status(secured, controller, namespace)
    while (status["executed"] < 1 or status["busy"]) and time.monotonic() < deadline:
        time.sleep(0.2)
        status = motor_status(secured, controller, namespace)
    # One reflex and exactly one move, command 2's: command 1 never reached motor command.
    assert status["reflexes"] == 1, status
    assert status["executed"] == 1, status
    assert status["duplicates"] == 0 and status["refused"] == 0, status
    for proc in robot_side:
        assert secured.stop(proc) == 0, secured.log(proc)


def test_rpc_commands_follow_each_login_s_role_on_real_modules(
    secured: Lab, tmp_path: Path, certs: Path
) -> None:
    namespace = f"t{uuid.uuid4().hex[:8]}"
    robot = str(write_profile(tmp_path, "secure-robot.yaml", certs))
    controller = str(write_profile(tmp_path, "secure-controller.yaml", certs))
    modules = [
        secured.tmw("B", "run", "motor_command", "--network", robot, "--namespace", namespace, log="mc.log"),
        secured.tmw(
            "A", "run", "action_generation", "--network", controller, "--namespace", namespace, log="ag.log"
        ),
    ]
    for proc, name in zip(modules, ("motor_command", "action_generation"), strict=True):
        assert secured.wait_log(proc, rf"{name} running", timeout=30), secured.log(proc)

    def rpc(host: str, network: str, *words: str) -> tuple[int, str]:
        result = secured.run(host, "rpc", *words, "--network", network, "--namespace", namespace)
        return result.returncode, result.stdout + result.stderr

    runs = {
        # The robot machine's login may read any module's state...
        ("robot", "status motor_command"): ("B", robot, "motor_command", "status"),
        ("robot", "get action_generation"): ("B", robot, "action_generation", "get", "step_mm"),
        # ...but not stop a module, change a parameter, or move the robot through action generation.
        ("robot", "quit motor_command"): ("B", robot, "motor_command", "quit"),
        ("robot", "set motor_command"): ("B", robot, "motor_command", "set", "watchdog_s", "9"),
        ("robot", "start action_generation"): ("B", robot, "action_generation", "start", "30", "30"),
        ("robot", "halt action_generation"): ("B", robot, "action_generation", "halt"),
        # The controller's login is the operator's.
        ("controller", "set action_generation"): (
            "A",
            controller,
            "action_generation",
            "set",
            "step_mm",
            "3",
        ),
    }
    results = {what: rpc(*args) for what, args in runs.items()}
    for (user, what), (code, output) in results.items():
        allowed = user == "controller" or what.split()[0] in ("status", "get")
        if allowed:
            assert code == 0, (user, what, output)
        else:
            assert code == 1, (user, what, output)
            assert "access control does not let this login send it" in output, (user, what, output)
            assert output.count("\n") == 1, output  # one line
    # Nothing the robot's login sent took effect: both modules still run, step_mm is the controller's 3.
    for proc in modules:
        assert proc.poll() is None, secured.log(proc)
    code, output = rpc("A", controller, "action_generation", "get", "step_mm")
    assert code == 0 and json.loads(output) == {"step_mm": 3.0}, output
    code, output = rpc("A", controller, "motor_command", "status", "--json")
    assert code == 0 and json.loads(output)["data"]["executed"] == 0, output
    code, output = rpc("A", controller, "motor_command", "quit")
    assert code == 0, output
    assert modules[0].wait(timeout=10) == 0, secured.log(modules[0])
    assert secured.stop(modules[1]) == 0, secured.log(modules[1])
