"""Shared test set-up: headless MuJoCo, and `--busy N` to run the tests beside N busy processes.

`pytest --busy 2 -m realtime` runs the timing-sensitive tests while two other processes spin on the
CPU at normal priority (issue 13: on a loaded 2-core machine the suite must still pass).
`--busy-after PID` starts them only once process PID has ended: .ci/run runs the timing-sensitive tests
beside the benchmark matrix (`bench --jobs 2`: two worker processes at full load) and has the spinners
take over if the matrix finishes first, so the whole pass runs on a busy machine.
"""

import os
import secrets
import subprocess
import sys
import threading

import pytest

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
    parser.addoption("--busy-after", type=int, default=0, metavar="PID",
                     help="with --busy N: start the N busy processes only once process PID has ended (the "
                          "load until then is that process's)")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: it exists
        return True
    try:  # our own child that has exited but not been reaped (a zombie) is gone too
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True


@pytest.fixture(scope="session", autouse=True)
def busy_machine(request: pytest.FixtureRequest):
    """N processes spinning at normal priority for the whole session (`--busy N`), or from when process
    `--busy-after PID` ends; yields the list of their PIDs (filled when they start)."""
    n = request.config.getoption("--busy")
    after = request.config.getoption("--busy-after")
    procs: list[subprocess.Popen] = []
    done = threading.Event()

    def start() -> None:
        while after and _alive(after) and not done.wait(0.5):
            pass
        if not done.is_set():
            procs.extend(subprocess.Popen([sys.executable, "-c", _BUSY_SRC, str(os.getpid())]) for _ in range(n))

    starter = threading.Thread(target=start, daemon=True)
    if n:
        starter.start()
    try:
        yield procs
    finally:
        done.set()
        if n:
            starter.join(timeout=10)
        for p in procs:
            p.kill()
            p.wait(timeout=10)


def pytest_report_header(config: pytest.Config) -> str | None:
    n = config.getoption("--busy")
    after = config.getoption("--busy-after")
    if not n:
        return None
    return f"busy: {n} processes spinning beside the tests" + (f" once process {after} has ended" if after else "")
