"""The secured router's access-control list, made from an application's placement and connections.

Each host of the application is one machine with its own login (and certificate name, the same). Under
``default_permission: deny`` every login in the list may watch everything and send the read-only commands
(``help``, ``status``, ``describe``, ``get``), and besides only what its own modules need:

- publish the outputs of the modules placed on its host;
- serve their ``rpc`` commands and their services, and announce them (liveliness);
- call the services its modules' clients are connected to (``sim_world/robot``);
- run its host's daemon (``tmw daemon --host HOST``: announce ``daemon_<HOST>``, serve its RPC, send its
  events);
- the operator's host (``--operator``, by default the router's) may send every command to every module
  and daemon, and announce launches: it alone may launch.

:func:`access_control` gives the ``access_control:`` section of a router profile, as written by hand in
``configs/network/secure-router.yaml`` (a test checks the two allow the same). Rules are on exact ports
with ``**/`` in front (any namespace); see docs/operations.md, "The security model", for why a wildcard
put matches none of them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from tactile_mw.errors import ConfigError
from tactile_mw.module import modules
from tactile_mw.wiring import app_graph, offers

if TYPE_CHECKING:
    from tactile_mw.application import Application

#: What every login in the list may do, whatever it runs.
COMMON_RULES: list[dict[str, Any]] = [
    {
        "id": "observe",
        "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "reply"],
        "flows": ["ingress", "egress"],
        "permission": "allow",
        "key_exprs": ["**"],
    },
    {
        "id": "be_delivered",
        "messages": ["put", "delete", "query", "liveliness_token", "declare_queryable"],
        "flows": ["egress"],
        "permission": "allow",
        "key_exprs": ["**"],
    },
    {
        "id": "run_recorders",
        "messages": ["liveliness_token"],
        "flows": ["ingress"],
        "permission": "allow",
        "key_exprs": ["**/_alive/recorder_$*", "**/_alive/recorder_$*/**"],
    },
    {
        "id": "read_only_commands",
        "messages": ["query"],
        "flows": ["ingress"],
        "permission": "allow",
        "key_exprs": ["**/rpc/help", "**/rpc/status", "**/rpc/describe", "**/rpc/get"],
    },
]
EVERY_COMMAND: dict[str, Any] = {
    "id": "every_command",
    "messages": ["query"],
    "flows": ["ingress"],
    "permission": "allow",
    "key_exprs": ["**/rpc/*"],
}

ANNOUNCE_LAUNCHES: dict[str, Any] = {
    "id": "announce_launches",
    "messages": ["liveliness_token"],
    "flows": ["ingress"],
    "permission": "allow",
    "key_exprs": ["_tmw/_alive/launch_$*"],
}


def _daemon_keys(host: str) -> list[str]:
    """What the daemon of ``host`` announces, serves and sends (tactile_mw/daemon.py)."""
    return [
        f"_tmw/_alive/daemon_{host}",
        f"_tmw/_alive/daemon_{host}/**",
        f"_tmw/daemon_{host}/rpc/*",
        f"_tmw/daemon_{host}/events/**",
    ]


def _rule(rule_id: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "messages": messages,
        "flows": ["ingress"],
        "permission": "allow",
        "key_exprs": keys,
    }


def access_control(
    app: Application, logins: dict[str, str] | None = None, operator: str | None = None
) -> dict[str, Any]:
    """The ``access_control`` section for ``app``: one subject per host (its login: ``logins[host]``, else
    the host's name), allowed what the modules placed on it publish, serve, announce and call."""
    logins = dict(logins or {})
    for host in logins:
        if host not in app.hosts:
            raise ConfigError(
                f"--login {host}=...: the application has no host {host!r} ({', '.join(app.hosts)})"
            )
    operator = operator or (app.router.host if app.router is not None else None)
    if operator is not None and operator not in app.hosts:
        raise ConfigError(f"--operator {operator!r} is not one of the hosts ({', '.join(app.hosts)})")
    if app.unchecked:
        missing = ", ".join(sorted(app.unchecked))
        raise ConfigError(f"cannot list what {missing} publish on this machine: run tmw acl where they load")
    graph = app_graph(app)
    rules = [dict(rule) for rule in COMMON_RULES]
    policies = []
    subjects = []
    placed = [host for host in app.hosts if any(e.host == host for e in app.modules.values())]
    for host in placed:
        login = logins.get(host, host)
        names = [name for name, entry in app.modules.items() if entry.host == host]
        publishes, serves, announces = [], [], []
        for name in names:
            offered = offers(name, modules.load(app.modules[name].module))
            publishes += [f"**{port}" for port, offer in offered.items() if offer.kind == "topic"]
            serves += [
                f"**{port}/*" if port == f"/{name}/rpc" else f"**{port}"
                for port, o in offered.items()
                if o.kind == "rpc"
            ]
            announces += [f"**/_alive/{name}", f"**/_alive/{name}/**"]
        calls = sorted(
            {
                f"**{link.port}/*" if link.port.endswith("/rpc") else f"**{link.port}"
                for link in graph.links
                if link.kind == "rpc" and link.reader in names and host != operator
            }
        )
        own = [
            _rule(f"{login}_publishes", ["put", "delete"], publishes),
            _rule(f"{login}_serves", ["declare_queryable"], serves),
            _rule(f"{login}_announces", ["liveliness_token"], announces),
            _rule(f"{login}_calls", ["query"], calls),
            _rule(f"{login}_daemon", ["liveliness_token", "declare_queryable", "put"], _daemon_keys(host)),
        ]
        own = [rule for rule in own if rule["key_exprs"]]
        rules += own
        ids = [rule["id"] for rule in COMMON_RULES] + [rule["id"] for rule in own]
        if host == operator:
            ids += [EVERY_COMMAND["id"], ANNOUNCE_LAUNCHES["id"]]
        subjects.append({"id": login, "usernames": [login], "cert_common_names": [login]})
        policies.append({"rules": ids, "subjects": [login]})
    if operator in placed:
        rules += [dict(EVERY_COMMAND), dict(ANNOUNCE_LAUNCHES)]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def permissions(section: dict[str, Any]) -> set[tuple[str, str, str, str, str]]:
    """What an ``access_control`` section allows, in effect: (login, certificate, message, flow, key)."""
    rules = {rule["id"]: rule for rule in section.get("rules", [])}
    subjects = {subject["id"]: subject for subject in section.get("subjects", [])}
    allowed = set()
    for policy in section.get("policies", []):
        for subject_id in policy["subjects"]:
            subject = subjects[subject_id]
            for rule_id in policy["rules"]:
                rule = rules[rule_id]
                if rule.get("permission") != "allow":
                    continue
                for user in subject.get("usernames", []):
                    for cert in subject.get("cert_common_names", []):
                        for message in rule["messages"]:
                            for flow in rule["flows"]:
                                for key in rule["key_exprs"]:
                                    allowed.add((user, cert, message, flow, key))
    return allowed
