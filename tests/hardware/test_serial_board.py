"""The ``serial`` sensor backend: the frame format, bad frames counted and dropped, taps as the sim makes them."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from modules.backends import sensor_backends
from modules.messages import MotorState, SkinTap
from modules.tactile_sensor import TactileSensor
from modules.tactile_sensor.serial_board import (
    FrameParser,
    SerialBoard,
    SerialBoardParams,
    crc16,
    encode_frame,
)
from tactile_mw.errors import ModuleError
from tactile_mw.messages import encode
from tactile_mw.module import build_module
from tactile_mw.testing import MockNode, MockRuntime
from tests.conftest import wait_until
from tests.hardware.board_emulator import BoardEmulator, TapPlayer
from tests.hardware.conftest import TIME_SCALE


def a_tap(peak: int = 120, seed: int = 0) -> np.ndarray:
    """A noisy 12 x 100 press: five quiet frames, then a ramp, a hold and a release (onset at column 5)."""
    rng = np.random.default_rng(seed)
    profile = np.concatenate([np.zeros(5), np.linspace(10, 1, 10), np.ones(70), np.linspace(1, 0, 15)])
    gains = rng.uniform(0.3, 1.0, size=12)
    tap = np.outer(gains, profile) * peak
    tap[:, 5:] += rng.integers(0, 20, size=(12, 95))  # noise: no two frames alike
    tap[:, 5] = np.maximum(tap[:, 5], 30)  # a clear onset
    return np.rint(np.clip(tap, 0, 255)).astype(np.uint8)


# -- the format, without a port ---------------------------------------------------------------------
def test_the_checksum_is_crc16_ccitt_false() -> None:
    assert crc16(b"123456789") == 0x29B1


@pytest.mark.parametrize("value_type", [0, 1])
def test_frames_round_trip_even_one_byte_at_a_time(value_type: int) -> None:
    values = np.arange(12) * (300 if value_type else 20)
    stream = b"".join(encode_frame(seq, values + seq, value_type) for seq in range(5))
    parser = FrameParser(12)
    frames = [frame for byte in stream for frame, _ in parser.feed(bytes([byte]))]
    assert [f.sequence for f in frames] == [0, 1, 2, 3, 4]
    assert all((f.values == values + f.sequence).all() for f in frames)
    assert parser.bad == dict.fromkeys(parser.bad, 0) and parser.noise_bytes == 0


def test_each_kind_of_bad_frame_is_counted_by_reason_and_dropped() -> None:
    good = [encode_frame(seq, np.full(12, seq)) for seq in range(10)]
    corrupt = bytearray(good[1])
    corrupt[9] ^= 0x40
    wrong_count = encode_frame(2, np.zeros(16))
    wrong_version = good[3][:2] + b"\x07" + good[3][3:]
    stream = (
        good[0]
        + bytes(corrupt)
        + wrong_count
        + wrong_version
        + good[4][:10]  # truncated: the next frame starts before it ended
        + b"\x00\x13noise"
        + good[6]
        + good[5]  # late: after 6
        + good[6]  # a duplicate
        + good[9]  # 7 and 8 lost
    )
    parser = FrameParser(12)
    frames = list(parser.feed(stream))
    assert [(f.sequence, missing) for f, missing in frames] == [(0, 0), (6, 5), (9, 2)]
    assert parser.bad == {"crc": 1, "truncated": 1, "bad_header": 2, "out_of_order": 2}
    assert parser.lost == 7  # 1-5 (bad or missing) and 7-8
    assert parser.noise_bytes > 0


def test_a_board_that_restarts_its_count_is_followed() -> None:
    parser = FrameParser(12)
    stream = b"".join(encode_frame(seq, np.zeros(12)) for seq in (40000, 40001, 0, 1))
    assert [f.sequence for f, _ in parser.feed(stream)] == [40000, 40001, 0, 1]
    assert parser.restarts == 1 and parser.bad["out_of_order"] == 0


def test_the_backend_is_registered() -> None:
    assert sensor_backends.load("serial") is SerialBoard


def test_bad_params_fail_at_load_naming_the_field() -> None:
    with pytest.raises(ValueError, match="pre_samples must be less than samples"):
        SerialBoardParams(samples=5, pre_samples=5)


# -- the backend on an emulated board ---------------------------------------------------------------
class Board:
    """A backend on an emulated board, collecting what it delivers."""

    def __init__(self, emulator: BoardEmulator, player: TapPlayer, backend: SerialBoard) -> None:
        self.emulator = emulator
        self.player = player
        self.backend = backend
        self.taps: list[SkinTap] = []
        self._lock = threading.Lock()

    def deliver(self, tap: SkinTap) -> None:
        with self._lock:
            self.taps.append(tap)

    def play_and_wait_quiet(self, tap: np.ndarray) -> None:
        """Play ``tap`` and wait until it and the tap window after it have gone through."""
        start = self.backend.parser.frames + sum(self.backend.parser.bad.values())
        self.player.play(tap)
        assert wait_until(
            lambda: (
                not self.player.playing
                and self.backend.parser.frames + sum(self.backend.parser.bad.values()) > start + 130
            ),
            timeout=20,
        )


@pytest.fixture
def boards(tmp_path: Path) -> Iterator[Callable[..., Board]]:
    made: list[Board] = []

    def make(emulator_kw: dict[str, Any] | None = None, **params: Any) -> Board:
        player = TapPlayer()
        emulator = BoardEmulator(player, time_scale=TIME_SCALE, **(emulator_kw or {})).start()
        params.setdefault("trigger", "contact")  # no robot here: every press is a tap
        backend = SerialBoard(SerialBoardParams(port=emulator.port, **params))
        board = Board(emulator, player, backend)
        backend.bind(board.deliver)
        made.append(board)
        backend.open(MockNode("test"), lambda f: f())
        return board

    yield make
    for board in made:
        board.backend.close()
        board.emulator.close()


def test_a_press_becomes_one_tap_equal_to_what_the_board_measured(boards) -> None:  # type: ignore[no-untyped-def]
    board = boards()
    tap = a_tap()
    board.play_and_wait_quiet(tap)
    assert len(board.taps) == 1
    np.testing.assert_array_equal(board.taps[0].taxels, tap)
    assert board.taps[0].sample_rate_hz == 50.0
    assert board.taps[0].command_id == 0  # no motion was reported


def test_uint16_boards_are_scaled_to_the_taxel_range(boards) -> None:  # type: ignore[no-untyped-def]
    board = boards({"value_type": 1}, full_scale=4095.0)
    tap = a_tap()
    board.player.play((tap.astype(np.float64) * 4095 / 255).round().astype(np.uint16))
    assert wait_until(lambda: len(board.taps) == 1, timeout=20)
    assert np.abs(board.taps[0].taxels.astype(int) - tap.astype(int)).max() <= 1


def test_frames_that_are_all_bad_never_become_taps(boards) -> None:  # type: ignore[no-untyped-def]
    board = boards()
    for fault in ("corrupt", "truncate", "bad_header"):
        setattr(board.emulator.faults, fault, 100)
        board.play_and_wait_quiet(a_tap(peak=200))
    assert board.taps == []
    bad = board.backend.status()["bad_frames"]
    assert bad["crc"] >= 100 and bad["truncated"] >= 100 and bad["bad_header"] >= 100
    board.play_and_wait_quiet(a_tap())
    assert len(board.taps) == 1  # and once the line is clean, taps come again


def test_a_bad_frame_inside_a_tap_is_bridged_by_holding_the_last_frame(boards) -> None:  # type: ignore[no-untyped-def]
    board = boards()
    tap = a_tap()
    sent_before = board.emulator.sent
    board.player.play(tap)
    assert wait_until(lambda: board.emulator.sent >= sent_before + 40, timeout=20)
    board.emulator.faults.corrupt = 1
    assert wait_until(lambda: len(board.taps) == 1, timeout=20)
    got = board.taps[0].taxels.astype(int)
    differing = np.flatnonzero((got != tap).any(axis=0))
    assert len(differing) == 1  # one column: the corrupted frame's place
    column = int(differing[0])
    np.testing.assert_array_equal(got[:, column], tap[:, column - 1])  # held from the frame before
    status = board.backend.status()
    assert status["bad_frames"]["crc"] == 1 and status["filled_frames"] == 1


def test_reordered_frames_drop_the_late_one(boards) -> None:  # type: ignore[no-untyped-def]
    board = boards()
    board.emulator.faults.reorder = 3
    assert wait_until(lambda: board.backend.status()["bad_frames"]["out_of_order"] == 3, timeout=20)
    assert board.backend.status()["lost_frames"] >= 3


def test_a_long_gap_discards_the_tap_being_recorded(boards) -> None:  # type: ignore[no-untyped-def]
    board = boards(max_gap_frames=3)
    sent_before = board.emulator.sent
    board.player.play(a_tap())
    assert wait_until(lambda: board.emulator.sent >= sent_before + 30, timeout=20)
    board.emulator.faults.drop = 10
    assert wait_until(lambda: not board.player.playing, timeout=20)
    assert wait_until(lambda: board.backend.status()["discarded_taps"] == 1, timeout=20)
    assert board.taps == []


def test_a_press_longer_than_a_tap_window_is_one_tap(boards) -> None:  # type: ignore[no-untyped-def]
    board = boards()
    long_press = np.concatenate([a_tap()[:, :60], np.full((12, 150), 90, np.uint8), a_tap()[:, 60:]], axis=1)
    board.play_and_wait_quiet(long_press)
    assert len(board.taps) == 1


def test_noise_on_the_line_is_skipped(boards) -> None:  # type: ignore[no-untyped-def]
    board = boards()
    board.emulator.faults.noise = b"\xa5\x00\xa5\xa5\x5a\x01garbage"
    board.play_and_wait_quiet(a_tap())
    assert len(board.taps) == 1 and board.backend.status()["noise_bytes"] > 0


def test_a_board_unplugged_and_back_is_reopened(boards, tmp_path) -> None:  # type: ignore[no-untyped-def]
    link = tmp_path / "tmw-skin"
    board = boards({"link": link}, reconnect_poll_s=0.1)
    board.emulator.unplug(0.5)
    assert wait_until(lambda: board.backend.status()["reconnects"] == 1, timeout=20)
    board.play_and_wait_quiet(a_tap())
    assert len(board.taps) == 1


def test_a_wrong_baud_rate_fails_at_open_with_what_to_check(tmp_path) -> None:  # type: ignore[no-untyped-def]
    emulator = BoardEmulator(TapPlayer(), time_scale=TIME_SCALE, baud=115200).start()
    try:
        backend = SerialBoard(SerialBoardParams(port=emulator.port, baud=9600, first_frame_timeout_s=1.0))
        with pytest.raises(ModuleError, match=r"no valid frame at 9600 baud .*check params.baud"):
            backend.open(MockNode("test"), lambda f: f())
        assert backend._thread is not None and not backend._thread.is_alive()
    finally:
        emulator.close()


def test_a_taxel_count_mismatch_says_what_the_frames_carry() -> None:
    emulator = BoardEmulator(TapPlayer(n_taxels=16), time_scale=TIME_SCALE).start()
    try:
        backend = SerialBoard(SerialBoardParams(port=emulator.port, first_frame_timeout_s=1.0))
        with pytest.raises(
            ModuleError, match=r"frames say version 1, value type 0, 16 taxels; params.n_taxels is 12"
        ):
            backend.open(MockNode("test"), lambda f: f())
    finally:
        emulator.close()


# -- through the tactile sensor module ---------------------------------------------------------------
def test_the_module_stamps_board_taps_with_the_moving_commands_pose_and_shows_bad_frames() -> None:
    player = TapPlayer()
    emulator = BoardEmulator(player, time_scale=TIME_SCALE).start()
    runtime = MockRuntime(
        build_module(TactileSensor, {"backend": {"id": "serial", "params": {"port": emulator.port}}})
    )
    try:

        def motor(command_id: int, status: str, x: float, y: float) -> None:
            state = MotorState(command_id=command_id, status=status, x_mm=x, y_mm=y)  # type: ignore[arg-type]
            runtime.bus.deliver("/motor_command/state", encode(state, seq=command_id, stamp=1.0))

        # A press while the robot is not tapping (a hand on the fingertip) is no tap of the experiment.
        player.play(a_tap())
        sensor = runtime.module.sensor
        assert wait_until(lambda: sensor.counts["extra_presses"] == 1, timeout=20)
        assert wait_until(lambda: not player.playing, timeout=20)
        motor(7, "moving", 0.0, 0.0)
        assert wait_until(lambda: runtime.pump() >= 0 and runtime.module.sensor._moving == 7, timeout=5)
        emulator.faults.corrupt = 2  # between taps: counted, harmless
        player.play(a_tap())
        assert wait_until(lambda: runtime.pump() >= 0 and runtime.module.sensor.counts["taps"] == 1, 20)
        motor(7, "tapped", 3.0, 4.0)
        assert wait_until(lambda: runtime.pump() >= 0 and len(runtime.outputs("taps")) == 1, 10)
        tap = runtime.outputs("taps")[0]
        assert (tap.command_id, tap.x_mm, tap.y_mm, tap.contact) == (7, 3.0, 4.0, True)
        reply = runtime.command("status")
        assert reply.ok and reply.data["backend"]["bad_frames"]["crc"] == 2
        assert reply.data["taps"] == 1
        # A tap over the air touches nothing, and is a tap all the same, as in the simulation.
        motor(8, "moving", 3.0, 4.0)
        assert wait_until(lambda: runtime.pump() >= 0 and runtime.module.sensor._history_of == 8, timeout=5)
        motor(8, "tapped", 9.0, 4.0)
        assert wait_until(lambda: runtime.pump() >= 0 and len(runtime.outputs("taps")) == 2, 10)
        quiet = runtime.outputs("taps")[1]
        assert (quiet.command_id, quiet.x_mm, quiet.contact) == (8, 9.0, False)
        assert quiet.taxels.shape == (12, 100) and quiet.taxels.max() == 0
        assert runtime.command("status").data["backend"]["quiet_taps"] == 1
    finally:
        runtime.stop()
        emulator.close()
