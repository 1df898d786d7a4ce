"""tests/vm_steal.py: a failure across a freeze of the machine is a skip, any other failure stays one."""

from __future__ import annotations

import pytest
from vm_steal import FROZEN_STEAL_S, Section, real_time_section, steal_s, unless_frozen


def test_steal_is_read_and_never_goes_back():
    a = steal_s()
    with real_time_section() as rt:
        sum(range(10**5))
    assert a >= 0.0 and rt.stolen >= 0.0 and steal_s() >= a


def test_a_failure_without_a_freeze_is_raised():
    with pytest.raises(AssertionError, match="the run failed"), unless_frozen(Section(stolen=FROZEN_STEAL_S)):
        raise AssertionError("the run failed")


def test_a_failure_across_a_freeze_is_skipped_with_the_steal():
    with pytest.raises(pytest.skip.Exception, match=r"failed \(the run failed\) .* 200 ms of CPU time stolen"):
        with unless_frozen(Section(stolen=0.2)):
            raise AssertionError("the run failed\nmore detail")


HOOKED = '''
import sys
sys.path.insert(0, {tests!r})
from vm_steal import pytest_runtest_call, pytest_runtest_makereport  # noqa: F401
'''
STAT = "cpu  1 2 3 4 5 6 7 {steal} 0 0\n"
TESTS = '''
import os
import pytest

def _steal(jiffies):
    with open(os.environ["CFPC_TEST_PROC_STAT"], "w") as f:
        f.write({stat!r}.format(steal=jiffies))

@pytest.mark.realtime
def test_frozen_fails():
    _steal(100)  # 1 s of CPU time taken during the call
    assert 1 == 2, "late by 272 ms"

@pytest.mark.realtime
def test_unfrozen_fails():
    assert 1 == 2, "late by 272 ms"

def test_frozen_not_realtime_fails():
    _steal(200)
    assert 1 == 2

@pytest.mark.realtime
def test_frozen_passes():
    _steal(300)

@pytest.mark.realtime
def test_frozen_raises():
    _steal(400)
    raise KeyError("a bug, not a late tick")
'''


def test_the_hooks_skip_only_a_realtime_assertion_failure_across_a_freeze(pytester, monkeypatch):
    from pathlib import Path

    stat = pytester.path / "stat"
    stat.write_text(STAT.format(steal=0))
    monkeypatch.setenv("CFPC_TEST_PROC_STAT", str(stat))
    pytester.makeconftest(HOOKED.format(tests=str(Path(__file__).parent)))
    pytester.makeini("[pytest]\nmarkers =\n    realtime: timing-sensitive\n")
    pytester.makepyfile(test_inner=TESTS.format(stat=STAT))
    res = pytester.runpytest("-p", "no:cacheprovider", "-rsf")
    res.assert_outcomes(passed=1, failed=3, skipped=1)
    res.stdout.fnmatch_lines(["*test_frozen_fails failed (AssertionError: late by 272 ms) across a freeze*"
                              "1000 ms of CPU time*"])
    res.stdout.fnmatch_lines(["FAILED*test_unfrozen_fails*", "FAILED*test_frozen_not_realtime_fails*",
                              "FAILED*test_frozen_raises*"], consecutive=False)
