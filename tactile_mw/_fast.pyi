"""Type stubs of the compiled hot path (tactile_mw/_fast.c)."""

from collections.abc import Callable
from typing import Any

class Codec:
    def __init__(
        self, cls: type, codec: Any, plain: tuple[str, ...], arrays: tuple[str, ...], field_names: Any
    ) -> None: ...
    def encode(self, msg: Any, seq: int, stamp: float) -> bytes: ...
    def decode(self, data: bytes) -> Any: ...
    def forget(self) -> None: ...

class Sender:
    closed: bool
    seq: int
    received: int
    delivered: int
    published: int
    def __init__(
        self, codec: Codec, put: Callable[[bytes], object], refuse: Callable[[Any], None]
    ) -> None: ...
    def __call__(self, msg: Any) -> int: ...

class Receiver:
    closed: bool
    received: int
    delivered: int
    published: int
    def __init__(
        self,
        codec: Codec,
        callback: Callable[[Any], object] | None,
        reject: Callable[[Exception], None],
        failed: Callable[[Exception], None],
        decode_error: type[Exception],
        push: Callable[[bytes], None] = ...,
        screen_start: bytes = ...,
        inject: Callable[[bytes], None] = ...,
    ) -> None: ...
    def __call__(self, sample: Any) -> None: ...
    def inject(self, data: bytes) -> None: ...
