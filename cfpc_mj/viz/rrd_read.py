"""Read a saved .rrd back into numpy (tests, quick checks, `cfpc-bench view` without a display).

rerun-sdk 0.41 has no `rerun.dataframe` module any more (its DataFusion reader needs the optional
`datafusion` package), so this reads the file's chunks with `rerun.chunk.RrdReader` and pyarrow only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import rerun as rr


def _chunks(path: str | Path) -> list[rr.chunk.Chunk]:
    return rr.chunk.RrdReader(path).stream().to_chunks()


def entity_rows(path: str | Path, timeline: str = "tick") -> dict[str, int]:
    """Number of distinct `timeline` values per entity (entity paths without the leading '/')."""
    seen: dict[str, set[int]] = {}
    for c in _chunks(path):
        if c.is_static or timeline not in c.timeline_names:
            continue
        t = c.to_record_batch().column(timeline).to_numpy(zero_copy_only=False)
        seen.setdefault(c.entity_path.lstrip("/"), set()).update(np.asarray(t, dtype=np.int64).tolist())
    return {k: len(v) for k, v in seen.items()}


def static_entities(path: str | Path) -> dict[str, list[str]]:
    """Static entities and their column names (e.g. 'meta': ['TextDocument:text'])."""
    out: dict[str, list[str]] = {}
    for c in _chunks(path):
        if c.is_static:
            names = [n for n in c.to_record_batch().schema.names if not n.startswith("rerun.controls")]
            out.setdefault(c.entity_path.lstrip("/"), []).extend(names)
    return out


def read_column(path: str | Path, entity: str, component: str = "Scalars:scalars",
                timeline: str = "tick") -> tuple[np.ndarray, list[np.ndarray]]:
    """(timeline values sorted, per-row value arrays) of one entity's component, from the temporal chunks."""
    ts: list[np.ndarray] = []
    vals: list[np.ndarray] = []
    for c in _chunks(path):
        if c.is_static or c.entity_path.lstrip("/") != entity.lstrip("/") or timeline not in c.timeline_names:
            continue
        rb = c.to_record_batch()
        if component not in rb.schema.names:
            continue
        ts.append(np.asarray(rb.column(timeline).to_numpy(zero_copy_only=False), dtype=np.int64))
        col = rb.column(component)
        vals.extend(_row_values(col))
    if not ts:
        return np.array([], dtype=np.int64), []
    t = np.concatenate(ts)
    order = np.argsort(t, kind="stable")
    return t[order], [vals[i] for i in order]


def _row_values(col: pa.Array) -> list[np.ndarray]:
    """Each row of a list-typed Arrow column as a flat float array (empty for an empty batch)."""
    out = []
    for row in col.to_pylist():
        out.append(np.asarray(row if row is not None else [], dtype=float).reshape(-1))
    return out
