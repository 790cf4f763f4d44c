"""docs/architecture.md's "Write your own" works as written: its files, installed as a package of their own
(a dist-info with the entry points of its pyproject lines), give a module and a backend that are found by
name, selectable in an application file, conform, and do what the text says."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / "docs" / "architecture.md"
FENCE = re.compile(r"^```(\w*)\n(.*?)^```$", re.S | re.M)
RUN_TIMEOUT_S = 300


def section_files() -> dict[str, str]:
    """The section's code blocks that name a file (``# file: PATH`` first), by path."""
    text = DOC.read_text()
    start = text.index("\n## Write your own")
    end = text.find("\n## ", start + 1)
    files: dict[str, str] = {}
    for lang, body in FENCE.findall(text[start : end if end > 0 else len(text)]):
        first, _, rest = body.partition("\n")
        assert first.startswith("# file: "), f"a {lang} block of the section names no file: {first!r}"
        files[first.removeprefix("# file: ").strip()] = rest
    return files


def install(files: dict[str, str], root: Path) -> Path:
    """Put the package's modules on a site folder with a dist-info holding its entry points."""
    site = root / "site"
    for path, body in files.items():
        target = (site if path.startswith("lab_skin/") else root / "lab") / path
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(body)
    dist = site / "lab_skin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: lab-skin\nVersion: 0.1\n")
    groups = tomllib.loads(files["pyproject.toml"])["project"]["entry-points"]
    (dist / "entry_points.txt").write_text(
        "".join(
            f"[{group}]\n" + "".join(f"{name} = {value}\n" for name, value in entries.items()) + "\n"
            for group, entries in groups.items()
        )
    )
    return site


def run(args: list[str], site: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(REPO)])}
    return subprocess.run(
        args, check=False, cwd=REPO, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S
    )


USE_IT = textwrap.dedent(
    """
    import socket, sys, time
    from pathlib import Path

    import numpy as np

    from modules.backends import sensor_backends
    from modules.messages import Tap
    from tactile_mw.launcher import load_application
    from tactile_mw.module import build_module, modules
    from tactile_mw.testing import MockNode, MockRuntime, check_backend, check_module

    assert "press_counter" in modules.names() and "udp_skin" in sensor_backends.names()
    app = load_application(Path(sys.argv[1]) / "lab.yaml")
    assert app.modules["tactile_sensor"].config["backend"]["id"] == "udp_skin"
    check_module("press_counter")
    check_backend("udp_skin", sensor_backends)

    # The module counts presses with contact over its threshold.
    runtime = MockRuntime(build_module("press_counter", {"min_pressure": 40}))
    for pressure in (80.0, 20.0, 90.0):
        runtime.feed("taps", Tap(taxels=np.zeros((12, 100), np.uint8), x_mm=0, y_mm=0, contact=True,
                                 max_pressure=pressure))
    assert [c.presses for c in runtime.outputs("counts")] == [1, 2], runtime.outputs("counts")
    assert runtime.command("status").data["presses"] == 2
    runtime.stop()

    # The backend turns a datagram of 12 x 100 bytes into a tap, and counts one of another size.
    skin = sensor_backends.make("udp_skin", params=sensor_backends.load("udp_skin").Params())
    delivered, scheduled = [], []
    skin.bind(delivered.append)
    skin.open(MockNode("lab"), scheduled.append)
    try:
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        taxels = np.arange(1200, dtype=np.uint32).astype(np.uint8).reshape(12, 100)
        sender.sendto(b"short", ("127.0.0.1", skin.status()["port"]))
        sender.sendto(taxels.tobytes(), ("127.0.0.1", skin.status()["port"]))
        deadline = time.monotonic() + 10
        while not scheduled and time.monotonic() < deadline:
            time.sleep(0.01)
        sender.close()
        scheduled[0]()
        assert (delivered[0].taxels == taxels).all()
        assert skin.status()["taps"] == 1 and skin.status()["bad_datagrams"] == 1, skin.status()
    finally:
        skin.close()
    print("used as written")
    """
)


def test_the_write_your_own_section_runs_as_written(tmp_path: Path) -> None:
    files = section_files()
    assert {"lab_skin/press_counter.py", "lab_skin/udp_skin.py", "pyproject.toml", "lab.yaml"} <= set(files)
    site = install(files, tmp_path)

    used = run([sys.executable, "-c", USE_IT, str(tmp_path / "lab")], site)
    assert used.returncode == 0 and "used as written" in used.stdout, used.stderr[-3000:]

    # The section's own test, and the suite's conformance test, which finds both through the entry points.
    checked = run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            str(tmp_path / "lab" / "tests" / "test_lab_skin.py"),
            "tests/modules/test_conformance.py::test_every_registered_module_conforms[press_counter]",
            "tests/modules/test_conformance.py::test_every_registered_backend_conforms[sensor-udp_skin]",
        ],
        site,
    )
    assert checked.returncode == 0 and "3 passed" in checked.stdout, (
        checked.stdout[-3000:] + checked.stderr[-2000:]
    )
