"""RPC requests are taken only on their own exact key: a module's commands each on a key of their own, and
no wildcard query carrying a request past access control written for exact keys."""

from __future__ import annotations

import json
from collections.abc import Iterator

import numpy as np
import pytest

from tactile_mw.errors import RpcError
from tactile_mw.examples import Tick
from tactile_mw.messages import encode
from tactile_mw.module import Command, CommandReply
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tests.conftest import wait_until


@pytest.fixture
def served(network: NetworkConfig) -> Iterator[tuple[Node, Node, list[str]]]:
    """Node alpha serves /alpha/rpc (routed by command) and /alpha/plain (not routed); beta calls."""
    handled: list[str] = []

    def handle(req: Command) -> CommandReply:
        handled.append(req.command)
        return CommandReply(ok=True, text=req.command)

    def plain(req: Tick) -> Tick:
        handled.append(f"plain {req.count}")
        return req

    with Node("alpha", network) as a, Node("beta", network, announce=False) as b:
        a.rpc_server("/alpha/rpc", Command, CommandReply, handle)
        a.rpc_server("/alpha/plain", Tick, Tick, plain)
        client = b.rpc_client("/alpha/rpc", Command, CommandReply, timeout=2.0)
        assert wait_until(lambda: _answers(client), 10.0), "the server never answered"
        handled.clear()
        yield a, b, handled


def _tick(count: int) -> Tick:
    return Tick(count=count, values=np.zeros(2))


def _answers(client) -> bool:  # type: ignore[no-untyped-def]
    try:
        return client.call(Command(command="status"), timeout=0.5).ok
    except RpcError:
        return False


def _raw_replies(node: Node, key: str, payload: bytes) -> list[dict[str, str]]:
    """Every reply to a hand-made query, errors decoded; what a user with plain zenoh-python would see."""
    out: list[dict[str, str]] = []
    for reply in node.session.get(key, payload=payload, timeout=2.0):
        if reply.err is not None:
            out.append(json.loads(reply.err.payload.to_bytes()))
        elif reply.ok is not None:
            out.append({"kind": "ok", "key": str(reply.ok.key_expr)})
    return out


def test_each_command_travels_on_its_own_key(served) -> None:  # type: ignore[no-untyped-def]
    a, b, handled = served
    ns = a.namespace
    client = b.rpc_client("/alpha/rpc", Command, CommandReply, timeout=2.0)
    assert client.call(Command(command="quit")).text == "quit"
    # The same request sent by hand on its own key is served like the client's.
    replies = _raw_replies(b, f"{ns}/alpha/rpc/status", encode(Command(command="status")))
    assert replies == [{"kind": "ok", "key": f"{ns}/alpha/rpc/status"}]
    assert handled == ["quit", "status"]


@pytest.mark.parametrize(
    "suffix",
    ["/alpha/rpc/*", "/alpha/*/*", "/*/rpc/*", "/**", "/alpha/rpc/status", "/alpha/rpc/qu$*"],
    ids=[
        "command-wildcard",
        "port-wildcard",
        "module-wildcard",
        "namespace-everything",
        "other-command",
        "dsl",
    ],
)
def test_a_request_on_any_other_key_is_refused_and_counted(served, suffix: str) -> None:  # type: ignore[no-untyped-def]
    a, b, handled = served
    server = next(p for p in a._ports if getattr(p, "port", "") == "/alpha/rpc")
    before = server.stats.rejected["wrong-key"]
    replies = _raw_replies(b, f"{a.namespace}{suffix}", encode(Command(command="quit")))
    refused = [r for r in replies if r["kind"] == "wrong-key"]
    assert refused, f"no refusal among {replies}"
    assert "exact key" in refused[0]["message"]
    assert not any(r["kind"] == "ok" for r in replies)
    assert "quit" not in handled, "a request on a wildcard key reached the handler"
    assert server.stats.rejected["wrong-key"] == before + 1


def test_a_query_on_everything_is_refused_by_every_server(served) -> None:  # type: ignore[no-untyped-def]
    _, b, handled = served
    # '**' reaches the plain server too; a valid Tick payload must not run it.
    replies = _raw_replies(b, "**", encode(_tick(7)))
    assert not any(r["kind"] == "ok" for r in replies), replies
    assert any(r["kind"] == "wrong-key" for r in replies), replies
    assert handled == []


def test_a_plain_port_serves_its_exact_key(served) -> None:  # type: ignore[no-untyped-def]
    _, b, handled = served
    client = b.rpc_client("/alpha/plain", Tick, Tick, timeout=2.0)
    assert client.call(_tick(3)).count == 3
    assert handled == ["plain 3"]


@pytest.mark.parametrize("command", ["a/b", "*", "**", "x$*", "q?x=1", "#", ""])
def test_a_command_that_is_not_a_plain_name_is_not_sent(served, command: str) -> None:  # type: ignore[no-untyped-def]
    _, b, handled = served
    client = b.rpc_client("/alpha/rpc", Command, CommandReply, timeout=2.0)
    with pytest.raises(RpcError, match="not a plain name"):
        client.call(Command(command=command))
    assert handled == []
