"""CPU time the hypervisor took from this machine (steal, /proc/stat), for tests whose outcome needs the
emulated robot to run in real time.

The RTDE tests run `cfpc-bench emulate` beside the client on the same machine; SCHED_FIFO keeps it on time
as a robot's control box, a computer of its own, would be (tests/test_rtde_emulator.py). A virtual
machine can lose its CPUs to its host altogether. Measured on the 2-core CI machine (2026-12-23): once
its CPUs were near full (two spinning processes, or one beside an emulated run), the host froze the whole
machine, SCHED_FIFO processes too, for ~100 ms a few times in 20 s; each freeze added ~0.2 s of steal
(100 ms on each CPU), against 0-0.02 s in 10-45 s idle. The emulated robot then stops with its client, and
catches up afterwards, which no real control box does; a freeze in the approach stops the arm within
a few ms, and the tool's inertia on the sensor can read as contact. An outcome measured across such a
freeze says nothing about the software: a test that fails across one is skipped, saying how much was
stolen, not passed. Where the machine was not frozen, the same assertion fails as usual.

Two ways in: every `realtime` test, over its whole call, by the two pytest hooks at the end (conftest.py
imports them); and `real_time_section` / `unless_frozen` around the emulated run of a test that is not
`realtime` (tests/test_identify_loop.py), with the steal counted over that run alone.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import pytest

#: Steal over a real-time section (s of CPU time, summed over CPUs) above which the machine counts as
#: frozen by its host: one freeze is ~0.2 s, idle ~0.02 s at most in 45 s.
FROZEN_STEAL_S = 0.05


#: Where the steal is read (a test of these hooks points it at a file of its own)
STAT_FILE_ENV = "CFPC_TEST_PROC_STAT"


def steal_s() -> float:
    """CPU time (s, summed over CPUs) the hypervisor has taken from this machine since boot; 0.0 where
    /proc/stat has no steal column (not Linux, or not virtualised)."""
    try:
        with open(os.environ.get(STAT_FILE_ENV, "/proc/stat")) as f:
            fields = f.readline().split()
    except OSError:
        return 0.0
    return int(fields[8]) / os.sysconf("SC_CLK_TCK") if len(fields) > 8 and fields[0] == "cpu" else 0.0


@dataclass
class Section:
    """The steal over a `real_time_section` (s; set when the section ends)."""

    stolen: float = 0.0


@contextmanager
def real_time_section(rt: Section | None = None) -> Iterator[Section]:
    """`with real_time_section() as rt:` around the part of a test that runs the emulated robot (into `rt`
    if given: an `unless_frozen(rt)` around it then also covers the assertions inside)."""
    rt, s0 = rt or Section(), steal_s()
    try:
        yield rt
    finally:
        rt.stolen = steal_s() - s0


@contextmanager
def unless_frozen(rt: Section) -> Iterator[None]:
    """`with unless_frozen(rt):` around the assertions on what `rt` measured: an AssertionError is
    re-raised, or the test skipped with the steal when the host froze the machine during `rt`."""
    try:
        yield
    except AssertionError as exc:
        if rt.stolen > FROZEN_STEAL_S:
            first = (str(exc).splitlines() or [type(exc).__name__])[0]
            test = os.environ.get("PYTEST_CURRENT_TEST", "").split(" ")[0]  # the skip's location is this file
            pytest.skip(_frozen_reason(test, first, rt.stolen, "the real-time run"))
        raise


def _frozen_reason(test: str, error: str, stolen: float, during: str) -> str:
    """The skip reason of a test that failed across a freeze (stolen: s of CPU time)."""
    return (f"{test} failed ({error[:200]}) across a freeze of this machine by its host: {stolen * 1e3:.0f} ms "
            f"of CPU time stolen during {during} (over {FROZEN_STEAL_S * 1e3:.0f} ms: tests/vm_steal.py)")


_STOLEN = pytest.StashKey[float]()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item: pytest.Item):
    """The steal over each `realtime` test's call, for `pytest_runtest_makereport`."""
    if item.get_closest_marker("realtime") is None:
        yield
        return
    s0 = steal_s()
    yield
    item.stash[_STOLEN] = steal_s() - s0


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    """A `realtime` test whose assertion failed while the host froze this machine (steal over FROZEN_STEAL_S
    during its call) is reported skipped, with the steal and its first error line: its timing says nothing
    then. Without a freeze a failure stays a failure, and so does any other error (a bug, not a late tick)."""
    outcome = yield
    rep = outcome.get_result()
    stolen = item.stash.get(_STOLEN, 0.0)  # 0.0 unless the item is `realtime` (pytest_runtest_call)
    asserted = call.excinfo is not None and call.excinfo.errisinstance(AssertionError)
    if rep.when == "call" and rep.failed and asserted and stolen > FROZEN_STEAL_S:
        first = next((ln for ln in str(rep.longrepr).splitlines() if ln.startswith("E ")), "E failed")[1:].strip()
        rep.outcome = "skipped"
        rep.longrepr = (str(item.path), item.location[1] or 0,
                        "Skipped: " + _frozen_reason(item.nodeid, first, stolen, "the test"))
