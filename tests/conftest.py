"""Shared test set-up: headless MuJoCo, and `--busy N` to run the tests beside N busy processes.

`pytest --busy 2 -m realtime` runs the timing-sensitive tests while two other processes spin on the
CPU at normal priority (issue 13: on a loaded 2-core machine the suite must still pass). .ci/run does
this once for the RTDE tests.
"""

import os
import secrets
import subprocess
import sys

import pytest
from vm_steal import pytest_runtest_call, pytest_runtest_makereport  # noqa: F401 - hooks (vm_steal.py)

pytest_plugins = ["pytester"]  # tests/test_vm_steal.py runs pytest on a file of its own

os.environ.setdefault("MUJOCO_GL", "egl")
# One Ray token for the whole test process (recent Ray has token authentication on by default): a
# bare ray.init() then uses it instead of writing ~/.ray/auth_token in the user's home, and every
# cluster a test starts (cfpc_mj.experiments.raycluster.LocalCluster) agrees with the token Ray's client caches.
os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32))

#: A process that burns one core until it is killed or its parent (the pytest process) is gone.
_BUSY_SRC = """
import os, sys
parent = int(sys.argv[1])
while True:
    for _ in range(200000):
        pass
    if os.getppid() != parent:
        break
"""


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--busy", type=int, default=0, metavar="N",
                     help="run the tests beside N busy processes (one spinning core each, normal priority)")


@pytest.fixture(scope="session", autouse=True)
def busy_machine(request: pytest.FixtureRequest):
    """N processes spinning at normal priority for the whole session (`--busy N`); yields their PIDs."""
    n = request.config.getoption("--busy")
    procs = [subprocess.Popen([sys.executable, "-c", _BUSY_SRC, str(os.getpid())]) for _ in range(n)]
    try:
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            p.kill()
            p.wait(timeout=10)


def pytest_report_header(config: pytest.Config) -> str | None:
    n = config.getoption("--busy")
    return f"busy: {n} processes spinning beside the tests" if n else None
