"""Type stubs of the compiled hot path (tactile_mw/_fast.c)."""

from collections.abc import Callable
from typing import Any

class Codec:
    def __init__(
        self, cls: type, codec: Any, plain: tuple[str, ...], arrays: tuple[str, ...], field_names: Any
    ) -> None: ...
    def encode(self, msg: Any, seq: int, stamp: float, source: int = 0) -> bytes: ...
    def decode(self, data: bytes) -> Any: ...
    def forget(self) -> None: ...

class SeenWindow:
    def peek(self, frame: bytes) -> str | None: ...
    def admit(self, frame: bytes) -> str | None: ...

class Sender:
    closed: bool
    seq: int
    source: int
    received: int
    delivered: int
    published: int
    def __init__(
        self,
        codec: Codec,
        put: Callable[[bytes], object],
        refuse: Callable[[Any], None],
        put_copies: bool = ...,
        source: int = ...,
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
        key: str,
        foreign: Callable[[str], None],
        window: SeenWindow,
        key_expr: Any = ...,
        push: Callable[[bytes], None] = ...,
        screen_start: bytes = ...,
        inject: Callable[[bytes], None] = ...,
    ) -> None: ...
    def __call__(self, sample: Any) -> None: ...
    def inject(self, data: bytes) -> None: ...

class Buffer:
    on_ready: Callable[[], object] | None
    received: int
    dropped: int
    delivered: int
    published: int
    def __init__(self, depth: int, latest: bool, block_s: float, on_full: Callable[[], object]) -> None: ...
    def push(self, frame: bytes) -> None: ...
    def pop(self, timeout: float | None) -> bytes | None: ...
    def pop_all(self) -> list[bytes]: ...
    def close(self) -> None: ...
    def __len__(self) -> int: ...
