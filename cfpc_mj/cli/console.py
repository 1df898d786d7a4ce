"""The command line's consoles and its one way to refuse: an escaped error line on stderr and an exit code.

Errors go to stderr on one line each (no wrapping) and are escaped: a message holding "[nan, nan]" or a
path with brackets must not be read as rich markup. Exit codes: cfpc_mj.errors (2: bad input)."""

from __future__ import annotations

from typing import NoReturn

import typer
from rich.console import Console
from rich.markup import escape

from cfpc_mj.errors import EXIT_USER_ERROR

console = Console()
err_console = Console(stderr=True, soft_wrap=True)


def fail(msg: str, code: int = EXIT_USER_ERROR) -> NoReturn:
    """Print `error: msg` on stderr (one line, escaped) and exit with `code` (2 unless said)."""
    err_console.print(f"[bold red]error:[/] {escape(msg)}")
    raise typer.Exit(code)


__all__ = ["console", "err_console", "fail"]
