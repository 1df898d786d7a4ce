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

