"""Real-time scheduling (Linux SCHED_FIFO) for the threads that keep a robot's clock.

A servoJ stream at 500 Hz has 2 ms a tick. Under the default time-sharing scheduler a process beside a busy
one waits for a CPU for a few ms now and then; its targets then reach the arm late or in bursts, which adds
delay to the loop (seen here: the fast world's emulated overshoot 65-78 % against 58-59 % on an idle machine,
with two processes spinning beside the run). ur_rtde's real-time guide and UR's own ROS driver run the control
thread under SCHED_FIFO for that reason; `--rt-priority` does the same here, for the client
(`run --backend rtde`, `identify --backend rtde`) and for `emulate` (whose physics stands in for the control
box, a computer of its own on a real robot).

SCHED_FIFO needs CAP_SYS_NICE (root) or an rtprio limit (`ulimit -r`, /etc/security/limits.conf). Refused, the
run goes on at normal priority and says so. The kernel's real-time throttling (95 % of each second by default)
keeps a runaway real-time thread from locking the machine.
"""

from __future__ import annotations

import contextlib
import os
import threading

#: SCHED_FIFO's priority range on Linux
MIN_PRIORITY, MAX_PRIORITY = 1, 99


def check_priority(priority: int, option: str = "--rt-priority") -> None:
    """ValueError naming `option` unless `priority` is an integer in 1..99."""
    if isinstance(priority, bool) or not isinstance(priority, int) or not MIN_PRIORITY <= priority <= MAX_PRIORITY:
        raise ValueError(f"{option} must be an integer from {MIN_PRIORITY} to {MAX_PRIORITY} (SCHED_FIFO "
                         f"priority), got {priority!r}")


class FifoScheduling:
    """SCHED_FIFO at `priority` for the thread that calls `enter` and every thread it starts while it holds it
    (threads inherit their creator's policy: ur_rtde's receive thread, the emulator's physics and stream
    threads), until `restore` puts that thread back on its old policy."""

    def __init__(self, priority: int) -> None:
        check_priority(priority)
        self.priority = priority
        self.granted = False
        self._tid: int | None = None
        self._old: tuple[int, int] | None = None

    def enter(self) -> str:
        """Switch the calling thread to SCHED_FIFO; returns what happened, one line (for a log or the trace)."""
        if not hasattr(os, "sched_setscheduler"):
            return f"real-time priority {self.priority} asked for: not available on this platform, normal scheduling"
        old = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
        except PermissionError:
            return (f"real-time priority {self.priority} refused (SCHED_FIFO needs root, CAP_SYS_NICE or an rtprio "
                    "limit: `ulimit -r`, /etc/security/limits.conf): normal scheduling")
        self._tid, self._old, self.granted = threading.get_native_id(), old, True
        return f"real-time scheduling: SCHED_FIFO priority {self.priority}"

    @property
    def granted_priority(self) -> int | None:
        """The SCHED_FIFO priority `enter` was granted (still after `restore`: what the thread ran at); None when
        refused or not entered."""
        return self.priority if self.granted else None

    def restore(self) -> None:
        """The entering thread back on its old policy (from any thread; safe to call twice)."""
        if self._tid is None or self._old is None:
            return
        tid, (policy, prio) = self._tid, self._old
        self._tid = None
        with contextlib.suppress(OSError):  # the thread may have ended
            os.sched_setscheduler(tid, policy, os.sched_param(prio))
