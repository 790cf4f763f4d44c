"""The YARP backends pass the conformance check opened for real: against a name server in a namespace.

Elsewhere (tests/modules/test_conformance.py) they are checked for their declarations only, since opening
them needs YARP's name server.
"""

from __future__ import annotations

import pytest

from tests.yarp.lab import YarpLab

pytestmark = [pytest.mark.yarp, pytest.mark.slow]

CHECK = """
import sys
from modules.backends import robot_backends, sensor_backends
from tactile_mw.testing import check_backend
registry = {"sensor": sensor_backends, "robot": robot_backends}[sys.argv[1]]
check_backend("yarp", registry)
print("conforms")
"""


@pytest.mark.parametrize("kind", ["sensor", "robot"])
def test_the_yarp_backends_conform_opened_against_a_real_name_server(yarp_lab: YarpLab, kind: str) -> None:
    import sys

    yarp_lab.wait_name_server(yarp_lab.started[0][0])
    result = yarp_lab.run(sys.executable, "-c", CHECK, kind, timeout=60.0)
    assert result.returncode == 0 and "conforms" in result.stdout, result.stderr[-3000:]
