"""The report command's console side: refuse a bad candidate, hold the folder, progress, exit codes (the
report itself: cfpc_mj.experiments.report)."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from cfpc_mj.cli.bench import print_error
from cfpc_mj.experiments.case import CaseResult
from cfpc_mj.experiments.report import make_report


def report_main(out: str | Path = "report", jobs: int = 2, quick: bool = False,
                candidates: Sequence[str] = (), resume: bool = False) -> int:
    """The report into `out`, holding the folder while it runs (see `_report_main`): a second
    command into a folder a live one holds exits 2 naming the holder; a dead holder's lock is taken."""
    from cfpc_mj.api import ControllerError
    from cfpc_mj.controllers.registry import resolve
    from cfpc_mj.outputs import OutputError, hold_out_dir

    try:  # a bad candidate is refused before the folder is made or anything runs
        for spec in candidates:
            resolve(spec).build()
    except ControllerError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        lock = hold_out_dir(out)
    except OutputError as exc:
        return print_error(str(exc))
    try:
        return run_report_command(out=out, jobs=jobs, quick=quick, candidates=candidates, resume=resume)
    finally:
        lock.release()


def run_report_command(out: str | Path = "report", jobs: int = 2, quick: bool = False,
                candidates: Sequence[str] = (), resume: bool = False) -> int:
    """CLI body: make the report, print where it is; 0 on success, 1 if any run failed to execute, 2 for
    a bad candidate controller spec (one line on stderr, nothing run), 130 when Ctrl-C or SIGTERM
    stopped it (within about a second: the pool is stopped, interrupted.json lists the runs that
    finished; `--resume` runs only the others)."""
    from cfpc_mj.api import ControllerError
    from cfpc_mj.experiments.pool import interrupt_on_sigterm

    def progress(i: int, n: int, r: CaseResult) -> None:
        print(f"[report] {i}/{n} {r.case.key}: {r.status} ({r.wall_time:.1f} s)", file=sys.stderr, flush=True)

    try:
        with interrupt_on_sigterm():
            path = make_report(out, jobs=jobs, quick=quick, progress=progress, candidates=candidates, resume=resume)
    except ControllerError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"interrupted: no report written; the finished runs are listed in {Path(out) / 'interrupted.json'} "
              "and kept for --resume", file=sys.stderr, flush=True)
        return 130
    text = path.read_text()
    print(f"report written: {path}")
    return 1 if "## Runs that failed to run" in text else 0
