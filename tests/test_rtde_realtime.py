"""`--rt-priority`: SCHED_FIFO for the RTDE client's loop and the emulator (cfpc_mj.rtde.realtime)."""

from __future__ import annotations

import os
import threading

import pytest
from typer.testing import CliRunner

from cfpc_mj.cli.main import app
from cfpc_mj.emulator.server import main as emulator_main
from cfpc_mj.rtde.realtime import FifoScheduling, check_priority

runner = CliRunner()
linux_only = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="SCHED_FIFO is Linux's")


@pytest.mark.parametrize("bad", [0, 100, -1, 1.5, True, "80"])
def test_a_priority_outside_1_to_99_is_refused_naming_the_option(bad):
    with pytest.raises(ValueError, match=r"--rt-priority must be an integer from 1 to 99"):
        check_priority(bad)


@linux_only
def test_fifo_holds_the_thread_and_the_threads_it_starts_then_restores():
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    fifo = FifoScheduling(7)
    note = fifo.enter()
    try:
        if not fifo.granted:  # no privilege: the refusal is said, and nothing changed
            assert "refused" in note and (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
            pytest.skip(f"SCHED_FIFO not permitted here: {note}")
        assert note == "real-time scheduling: SCHED_FIFO priority 7"
        assert fifo.granted_priority == 7
        assert os.sched_getscheduler(0) == os.SCHED_FIFO and os.sched_getparam(0).sched_priority == 7
        seen: list[tuple[int, int]] = []  # a thread started meanwhile (as ur_rtde's receive thread is)
        t = threading.Thread(target=lambda: seen.append((os.sched_getscheduler(0),
                                                          os.sched_getparam(0).sched_priority)))
        t.start()
        t.join()
        assert seen == [(os.SCHED_FIFO, 7)]
    finally:
        fifo.restore()
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    assert fifo.granted_priority == 7  # what the thread ran at, still said after restore
    fifo.restore()  # twice is harmless


def test_the_cli_refuses_a_bad_priority_and_one_without_the_robot():
    # checked before the output folder is locked or a robot is looked for (nothing listens on 192.0.2.1)
    res = runner.invoke(app, ["run", "plane", "--rt-priority", "0", "--backend", "rtde", "--host", "192.0.2.1",
                              "--dry-run"])
    assert res.exit_code == 2 and "--rt-priority must be an integer from 1 to 99" in res.output
    res = runner.invoke(app, ["run", "plane", "--rt-priority", "50", "--duration", "0.1"])
    assert res.exit_code == 2 and "--rt-priority applies to --backend rtde only" in res.output
    res = runner.invoke(app, ["identify", "--out", "unused", "--rt-priority", "50"])
    assert res.exit_code == 2 and "--rt-priority applies to --backend rtde only" in res.output
    res = runner.invoke(app, ["emulate", "--rt-priority", "100", "--lifetime", "1"])
    assert res.exit_code == 2 and "--rt-priority must be an integer from 1 to 99" in res.output


def test_the_emulator_refuses_a_bad_priority_before_it_listens(capsys):
    assert emulator_main(["--rt-priority", "0", "--lifetime", "1"]) == 2
    assert "ERROR --rt-priority must be an integer from 1 to 99" in capsys.readouterr().out


def test_a_refused_priority_is_said_on_the_console_and_nothing_changes(monkeypatch, capsys):
    from types import SimpleNamespace

    from cfpc_mj.cli.rtde import warn_if_time_shared

    def refuse(*_args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)  # as for a user without CAP_SYS_NICE
    fifo = FifoScheduling(50)
    note = fifo.enter()
    assert not fifo.granted and note.startswith("real-time priority 50 refused") and "normal scheduling" in note
    assert fifo.granted_priority is None
    fifo.restore()  # nothing to restore
    # the backend records it (its rt_priority None, its scheduling line); the CLI warns
    backend = SimpleNamespace(rt_priority=None, scheduling=note)
    warn_if_time_shared(backend, 50)
    assert f"warning: {note}" in " ".join(capsys.readouterr().err.split())
    warn_if_time_shared(backend, None)  # not asked for: nothing said
    assert capsys.readouterr().err == ""
