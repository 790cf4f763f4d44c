"""Configs: YAML, overrides, and errors that name the field."""

from __future__ import annotations

from pathlib import Path

import pytest

from tactile_mw.config import apply_overrides, load_config
from tactile_mw.errors import ConfigError, NetworkError
from tactile_mw.examples import TickerConfig
from tactile_mw.names import check_port_name, connection_port, port_module, resolve_port
from tactile_mw.network import NetworkConfig, load_network, open_session


def test_overrides_are_typed_and_nested() -> None:
    data = apply_overrides({"a": {"b": 1}}, ["a.b=2", "a.c=[1, 2]", "flag=true", "name=x"])
    assert data == {"a": {"b": 2, "c": [1, 2]}, "flag": True, "name": "x"}
    with pytest.raises(ConfigError, match="key.sub=value"):
        apply_overrides({}, ["novalue"])
    with pytest.raises(ConfigError, match="is a value, not a section"):
        apply_overrides({"a": 1}, ["a.b=2"])


def test_load_config_from_yaml_with_overrides(tmp_path: Path) -> None:
    path = tmp_path / "ticker.yaml"
    path.write_text("size: 5\nlabel: left\n")
    config = load_config(TickerConfig, path, ["size=7"])
    assert config.size == 7 and config.label == "left"


def test_bad_values_name_the_field(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("size: many\n")
    with pytest.raises(ConfigError, match="size"):
        load_config(TickerConfig, path)
    path.write_text("- a list\n")
    with pytest.raises(ConfigError, match="must hold a mapping"):
        load_config(TickerConfig, path)
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(TickerConfig, tmp_path / "missing.yaml")


def test_network_config_rejects_unknown_fields_and_zenoh_keys() -> None:
    with pytest.raises(ConfigError, match="network.moed: unknown setting"):
        load_network({"moed": "peer"})
    with pytest.raises(ConfigError, match="network.connect"):
        load_network({"connect": ["localhost:7447"]})
    with pytest.raises(ConfigError, match="'transport/link/tx/leese'"):
        NetworkConfig(zenoh={"transport/link/tx/leese": 3}).to_zenoh()
    NetworkConfig(zenoh={"transport/link/tx/lease": 3000}).to_zenoh()


def test_security_settings_pass_through_to_zenoh(tmp_path: Path) -> None:
    users = tmp_path / "users.txt"
    users.write_text("robot:secret\n")
    config = load_network(
        {
            "auth": {"user": "robot", "password": "secret", "dictionary_file": str(users)},
            "access_control": {"enabled": True, "default_permission": "deny"},
        }
    ).to_zenoh()
    assert '"robot"' in config.get_json("transport/auth/usrpwd/user")
    assert config.get_json("access_control/enabled") == "true"


def test_unreachable_router_gives_a_hint() -> None:
    with pytest.raises(NetworkError, match="tmw router"):
        open_session(NetworkConfig(connect=["tcp/127.0.0.1:1"], connect_timeout_s=0.2))


def test_port_names() -> None:
    assert resolve_port("taps", "sensor") == "/sensor/taps"
    assert resolve_port("/a/b", "sensor") == "/a/b"
    assert connection_port("tactile_sensor/taps") == connection_port("/tactile_sensor/taps")
    assert connection_port("tactile_sensor/taps") == "/tactile_sensor/taps"
    assert port_module("/tactile_sensor/taps") == "tactile_sensor"
    with pytest.raises(ConfigError, match=r"inputs.taps: 'taps' is not a connection: write MODULE/PORT"):
        connection_port("taps", "inputs.taps")
    for bad in ("taps", "/", "/a//b", "/a b", "/a/*"):
        with pytest.raises(ConfigError):
            check_port_name(bad)
