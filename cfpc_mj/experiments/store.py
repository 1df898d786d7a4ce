"""The one results store of every many-case command (bench, sweep, robustness, report).

A store is one file in the command's --out holding one record per finished case, appended the moment the
case finishes (a kill loses at most the record being written, which reading skips). `open(resume)`
starts a command: with resume it keeps the complete records and rewrites the file without a cut one (so
new records start on a line of their own); without it an old file is set aside (renamed
results.<time>.<ext>, never deleted). Two formats, one behaviour:

- `jsonl` (`results.jsonl`): strict JSON lines of `CaseResult.to_record()` (NaN and inf as null);
  records read back as dicts. bench, sweep, robustness.
- `pickle` (`results.pkl`): a stream of the CaseResult objects themselves (results holding arrays: the
  report's grinding profiles); records read back as objects.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any, Literal

from cfpc_mj.outputs import atomic_write_bytes, atomic_write_text, dumps_strict, set_aside

Format = Literal["jsonl", "pickle"]
FILE_NAMES: dict[str, str] = {"jsonl": "results.jsonl", "pickle": "results.pkl"}


def read_records(path: Path) -> list[dict[str, Any]]:
    """The complete JSON lines of a results.jsonl (a line cut by a kill is skipped)."""
    out: list[dict[str, Any]] = []
    if not Path(path).exists():
        return out
    for line in Path(path).read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and "key" in rec:
            out.append(rec)
    return out


def _read_pickles(path: Path) -> list[Any]:
    out: list[Any] = []
    if not path.exists():
        return out
    with path.open("rb") as f:
        while True:
            try:
                out.append(pickle.load(f))
            except Exception:  # noqa: BLE001 - the end, a truncated last record, or one this code cannot read
                break
    return out


class ResultStore:
    """The results file of one command's --out folder (see the module doc). previous: the name the old
    file was set aside under by `open(resume=False)` (None if there was none)."""

    def __init__(self, out: Path, fmt: Format = "jsonl") -> None:
        if fmt not in FILE_NAMES:
            raise ValueError(f"unknown results format {fmt!r}; allowed: {', '.join(FILE_NAMES)}")
        self.fmt = fmt
        self.path = Path(out) / FILE_NAMES[fmt]
        self.previous: Path | None = None

    def read(self) -> list[Any]:
        """Every complete record (dicts for jsonl, CaseResult objects for pickle)."""
        return read_records(self.path) if self.fmt == "jsonl" else _read_pickles(self.path)

    def open(self, resume: bool, keep: list[Any] | None = None) -> list[Any]:
        """Start a command: resume -> the records kept (`keep` if given, else every complete one), written
        back atomically without a record cut by a kill; no resume -> [] with the old file set aside."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if not resume:
            self.previous = set_aside(self.path)
            return []
        recs = self.read() if keep is None else list(keep)
        self.rewrite(recs)
        return recs

    def rewrite(self, records: list[Any]) -> None:
        """Replace the file's content with `records` (atomically)."""
        if self.fmt == "jsonl":
            atomic_write_text(self.path, "".join(dumps_strict(r) + "\n" for r in records))
        else:
            atomic_write_bytes(self.path, b"".join(pickle.dumps(r) for r in records))

    def append(self, result: Any) -> None:
        """Add one finished case's result (a CaseResult) at once, flushed."""
        if self.fmt == "jsonl":
            with self.path.open("a") as f:
                f.write(dumps_strict(result.to_record()) + "\n")  # strict JSON: NaN/inf as null
                f.flush()
        else:
            with self.path.open("ab") as f:
                pickle.dump(result, f)
                f.flush()


__all__ = ["FILE_NAMES", "ResultStore", "read_records"]
