"""The secured profile's access-control list, every way in: each user x each port and RPC command x exact,
``*``, ``**`` and query keys, plus liveliness and serving, against Zenoh's own ACL on a real router.

Host A runs configs/network/secure-router.yaml as shipped (certificates moved to the test's folder). Each
user is a probe process (tests/network/acl_probe.py, plain zenoh-python) logged in with its machine's
profile. Owners' probes listen on every exact key of the thesis application's ports and RPC commands; each
user's probe then tries everything. What the listeners saw is compared with what the security model in
docs/operations.md promises, case by case.
"""

from __future__ import annotations

import json
import queue
import subprocess
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import pytest

from tactile_mw.certs import create_bundle
from tests.network.apps import HUB
from tests.network.lab import Lab
from tests.network.profiles import write_profile

pytestmark = [pytest.mark.netns, pytest.mark.slow]

ROBOT, CONTROLLER = "robot", "controller"
# Which machine's login runs each module (the split of docs/operations.md).
OWNER = {
    "sim_world": ROBOT,
    "motor_command": ROBOT,
    "tactile_sensor": ROBOT,
    "active_perception": CONTROLLER,
    "action_generation": CONTROLLER,
    "controller": CONTROLLER,
}
# Every port of the application, by the login allowed to publish it.
PORTS = {
    "/sim_world/skin": ROBOT,
    "/sim_world/state": ROBOT,
    "/sim_world/clock": ROBOT,
    "/motor_command/state": ROBOT,
    "/tactile_sensor/taps": ROBOT,
    "/tactile_sensor/reflex": ROBOT,
    "/action_generation/moves": CONTROLLER,
    "/controller/moves": CONTROLLER,
    "/controller/control": CONTROLLER,
    "/active_perception/belief": CONTROLLER,
    "/active_perception/decision": CONTROLLER,
}
COMMON = ("help", "status", "describe", "get", "set", "quit")
COMMANDS = {
    "sim_world": (*COMMON, "outline", "set_edge", "pose"),
    "motor_command": COMMON,
    "tactile_sensor": COMMON,
    "active_perception": (*COMMON, "reset", "restart"),
    "action_generation": (*COMMON, "start", "resume", "halt"),
    "controller": COMMON,
}
READ_ONLY = {"help", "status", "describe", "get"}
# The world's robot port: motor command's sim backend (robot machine) moves the simulated fingertip.
WORLD_ROBOT = "/sim_world/robot"


def may_publish(user: str, port: str) -> bool:
    return PORTS[port] == user


def may_send(user: str, command: str) -> bool:
    return user == CONTROLLER or (user == ROBOT and command in READ_ONLY)


class Probe:
    """A probe process, asked one JSON line at a time, each answer awaited within a bound."""

    def __init__(self, proc: subprocess.Popen[str], name: str) -> None:
        self.proc = proc
        self.name = name
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()
        first = self.next_line(30.0)
        assert first.get("ready"), f"{name} did not start: {first}"

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line)

    def next_line(self, timeout: float) -> dict[str, Any]:
        try:
            data = json.loads(self.lines.get(timeout=timeout))
        except queue.Empty:
            raise AssertionError(f"{self.name} gave no answer within {timeout} s") from None
        assert isinstance(data, dict)
        return data

    def ask(self, timeout: float = 30.0, **msg: Any) -> dict[str, Any]:
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps(msg) + "\n")
        self.proc.stdin.flush()
        return self.next_line(timeout)


@pytest.fixture
def certs(tmp_path: Path) -> Path:
    folder = tmp_path / "certs"
    # guest: a valid login and certificate that no policy names.
    create_bundle(folder, ["router=10.77.0.1", CONTROLLER, ROBOT, "guest"], [CONTROLLER, ROBOT, "guest"])
    return folder


def user_profiles(tmp_path: Path, certs: Path) -> dict[str, tuple[str, Path]]:
    """user -> (host, profile): the two shipped machine profiles, a guest, and a robot login that shows
    the controller's certificate."""
    profiles: dict[str, tuple[str, Path]] = {
        CONTROLLER: ("A", write_profile(tmp_path, "secure-controller.yaml", certs)),
        ROBOT: ("B", write_profile(tmp_path, "secure-robot.yaml", certs)),
    }
    for user, cert, login in (("guest", "guest", "guest"), ("mixed", CONTROLLER, ROBOT)):
        folder = tmp_path / user
        folder.mkdir()
        tls = {
            "root_ca_certificate": str(certs / "ca.pem"),
            "connect_certificate": str(certs / f"{cert}.pem"),
            "connect_private_key": str(certs / f"{cert}.key"),
            "enable_mtls": True,
        }
        auth = {"user": login, "password_file": str(certs / f"{login}.password")}
        profiles[user] = ("B", write_profile(folder, "secure-robot.yaml", certs, tls=tls, auth=auth))
    return profiles


def attempts(ns: str, user: str) -> tuple[list[list[str]], list[list[str]], dict[str, bool]]:
    """(puts, queries, expected): every key a user tries, each with an id, and whether it may pass."""
    puts: list[list[str]] = []
    queries: list[list[str]] = []
    expected: dict[str, bool] = {}

    def put(key: str, allowed: bool) -> None:
        pid = f"{user}:put:{key}"
        puts.append([pid, key])
        expected[pid] = allowed

    def query(key: str, allowed: bool) -> None:
        qid = f"{user}:query:{key}"
        if qid not in expected:
            queries.append([qid, key])
            expected[qid] = allowed

    # A wildcard passes the router only where the user's rules cover every key it could reach: then it
    # reaches nothing the exact keys would not (tactile-mw's ports and servers refuse it even so).
    for port in PORTS:
        module, leaf = port.strip("/").split("/")
        owner = may_publish(user, port)
        put(f"{ns}{port}", owner)
        for key in (f"{ns}/{module}/*", f"{ns}/*/{leaf}", f"{ns}/{module}/**", f"{ns}/**", "**"):
            put(key, False)
        for key in (f"*{port}", f"**{port}"):  # this port in every namespace: the owner's anyway
            put(key, owner)
    for module, commands in COMMANDS.items():
        for command in commands:
            query(f"{ns}/{module}/rpc/{command}", may_send(user, command))
            query(f"{ns}/*/rpc/{command}", may_send(user, command))
            query(f"*/{module}/rpc/{command}", may_send(user, command))
        query(f"{ns}/{module}/rpc/*", all(may_send(user, c) for c in commands))
        for key in (f"{ns}/{module}/**", f"{ns}/**", "**"):
            query(key, False)
    query(f"{ns}{WORLD_ROBOT}", user == ROBOT)
    query(f"{ns}/sim_world/*", False)
    return puts, queries, expected


USERS = (CONTROLLER, ROBOT, "guest", "mixed")


def test_every_user_x_every_port_and_command_x_exact_wildcard_and_query_keys(
    lab: Lab, tmp_path: Path, certs: Path
) -> None:
    router_profile = write_profile(tmp_path, "secure-router.yaml", certs)
    lab.router("A", "--network", str(router_profile), "--listen", f"tls/{HUB}")
    ns = f"t{uuid.uuid4().hex[:8]}"
    profiles = user_profiles(tmp_path, certs)

    def probe(user: str, role: str) -> Probe:
        host, path = profiles[user]
        return Probe(lab.python(host, "tests.network.acl_probe", str(path), log=f"{role}.log"), role)

    robot_side, controller_side = _serve_owners(probe, ns)
    attackers = {user: probe(user, f"{user}-attacker") for user in USERS}
    expected, answered = _attack(attackers, ns)
    _check_what_passed(robot_side, controller_side, ns, expected, answered)
    _check_announcing_and_serving(robot_side, controller_side, ns)
    _check_reading(attackers)


def _serve_owners(probe: Any, ns: str) -> tuple[Probe, Probe]:
    """The owners' listeners: every exact port key (robot machine) and every RPC key, each on its owner's;
    returned once both answer a query they may make (the router has their declarations)."""
    robot_side = probe(ROBOT, "robot-listener")
    controller_side = probe(CONTROLLER, "controller-listener")
    robot_side.ask(
        op="serve",
        subscribe=[f"{ns}{port}" for port in PORTS],
        queryables=[f"{ns}/{m}/rpc/*" for m, owner in OWNER.items() if owner == ROBOT]
        + [f"{ns}{WORLD_ROBOT}"],
    )
    controller_side.ask(
        op="serve", queryables=[f"{ns}/{m}/rpc/*" for m, owner in OWNER.items() if owner == CONTROLLER]
    )
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        answers = controller_side.ask(
            op="query",
            queries=[["warm-a", f"{ns}/motor_command/rpc/status"], ["warm-b", f"{ns}/controller/rpc/status"]],
            timeout=1.0,
        )["answers"]
        if all(answers.values()):
            return robot_side, controller_side
    raise AssertionError(f"the listeners never answered: {answers}")


def _attack(attackers: dict[str, Probe], ns: str) -> tuple[dict[str, bool], dict[str, list[str]]]:
    """Every user's puts and queries at once; returns what each case should do and the answers got."""
    expected: dict[str, bool] = {}
    answered: dict[str, list[str]] = {}
    for user, attacker in attackers.items():
        puts, queries, wanted = attempts(ns, user)
        expected.update(wanted)
        own = f"{ns}_{user}"  # tokens and impostor queryables in a namespace of the user's own
        result = attacker.ask(
            op="attack",
            puts=puts,
            queries=queries,
            tokens=[f"{own}/_alive/{module}" for module in OWNER] + [f"{own}/_alive/recorder_X"],
            queryables=[f"{own}/{module}/rpc/*" for module in OWNER],
            timeout=3.0,  # every query sent at once, each bounded: the answer comes after at most 3 s
        )
        # Its own impostor queryables answer its wildcards inside its session, never through the router.
        answered.update(
            {q: [r for r in rs if not r.startswith(f"{own}/")] for q, rs in result["answers"].items()}
        )
    return expected, answered


def _check_what_passed(
    robot_side: Probe,
    controller_side: Probe,
    ns: str,
    expected: dict[str, bool],
    answered: dict[str, list[str]],
) -> None:
    """What the listeners saw: a put passed if its id arrived anywhere; a query if a listener served it."""
    sentinel = f"{ns}/tactile_sensor/taps"
    robot_side.ask(op="put", key=sentinel, id="sentinel")
    deadline = time.monotonic() + 20
    report = robot_side.ask(op="report")
    while "sentinel" not in {a["id"] for a in report["arrivals"]} and time.monotonic() < deadline:
        report = robot_side.ask(op="report")
    served = report["queries_served"] + controller_side.ask(op="report")["queries_served"]
    passed = {a["id"] for a in report["arrivals"]} | {q["id"] for q in served}
    wrong = {
        what: ("passed" if what in passed else "denied")
        for what, allowed in expected.items()
        if (what in passed) != allowed
    }
    assert not wrong, f"{len(wrong)} of {len(expected)} cases not as the security model says: {wrong}"
    # A denied query got no answer at all (the router drops it); an allowed one on an exact key was answered.
    for qid, replies in answered.items():
        if not expected[qid]:
            assert not replies, (qid, replies)
        elif not any(c in qid.split(":query:")[1] for c in "*$"):
            assert replies, (qid, replies)
    # Sanity: the matrix has both outcomes for every policy user.
    for user in (CONTROLLER, ROBOT):
        outcomes = {allowed for what, allowed in expected.items() if what.startswith(f"{user}:")}
        assert outcomes == {True, False}


def _check_announcing_and_serving(robot_side: Probe, controller_side: Probe, ns: str) -> None:
    # Announcing: a user's tokens are seen only for its own modules (and recorders); none for the others.
    for user in USERS:
        tokens = robot_side.ask(op="liveliness", pattern=f"{ns}_{user}/_alive/**")["tokens"]
        mine = {f"{ns}_{user}/_alive/{m}" for m, owner in OWNER.items() if owner == user}
        if user in (CONTROLLER, ROBOT):
            mine.add(f"{ns}_{user}/_alive/recorder_X")
        assert set(tokens) == mine, (user, tokens)
    # Serving: the operator's queries reach an impostor's queryable only for modules the user owns.
    for user in USERS:
        queries = [[f"impostor:{user}:{m}", f"{ns}_{user}/{m}/rpc/status"] for m in OWNER]
        answers = controller_side.ask(op="query", queries=queries, timeout=2.0)["answers"]
        for m, owner in OWNER.items():
            assert bool(answers[f"impostor:{user}:{m}"]) == (owner == user), (user, m, answers)


def _check_reading(attackers: dict[str, Probe]) -> None:
    """Every policy user's '**' subscriber got the sentinel; a guest or a mixed identity nothing."""
    for user, attacker in attackers.items():
        deadline = time.monotonic() + 10
        seen = attacker.ask(op="report")["seen_by_wildcard"]
        while user in (CONTROLLER, ROBOT) and "sentinel" not in seen and time.monotonic() < deadline:
            seen = attacker.ask(op="report")["seen_by_wildcard"]
        assert ("sentinel" in seen) == (user in (CONTROLLER, ROBOT)), (user, seen[:5])
