"""Bad input at every port of every live module: nothing crashes, rejects are counted, results unchanged."""

from __future__ import annotations

import contextlib
import math
import os
import struct

import pytest
import zenoh
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from modules.messages import Clock, Reflex
from tactile_mw.discovery import NodeWatcher, list_alive
from tactile_mw.errors import DecodeError
from tactile_mw.messages import MAGIC, decode_frame, encode
from tactile_mw.module import Command, CommandReply
from tactile_mw.node import Node
from tests.conftest import REPO, wait_until
from tests.modules.apps import running_app
from tests.modules.test_distributed import in_process

STEPS = 6
MODULES = {
    "sim_world",
    "motor_command",
    "tactile_sensor",
    "active_perception",
    "action_generation",
    "controller",
}

frame_of_another_type = st.sampled_from(
    [encode(Clock(sim_time_s=1.0)), encode(Reflex(pressure=1.0, taxel=0)), encode(Command(command="help"))]
)
garbage = st.binary(max_size=3000)
truncated = frame_of_another_type.flatmap(lambda b: st.integers(0, len(b) - 1).map(lambda n: b[:n]))


def _schema_of(payload: bytes) -> str | None:
    """The schema id of a whole frame (as discovery announces a port's), None for anything else."""
    try:
        frame = decode_frame(payload)
    except DecodeError:
        return None
    return f"{frame.schema}/{frame.version}"


def raw_frame(head: bytes, stamp: float = 1.0) -> bytes:
    return MAGIC + struct.pack("<IQdQ", len(head), 1, stamp, 0) + head


non_finite = st.sampled_from(
    [
        raw_frame(b'{"schema":"motor.Move","version":1,"fields":{},"arrays":{}}', stamp=math.nan),
        raw_frame(
            b'{"schema":"tactile.Reflex","version":1,"fields":{"pressure":1e999,"taxel":0},"arrays":{}}'
        ),
    ]
)
huge_and_empty = st.sampled_from([b"", MAGIC + b"\xff" * 28 + os.urandom(300_000)])
payloads = st.lists(
    st.one_of(garbage, frame_of_another_type, truncated, non_finite, huge_and_empty), min_size=30, max_size=60
)


# A failing batch holds a huge sample: its report is long, and that warning must not hide the failure.
@pytest.mark.filterwarnings("ignore::hypothesis.errors.HypothesisWarning")
# Each example is a whole live run: generate a couple, never shrink (a failing batch is reported whole).
@settings(
    max_examples=2,
    deadline=None,
    phases=[Phase.generate],
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(batch=payloads)
def test_fuzzing_every_port_changes_nothing(tmp_path_factory, batch: list[bytes]) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("fuzz")
    # Taps at 0.5 s, so the run outlasts the fuzzing and the status queries after it; a step starved of
    # CPU on a loaded machine is not taken for a stall (a retried step would change the taps after it).
    slow_robot = "modules.motor_command.config.backend={id: sim, params: {tap_duration_s: 0.5}}"
    patient = "modules.controller.config.stall_s=60"
    sets = (f"params.max_steps={STEPS}", "params.seed=5", slow_robot, patient)
    with running_app(REPO / "configs" / "contour_following.yaml", out, *sets) as run:
        with Node("fuzzer", run.network(), announce=False) as node:
            watcher = NodeWatcher(node.session, run.namespace)
            assert watcher.wait_for(lambda alive: alive >= MODULES, timeout=60), run.log
            watcher.close()
            found: list[list[tuple[str, str, str]]] = [[]]

            def every_service_announced() -> bool:
                # A port's token is declared after its node's: wait for every module's service.
                found[0] = sorted(
                    {
                        (p.direction, p.port, p.schema)
                        for info in list_alive(node.session, run.namespace).values()
                        for p in info.ports
                    }
                )
                return sum(direction == "rpc" for direction, _, _ in found[0]) == len(MODULES) + 1

            assert wait_until(every_service_announced, 30.0), found[0]  # and the world's robot port
            ports = found[0]
            inputs = [(port, schema) for direction, port, schema in ports if direction == "in"]
            rpcs = [port for direction, port, _ in ports if direction == "rpc"]
            assert len(inputs) >= 8
            for i, payload in enumerate(batch):
                # A whole frame of a port's own type is not bad input there (a Reflex on motor command's
                # reflex input withdraws the robot, as it must): it goes to the next port of another type.
                own = _schema_of(payload)
                targets = [port for port, schema in inputs if schema != own]
                node.session.put(
                    node.key(targets[i % len(targets)]),
                    payload,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                )
                rpc = rpcs[i % len(rpcs)]
                # A module's commands each have a key of their own: garbage goes to its status command's.
                key = node.key(rpc) + ("/status" if rpc.endswith("/rpc") else "")
                with contextlib.suppress(zenoh.ZError):  # "empty and closed": answered already, or refused
                    node.session.get(key, payload=payload, timeout=2.0).try_recv()
            # Every rejected sample is counted where it arrived.
            rejected = {}
            for name in MODULES:
                client = node.rpc_client(f"/{name}/rpc", Command, CommandReply, timeout=5.0)
                status = client.call(Command(command="status")).data
                assert status["state"] == "running", name
                rejected[name] = status["rejected_total"]
        assert all(
            rejected[name] > 0
            for name in ("motor_command", "tactile_sensor", "active_perception", "controller")
        )
        assert run.wait(timeout=120) == 0, run.log[-3000:]
        results = run.results()
    expected = in_process("active", 0.9, 5, STEPS)
    assert [s["perceived_angle_deg"] for s in results["steps"]] == [
        e.perception.decision.angle_deg for e in expected
    ]
    assert [s["taps"] for s in results["steps"]] == [e.perception.decision.taps for e in expected]
