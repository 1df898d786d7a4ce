"""Visualisation of runs: Rerun recordings (`rerun_log`, `scene3d`, `rrd_read`) and paper-style PNG
figures (`plots`). Imports are lazy so that plotting does not load rerun, nor logging load matplotlib."""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "RerunRecorder": "rerun_log",
    "log_trace": "rerun_log",
    "open_recording": "rerun_log",
    "view_rrd": "rerun_log",
    "default_blueprint": "rerun_log",
    "plot_runs": "plots",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
