"""The one results store of bench, sweep, robustness and report: append, resume, set aside, a cut record."""

from __future__ import annotations

import pytest

from cfpc_mj.experiments.case import Case, CaseResult
from cfpc_mj.experiments.store import ResultStore


def _result(seed: int) -> CaseResult:
    return CaseResult(Case("plane", "constant", "cfpc", seed), "ok", "", {"rmse": float("nan")}, 1.0)


@pytest.mark.parametrize("fmt", ["jsonl", "pickle"])
def test_resume_keeps_complete_records_and_drops_a_cut_one(tmp_path, fmt):
    store = ResultStore(tmp_path, fmt)
    assert store.open(resume=False) == [] and store.previous is None
    for seed in (0, 1):
        store.append(_result(seed))
    with store.path.open("ab") as f:  # a kill in the middle of the third record
        f.write(b'{"key": "plane/constant/cfpc#seed2", "sta' if fmt == "jsonl" else b"\x80\x04\x95garbage")
    kept = ResultStore(tmp_path, fmt).open(resume=True)
    keys = [r["key"] if fmt == "jsonl" else r.case.key for r in kept]
    assert keys == ["plane/constant/cfpc#seed0", "plane/constant/cfpc#seed1"]
    store.append(_result(3))  # after the rewrite a new record starts cleanly
    assert len(store.read()) == 3
    if fmt == "jsonl":
        assert store.read()[0]["metrics"]["rmse"] is None  # strict JSON: NaN as null


def test_a_fresh_start_sets_the_old_file_aside(tmp_path):
    store = ResultStore(tmp_path)
    store.open(resume=False)
    store.append(_result(0))
    again = ResultStore(tmp_path)
    assert again.open(resume=False) == []
    assert again.previous is not None and again.previous.exists() and again.previous.name.startswith("results.")
    assert not again.path.exists() or again.read() == []


def test_an_unknown_format_is_refused(tmp_path):
    with pytest.raises(ValueError, match="allowed: jsonl, pickle"):
        ResultStore(tmp_path, "csv")  # type: ignore[arg-type]
