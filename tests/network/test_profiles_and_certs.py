"""The shipped profiles load everywhere a profile goes; `tmw certs` makes certificates that chain up."""

from __future__ import annotations

import socket
import stat
from pathlib import Path

import pytest
import yaml
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
from typer.testing import CliRunner

from tactile_mw.certs import create_bundle, read_passwords
from tactile_mw.cli.common import network_from
from tactile_mw.cli.main import app as tmw
from tactile_mw.errors import ConfigError, NetworkError
from tactile_mw.launcher import load_application
from tactile_mw.network import NetworkConfig, load_network, open_session
from tests.conftest import free_port
from tests.network.apps import APP
from tests.network.profiles import PROFILES, make_certs, profile, write_profile

SHIPPED = sorted(p.name for p in PROFILES.glob("*.yaml"))


def test_the_profiles_we_document_are_shipped() -> None:
    assert SHIPPED == [
        "lab-router.yaml",
        "lab.yaml",
        "local.yaml",
        "secure-controller.yaml",
        "secure-robot.yaml",
        "secure-router.yaml",
    ]


@pytest.mark.parametrize("name", SHIPPED)
def test_each_profile_is_a_network_file_for_every_command(tmp_path: Path, name: str) -> None:
    certs = make_certs(tmp_path / "certs")
    path = write_profile(tmp_path, name, certs)
    net = network_from(path)  # what every tmw command does with --network FILE
    config = net.to_zenoh()
    assert config.get_json("mode") == f'"{net.mode}"'
    if name.startswith("secure"):
        assert net.tls is not None and net.tls.enable_mtls
        assert net.auth is not None
        assert all(e.startswith("tls/") for e in net.connect + net.listen)
    if name == "secure-router.yaml":
        assert config.get_json("access_control/enabled") == "true"
    if name in ("secure-controller.yaml", "secure-robot.yaml"):
        user = name.removeprefix("secure-").removesuffix(".yaml")
        password = read_passwords(certs / "passwords.txt")[user]
        assert config.get_json("transport/auth/usrpwd/password") == f'"{password}"'  # from password_file


@pytest.mark.parametrize("name", ["local.yaml", "lab.yaml", "secure-controller.yaml", "secure-robot.yaml"])
def test_each_client_profile_is_an_application_network(tmp_path: Path, name: str) -> None:
    certs = make_certs(tmp_path / "certs")
    settings = profile(name, certs)
    app = yaml.safe_load(APP.read_text())
    app["network"] = {**app["network"], **settings}  # as the application's network
    app["hosts"] = {"local": {}, "B": {"network": settings}}  # and as a host's
    path = tmp_path / "app.yaml"
    path.write_text(yaml.safe_dump(app))
    loaded = load_application(path)
    for host in ("local", "B"):
        net = loaded.host_network(host)
        assert net.connect == settings["connect"] and net.namespace == "contour"
        assert net.tls == load_network(settings).tls
        net.to_zenoh()


def test_certificate_paths_are_absolute_or_relative_to_their_file_and_must_exist(tmp_path: Path) -> None:
    certs = make_certs(tmp_path / "certs")
    relative = {"root_ca_certificate": "certs/ca.pem"}
    with pytest.raises(
        ConfigError, match=r"network.tls.root_ca_certificate: .*relative path outside any profile file"
    ):
        load_network({"tls": relative})
    with pytest.raises(
        ConfigError, match=r"no file .*missing.pem; make test certificates .*tmw certs create"
    ):
        load_network({"tls": {"root_ca_certificate": str(certs / "missing.pem")}})
    with pytest.raises(ConfigError, match="network.auth.password_file: .*relative path"):
        load_network({"auth": {"user": "robot", "password_file": "robot.password"}})
    with pytest.raises(ConfigError, match="password or password_file, not both"):
        load_network(
            {"auth": {"user": "robot", "password": "x", "password_file": str(certs / "robot.password")}}
        )
    # In a profile file, a relative path means relative to that file, wherever the command runs from.
    profile_file = tmp_path / "robot.network.yaml"
    profile_file.write_text(
        yaml.safe_dump({"tls": relative, "auth": {"user": "robot", "password_file": "certs/robot.password"}})
    )
    from_file = network_from(profile_file)
    assert from_file.tls is not None and from_file.tls.root_ca_certificate == certs / "ca.pem"
    assert from_file.auth is not None and from_file.auth.password_file == certs / "robot.password"
    # The launcher writes each module's network to a temporary file: absolute paths survive the trip.
    net = load_network({"tls": {"root_ca_certificate": str(certs / "ca.pem")}})
    copy = tmp_path / "elsewhere" / "module.network.yaml"
    copy.parent.mkdir()
    copy.write_text(yaml.safe_dump(net.model_dump(mode="json")))
    assert network_from(copy).tls == net.tls


def test_an_application_names_certificates_relative_to_its_own_file(tmp_path: Path) -> None:
    certs = make_certs(tmp_path / "lab" / "certs")
    app = yaml.safe_load(APP.read_text())
    app["network"] = {**app["network"], "tls": {"root_ca_certificate": "certs/ca.pem"}}
    app["hosts"] = {
        "local": {},
        "B": {"network": {"auth": {"user": "robot", "password_file": "certs/robot.password"}}},
    }
    app["router"] = {"network": {"auth": {"dictionary_file": "certs/passwords.txt"}}}
    path = tmp_path / "lab" / "app.yaml"
    path.write_text(yaml.safe_dump(app))
    loaded = load_application(path)
    tls = loaded.host_network("local").tls
    assert tls is not None and tls.root_ca_certificate == certs / "ca.pem"
    auth = loaded.host_network("B").auth
    assert auth is not None and auth.password_file == certs / "robot.password"
    assert loaded.router is not None
    assert loaded.router.network["auth"]["dictionary_file"] == str(certs / "passwords.txt")


def test_a_listener_that_refuses_is_told_apart_from_no_listener() -> None:
    with socket.socket() as silent:  # accepts TCP but speaks no Zenoh: like a router refusing the session
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        endpoint = f"tcp/127.0.0.1:{silent.getsockname()[1]}"
        with pytest.raises(NetworkError, match=rf"{endpoint} is up but did not accept this session.*auth"):
            open_session(NetworkConfig(connect=[endpoint], connect_timeout_s=0.3))
    nobody = f"tcp/127.0.0.1:{free_port()}"
    with pytest.raises(NetworkError, match=rf"could not reach a router at {nobody}.*tmw router"):
        open_session(NetworkConfig(connect=[nobody], connect_timeout_s=0.3))


def test_certs_chain_to_their_ca_and_name_their_host(tmp_path: Path) -> None:
    folder = tmp_path / "certs"
    written = create_bundle(folder, ["router=10.77.0.1,hub.lab", "robot"], ["controller", "robot"])
    assert {p.name for p in written} == {
        "ca.pem", "ca.key", "router.pem", "router.key", "robot.pem", "robot.key",
        "passwords.txt", "controller.password", "robot.password",
    }  # fmt: skip
    ca = x509.load_pem_x509_certificate((folder / "ca.pem").read_bytes())
    router = x509.load_pem_x509_certificate((folder / "router.pem").read_bytes())
    router.verify_directly_issued_by(ca)
    assert router.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "router"
    alt = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert [str(a) for a in alt.get_values_for_type(x509.IPAddress)] == ["10.77.0.1"]
    assert alt.get_values_for_type(x509.DNSName) == ["router", "hub.lab"]
    usages = router.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(usages)
    for secret in ("ca.key", "router.key", "robot.key", "passwords.txt", "robot.password"):
        assert stat.S_IMODE((folder / secret).stat().st_mode) == 0o600, secret
    passwords = read_passwords(folder / "passwords.txt")
    assert (folder / "robot.password").read_text().strip() == passwords["robot"]
    assert len(set(passwords.values())) == 2
    # Adding a host later keeps the CA and everyone's passwords.
    again = create_bundle(folder, ["controller"], ["controller", "robot", "operator"])
    assert folder / "ca.pem" not in again
    assert x509.load_pem_x509_certificate((folder / "ca.pem").read_bytes()) == ca
    x509.load_pem_x509_certificate((folder / "controller.pem").read_bytes()).verify_directly_issued_by(ca)
    after = read_passwords(folder / "passwords.txt")
    assert {k: after[k] for k in passwords} == passwords and "operator" in after


def test_tmw_certs_command(tmp_path: Path) -> None:
    runner = CliRunner()
    made = runner.invoke(tmw, ["certs", "create", str(tmp_path), "router=10.77.0.1", "robot", "-u", "robot"])
    assert made.exit_code == 0, made.output
    assert str(tmp_path / "router.pem") in made.output.splitlines()
    shown = runner.invoke(tmw, ["certs", "show", str(tmp_path / "router.pem")])
    assert shown.exit_code == 0, shown.output
    assert "CN=router" in shown.output and "10.77.0.1" in shown.output
    for args, message in (
        (["no good"], "certificate name 'no good'"),
        (["ca"], "would overwrite ca.pem"),
        (["-u", "../etc"], "user name '../etc'"),
    ):
        bad = runner.invoke(tmw, ["certs", "create", str(tmp_path), *args])
        assert bad.exit_code == 1 and message in bad.output, bad.output
    (tmp_path / "ca.key").unlink()
    lost = runner.invoke(tmw, ["certs", "create", str(tmp_path), "robot"])
    assert lost.exit_code == 1 and "no certificate authority" in lost.output
