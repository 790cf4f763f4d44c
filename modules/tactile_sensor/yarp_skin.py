"""Sensor backend for a real iCub fingertip through YARP (``id: yarp``).

The iCub skin publishes a ``yarp::sig::Vector`` of 192 doubles per hand at 50 Hz; a fingertip is 12 of
them (index finger: 0-11) on the compensated port (0 = no pressure). :class:`TapSegmenter` turns that
stream into taps: a tap starts when any taxel exceeds ``start_threshold`` and lasts ``samples`` frames,
beginning ``pre_samples`` frames before the onset, like the thesis's 2 s windows. The segmenter is pure
Python, so it is tested without YARP; only :class:`YarpSkin` imports the YARP bindings.
"""

from __future__ import annotations

import functools
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from pydantic import Field

from modules.backends import BackendParams, SensorBackend
from modules.messages import SkinTap
from tactile_mw.errors import ConfigError, ModuleError


class TapSegmenter:
    """Cuts a 50 Hz stream of taxel frames into fixed-length taps triggered by contact onset."""

    def __init__(self, n_taxels: int, samples: int, pre_samples: int, start_threshold: float) -> None:
        if not 0 <= pre_samples < samples:
            raise ConfigError("pre_samples must be at least 0 and less than samples")
        self.n_taxels = n_taxels
        self.samples = samples
        self.pre_samples = pre_samples
        self.start_threshold = start_threshold
        self._history: deque[np.ndarray] = deque(maxlen=pre_samples + 1)
        self._current: list[np.ndarray] | None = None

    def push(self, frame: np.ndarray) -> np.ndarray | None:
        """Add one frame; returns a (n_taxels, samples) uint8 tap when one is complete."""
        frame = np.clip(np.asarray(frame, dtype=np.float64), 0, 255)
        if frame.shape != (self.n_taxels,):
            raise ModuleError(f"a skin frame needs {self.n_taxels} taxels, got shape {frame.shape}")
        if self._current is None:
            self._history.append(frame)
            if frame.max() > self.start_threshold:
                self._current = list(self._history)
                self._history.clear()
        else:
            self._current.append(frame)
        if self._current is not None and len(self._current) >= self.samples:
            tap = np.stack(self._current[: self.samples], axis=1)
            self._current = None
            return np.rint(tap).astype(np.uint8)
        return None


class YarpSkinParams(BackendParams):
    port: str = Field(default="/icub/skin/right_hand_comp", description="compensated skin port to read")
    local_port: str = "/tactile_mw/skin:i"
    first_taxel: int = Field(
        default=0, ge=0, description="index of the fingertip's first taxel (index finger: 0)"
    )
    n_taxels: int = Field(default=12, ge=1)
    samples: int = Field(default=100, ge=2, description="frames per tap (2 s at 50 Hz)")
    pre_samples: int = Field(default=5, ge=0)
    start_threshold: float = Field(default=5.0, ge=0)


class YarpSkin(SensorBackend):
    Params = YarpSkinParams
    params: YarpSkinParams

    def open(self, node: Any, call_soon: Callable[[Callable[[], None]], None]) -> None:
        try:
            import yarp
        except ImportError:
            raise ModuleError(
                "the yarp backend needs the YARP Python bindings: conda install -c robotology yarp"
            ) from None
        p = self.params
        segmenter = TapSegmenter(p.n_taxels, p.samples, p.pre_samples, p.start_threshold)
        yarp.Network.init()
        self._port = yarp.BufferedPortVector()
        self._port.open(p.local_port)
        yarp.Network.connect(p.port, p.local_port)
        self._running = True

        def read_loop() -> None:
            while self._running:
                vector = self._port.read(True)
                if vector is None:
                    continue
                values = np.array([vector[i] for i in range(p.first_taxel, p.first_taxel + p.n_taxels)])
                tap = segmenter.push(values)
                if tap is not None:
                    call_soon(functools.partial(self.deliver, SkinTap(taxels=tap)))

        self._thread = threading.Thread(target=read_loop, name="yarp-skin", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._running = False
        port = getattr(self, "_port", None)
        if port is not None:
            port.interrupt()
            port.close()
