"""One user's session on a secured router, driven line by line by a test: ``python -m tests.network.acl_probe
PROFILE``.

It speaks JSON lines: each line on stdin is ``{"op": ..., ...}``, and each answer is one line on stdout.
It uses plain zenoh-python on purpose: what it tries is what any program with this login could try, and
what its listeners see is what the router let through, before any check of tactile-mw's own.

- ``serve``: listen on exact keys (``subscribe``) and answer queries (``queryables``); what arrives is kept.
- ``attack``: ``puts`` (id, key), ``queries`` (id, key; all sent at once, answered within ``timeout``),
  ``tokens`` and ``queryables`` declared and kept, and a subscriber on ``**`` that keeps what arrives.
- ``put``: one put; ``query``: like attack's queries; ``liveliness``: the tokens visible under a pattern.
- ``report``: everything kept so far; ``exit``.
"""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path
from typing import Any

import zenoh

from tactile_mw.config import read_yaml
from tactile_mw.network import load_network, with_files_from


class Probe:
    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self.lock = threading.Lock()
        self.arrivals: list[dict[str, str]] = []
        self.queries_served: list[dict[str, str]] = []
        self.seen_by_wildcard: list[str] = []
        self.keep: list[Any] = []

    def _on_sample(self, listener: str, sample: zenoh.Sample) -> None:
        with self.lock:
            self.arrivals.append(
                {"listener": listener, "key": str(sample.key_expr), "id": sample.payload.to_bytes().decode()}
            )

    def _on_query(self, served: str, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes().decode() if query.payload is not None else ""
        with self.lock:
            self.queries_served.append({"queryable": served, "key": str(query.key_expr), "id": payload})
        query.reply(query.key_expr, served)

    def serve(self, subscribe: list[str], queryables: list[str]) -> dict[str, Any]:
        for key in subscribe:
            self.keep.append(self.session.declare_subscriber(key, lambda s, k=key: self._on_sample(k, s)))
        for key in queryables:
            self.keep.append(self.session.declare_queryable(key, lambda q, k=key: self._on_query(k, q)))
        return {"served": len(subscribe) + len(queryables)}

    def query(self, queries: list[list[str]], timeout: float) -> dict[str, list[str]]:
        pending = [(qid, self.session.get(key, payload=qid, timeout=timeout)) for qid, key in queries]
        answers: dict[str, list[str]] = {}
        for qid, replies in pending:
            answers[qid] = [
                r.ok.payload.to_bytes().decode() if r.ok is not None else "error" for r in replies
            ]
        return answers

    def attack(self, msg: dict[str, Any]) -> dict[str, Any]:
        self.keep.append(
            self.session.declare_subscriber("**", lambda s: self._keep_wild(s.payload.to_bytes().decode()))
        )
        for key in msg.get("tokens", []):
            self.keep.append(self.session.liveliness().declare_token(key))
        for key in msg.get("queryables", []):
            self.keep.append(self.session.declare_queryable(key, lambda q, k=key: self._on_query(k, q)))
        for pid, key in msg.get("puts", []):
            self.session.put(key, pid)
        return {"answers": self.query(msg.get("queries", []), msg.get("timeout", 3.0))}

    def _keep_wild(self, text: str) -> None:
        with self.lock:
            self.seen_by_wildcard.append(text)

    def liveliness(self, pattern: str) -> dict[str, Any]:
        replies = self.session.liveliness().get(pattern, timeout=2.0)
        return {"tokens": sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)}

    def report(self) -> dict[str, Any]:
        with self.lock:
            return {
                "arrivals": list(self.arrivals),
                "queries_served": list(self.queries_served),
                "seen_by_wildcard": list(self.seen_by_wildcard),
            }


def main() -> int:
    profile_path = Path(sys.argv[1])
    network = load_network(with_files_from(read_yaml(profile_path), profile_path.parent))
    try:
        session = zenoh.open(network.to_zenoh())
    except zenoh.ZError as exc:
        print(json.dumps({"error": str(exc)}), flush=True)
        return 1
    try:
        probe = Probe(session)
        print(json.dumps({"ready": True}), flush=True)
        for line in sys.stdin:
            msg = json.loads(line)
            op = msg["op"]
            if op == "exit":
                break
            if op == "serve":
                out = probe.serve(msg.get("subscribe", []), msg.get("queryables", []))
            elif op == "attack":
                out = probe.attack(msg)
            elif op == "put":
                session.put(msg["key"], msg["id"])
                out = {"put": msg["id"]}
            elif op == "query":
                out = {"answers": probe.query(msg["queries"], msg.get("timeout", 3.0))}
            elif op == "liveliness":
                out = probe.liveliness(msg["pattern"])
            elif op == "report":
                out = probe.report()
            else:
                out = {"error": f"unknown op {op!r}"}
            print(json.dumps(out), flush=True)
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
