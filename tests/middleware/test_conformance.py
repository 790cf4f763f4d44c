"""check_module and check_backend find what breaks the runtime's contract, and pass what keeps it."""

from __future__ import annotations

import abc
import threading
from typing import Any

import pytest
from pydantic import ConfigDict, Field

from tactile_mw import testing
from tactile_mw.backends import Backend, BackendParams, BackendRegistry
from tactile_mw.errors import ConformanceError
from tactile_mw.examples import Relay, Tick, Ticker
from tactile_mw.module import Input, Module, ModuleConfig, Output, rpc_command
from tactile_mw.node import NodeProtocol
from tactile_mw.rpc import Executor


def problems_of(check: Any, *args: Any, **kwargs: Any) -> str:
    with pytest.raises(ConformanceError) as caught:
        check(*args, **kwargs)
    return str(caught.value)


def test_the_example_modules_conform_by_class_and_by_name() -> None:
    testing.check_module(Ticker)
    testing.check_module(Relay)
    testing.check_module("relay", {"gain": 2.0})


class LooseConfig(ModuleConfig):
    model_config = ConfigDict(extra="allow")


class NeedsAFile(ModuleConfig):
    path: str = Field(description="no default")


def test_declaration_problems_are_listed_together() -> None:
    class Sloppy(Module[LooseConfig]):
        config_model = LooseConfig
        default_name = "sloppy"
        runtime_params = ("gain",)
        out = Output(Tick, "ticks")
        also_out = Output(Tick, "ticks")
        default_connections = {"ticks": "ticker/ticks"}
        ticks = Input(Tick, handler="on_tik")

        @rpc_command("status", "my own status")
        def my_status(self) -> str:
            return "mine"

        def on_set(self) -> None:  # type: ignore[override]
            """Takes none of the (param, value) the runtime passes."""

    report = problems_of(testing.check_module, Sloppy)
    assert report.startswith("Sloppy does not conform:")
    assert 'extra="forbid"' in report
    assert "runtime_params names 'gain'" in report
    assert "ports out and also_out are both out on /sloppy/ticks" in report
    assert "rpc command 'status' hides the built-in command" in report
    assert "input ticks names no method on_tik" in report
    assert "on_set(self) cannot be called as Module.on_set(self, param, value)" in report


def test_a_default_config_that_does_not_validate_is_reported_and_a_given_one_is_used() -> None:
    class Reader(Module[NeedsAFile]):
        config_model = NeedsAFile
        default_name = "reader"

    assert "the default config (no settings) does not validate" in problems_of(testing.check_module, Reader)
    testing.check_module(Reader, {"path": "/tmp/taps.npz"})


def test_a_module_whose_on_stop_fails_or_that_leaves_a_thread_running_does_not_conform(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(testing, "THREADS_END_WITHIN_S", 0.2)
    released = threading.Event()

    class Leaky(Module[ModuleConfig]):
        default_name = "leaky"
        default_connections = {"ticks": "ticker/ticks"}
        ticks = Input(Tick, handler="on_tick")

        def on_start(self) -> None:
            threading.Thread(target=released.wait, args=(10.0,), name="leaky-worker", daemon=True).start()

        def on_tick(self, tick: Tick) -> None:
            """Nothing to do."""

        def on_stop(self) -> None:
            raise RuntimeError("the device was already gone")

    try:
        report = problems_of(testing.check_module, Leaky)
    finally:
        released.set()
    assert "1 error(s) in its handlers, update or on_stop" in report
    assert "threads still running 0.2 s after it stopped: leaky-worker" in report


def test_a_module_that_fails_to_start_is_reported_with_the_error() -> None:
    class NoDevice(Module[ModuleConfig]):
        default_name = "no_device"

        def on_start(self) -> None:
            raise OSError("no such device /dev/ttyACM9")

    assert "does not start on a MockRuntime: OSError: no such device /dev/ttyACM9" in problems_of(
        testing.check_module, NoDevice
    )


def test_what_is_not_a_module_is_refused() -> None:
    assert "is not a Module subclass" in problems_of(testing.check_module, Tick)  # type: ignore[arg-type]


class Probe(Backend):
    """A kind of backend: a subclass must say how far it measures."""

    def measure(self, depth_mm: float) -> float:
        raise NotImplementedError


probes: BackendRegistry[Probe] = BackendRegistry("probe", Probe, group="tactile_mw.test_probes")


class RulerParams(BackendParams):
    length_mm: float = 300.0


class Ruler(Probe):
    Params = RulerParams

    def open(self, node: NodeProtocol, call_soon: Executor) -> None:
        self._sub = node.subscriber("/ruler/ticks", Tick, callback=lambda tick: None)

    def measure(self, depth_mm: float) -> float:
        return min(depth_mm, 300.0)

    def status(self) -> dict[str, Any]:
        return {"length_mm": 300.0}


def test_a_backend_keeping_its_kinds_contract_conforms_by_class_and_by_name() -> None:
    probes.register("ruler", Ruler)
    testing.check_backend(Ruler, probes)
    testing.check_backend("ruler", probes, params={"length_mm": 150.0})


def test_backend_contract_problems_are_listed() -> None:
    class LooseParams(BackendParams):
        model_config = ConfigDict(extra="ignore")

    class Careless(Probe):
        Params = LooseParams

        def open(self, node: NodeProtocol) -> None:  # type: ignore[override]
            """Forgets call_soon."""

        def measure(self) -> float:  # type: ignore[override]
            return 0.0

    report = problems_of(testing.check_backend, Careless, probes)
    assert "open(self, node) cannot be called as Probe.open(self, node, call_soon)" in report
    assert "measure(self) cannot be called as Probe.measure(self, depth_mm)" in report
    assert (
        'Params LooseParams must forbid unknown fields (model_config = ConfigDict(extra="forbid"))' in report
    )


def test_a_backend_of_another_kind_or_one_that_fails_to_open_does_not_conform() -> None:
    class Stranger(Backend):
        pass

    assert "is not a subclass of Probe" in problems_of(testing.check_backend, Stranger, probes)

    class Unplugged(Ruler):
        def open(self, node: NodeProtocol, call_soon: Executor) -> None:
            raise OSError("/dev/ttyUSB7: no such device")

    report = problems_of(testing.check_backend, Unplugged, probes)
    assert "does not open on an in-memory node: OSError: /dev/ttyUSB7: no such device" in report
    testing.check_backend(Unplugged, probes, open_it=False)  # the declarations alone are right
    assert "pass check_backend(..., params={...})" in problems_of(
        testing.check_backend, Ruler, probes, params={"length": 1}
    )


@pytest.mark.filterwarnings(
    "ignore::pytest.PytestUnhandledThreadExceptionWarning"
)  # the thread's, on purpose
def test_a_backend_whose_thread_dies_of_an_uncaught_exception_does_not_conform() -> None:
    class Crashing(Ruler):
        def open(self, node: NodeProtocol, call_soon: Executor) -> None:
            self._reader = threading.Thread(target=self._read, name="crashing-reader")
            self._reader.start()

        def _read(self) -> None:
            raise ValueError("frame of 7 bytes")

        def close(self) -> None:
            self._reader.join(timeout=5.0)

    report = problems_of(testing.check_backend, Crashing, probes)
    assert "a thread died of an uncaught exception: crashing-reader: ValueError: frame of 7 bytes" in report


class Gauge(Backend, abc.ABC):
    """A kind whose base leaves its one method to implement."""

    @abc.abstractmethod
    def read_mm(self) -> float: ...


def test_a_backend_leaving_an_abstract_method_of_its_kind_does_not_conform() -> None:
    gauges: BackendRegistry[Gauge] = BackendRegistry("gauge", Gauge, group="tactile_mw.test_gauges")

    class Unfinished(Gauge):
        pass

    assert "leaves abstract methods of Gauge unimplemented: read_mm" in problems_of(
        testing.check_backend, Unfinished, gauges
    )
