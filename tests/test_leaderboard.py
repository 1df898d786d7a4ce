"""The leaderboard's protocol (issue 22): splits as data, one tuning procedure, a refusal of a controller
tuned on the test split, intervals and ranks that only count what the intervals support, resume, and the
same ranking bit for bit on a rerun."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from cfpc_mj.cli.main import app
from cfpc_mj.experiments.leaderboard import Entrant, default_entrants, interval, rank, run_leaderboard
from cfpc_mj.experiments.splits import SplitsError, load_splits
from cfpc_mj.resources import repo_root

TINY = {
    "tuning": {"scenarios": ["plane"], "seeds": [100], "profile": "constant", "duration": 5.0},
    "test": {"profile": "constant", "seeds": [0],
             "worlds": {"idealised": [{"name": "plane-moved", "scenario": "plane",
                                       "set": {"surface.k_e": 8000.0, "surface.offset": -0.006}}],
                        "ur5e": ["plane-ur5e"]}},
}


def _splits(tmp_path: Path, data: dict, name: str = "splits.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def test_the_committed_protocol_covers_every_surface_kind_in_both_worlds():
    from cfpc_mj.scene.scenario import load_scenario

    split = load_splits()
    assert set(split.worlds) == {"idealised", "ur5e"}
    kinds = {w: {load_scenario(e.scenario).surface.kind for e in es} for w, es in split.worlds.items()}
    assert {"plane", "slope", "curved", "stepped"} <= kinds["idealised"] and kinds["ur5e"] == kinds["idealised"]
    assert len(kinds["idealised"]) >= 6  # the primitives, the free-form surface, a heightfield and a mesh
    assert not set(split.tuning_scenarios) & split.test_names()  # nothing tested on what it was tuned on
    assert not set(split.tuning_seeds) & set(split.test_seeds)


@pytest.mark.parametrize("change, message", [
    (lambda d: d["tuning"].update(scenarios=["plane-ur5e"]), "in both the tuning and the test split"),
    (lambda d: d["test"].update(seeds=[-1]), "seeds must be a non-empty list of integers >= 0"),
    (lambda d: d["test"]["worlds"].update(ur5e=[]), "test.worlds.ur5e must be a non-empty list"),
    (lambda d: d["test"]["worlds"]["ur5e"].append({"scenario": "slope"}), "a test entry is a scenario name"),
])
def test_a_bad_splits_file_names_the_field(tmp_path, change, message):
    data = json.loads(json.dumps(TINY))
    change(data)
    with pytest.raises(SplitsError, match=message):
        load_splits(_splits(tmp_path, data))


def test_interval_is_a_deterministic_bootstrap():
    a = interval([0.1, 0.4, 0.2, 0.9, 0.3])
    assert a["mean"] == pytest.approx(0.38) and a["lo"] < a["mean"] < a["hi"]
    assert interval([0.1, 0.4, 0.2, 0.9, 0.3]) == a  # fixed seed: the same numbers on a rerun
    assert interval([1.0, 1.0]) == {"mean": 1.0, "lo": 1.0, "hi": 1.0}
    assert interval([float("nan"), None]) == {"mean": None, "lo": None, "hi": None}


def test_rank_counts_only_differences_the_paired_data_support():
    """Ranks from paired differences over the same cells: fewer failures first, then less overshoot; a
    difference the bootstrap interval does not exclude from 0 is a tie."""
    import numpy as np

    n = 12
    samples = {
        "a": {"failed": np.zeros(n), "overshoot_pct": np.full(n, 0.5)},
        "b": {"failed": np.zeros(n), "overshoot_pct": np.r_[np.full(6, 0.4), np.full(6, 0.6)]},  # ties a
        "c": {"failed": np.zeros(n), "overshoot_pct": np.full(n, 3.0)},   # clearly more overshoot than a, b
        "d": {"failed": np.r_[np.ones(9), np.zeros(3)], "overshoot_pct": np.full(n, 0.0)},  # least overshoot,
    }                                                                      # clearly more failures
    rows = [{"controller": k} for k in samples]
    rank(rows, samples)
    assert [r["rank"] for r in rows] == [1, 1, 3, 4]
    assert sorted(rows[3]["beaten_by"]) == ["a", "b", "c"] and rows[0]["beaten_by"] == []
    # one failure more in 12 runs is not a difference the data support: no rank between them for it
    one = {"x": {"failed": np.zeros(n), "overshoot_pct": np.ones(n)},
           "y": {"failed": np.r_[1.0, np.zeros(n - 1)], "overshoot_pct": np.ones(n)}}
    rows = [{"controller": "x"}, {"controller": "y"}]
    rank(rows, one)
    assert [r["rank"] for r in rows] == [1, 1]


@pytest.fixture(scope="module")
def tiny_board(tmp_path_factory):
    """cfpc and force-pi on one test scenario per world, seed 0; cfpc-robust (tuned on UR5e-world parts)
    refused. Built twice: once fresh, once resumed from the first's results."""
    d = tmp_path_factory.mktemp("board")
    split = load_splits(_splits(d, TINY))
    ents = lambda: [Entrant("cfpc", record={"scenarios": ["plane"]}), Entrant("force-pi"),  # noqa: E731
                    Entrant("cfpc-robust", record={"scenarios": ["plane-ur5e"]})]
    first = run_leaderboard(ents(), split, d / "a", jobs=2, page=False)
    (d / "b").mkdir()
    (d / "b" / "results.jsonl").write_bytes((d / "a" / "results.jsonl").read_bytes())
    again = run_leaderboard(ents(), split, d / "b", jobs=2, resume=True, page=False)
    return first, again, d


def test_the_leaderboard_refuses_a_controller_tuned_on_the_test_split(tiny_board):
    first, _, d = tiny_board
    assert "cfpc-robust" in first["refused"] and "plane-ur5e" in first["refused"]["cfpc-robust"]
    for w in first["worlds"].values():
        assert [r["controller"] for r in w["rows"]] and "cfpc-robust" not in {r["controller"] for r in w["rows"]}
        assert all(c["controller"] != "cfpc-robust" for c in w["cells"])
    assert "Not ranked: cfpc-robust" in (d / "a" / "leaderboard.md").read_text()


def test_every_run_is_judged_and_resume_gives_the_same_ranking_bit_for_bit(tiny_board):
    first, again, _ = tiny_board
    assert first["n_runs"] == 4 and again["n_resumed"] == 4  # 2 controllers x 2 worlds x 1 seed, none rerun
    assert json.dumps(first["worlds"], sort_keys=True) == json.dumps(again["worlds"], sort_keys=True)
    for w in first["worlds"].values():
        for c in w["cells"]:
            assert c["status"] in ("ok", "degraded", "unstable", "no-contact", "protective-stop", "failed")
            assert c["failed"] == (c["status"] != "ok" or c["cause"] != "")


def test_tune_searches_the_tuning_split_only_and_the_record_travels(tmp_path):
    split_file = _splits(tmp_path, TINY)
    out = tmp_path / "tuned"
    r = CliRunner().invoke(app, ["tune", "force-pi", "--budget", "2", "--splits", str(split_file),
                                 "--range", "kp=4e-4:1.6e-3", "--range", "ki=1e-4:4e-4", "--out", str(out)])
    assert r.exit_code == 0, r.output
    rec = json.loads((out / "tuning.json").read_text())
    assert rec["scenarios"] == ["plane"] and rec["seeds"] == [100] and rec["budget"] == 2
    assert len(rec["candidates"]) == 2 and rec["candidates"][0]["params"] == {"kp": 8e-4, "ki": 2e-4}
    assert all(4e-4 <= c["params"]["kp"] <= 1.6e-3 for c in rec["candidates"])
    assert yaml.safe_load((out / "params.yaml").read_text()) == rec["best"]["params"]
    # a record that saw a test scenario is refused by the leaderboard, with the reason on the console
    rec["scenarios"] = ["plane", "plane-ur5e"]
    (out / "tuning.json").write_text(json.dumps(rec))
    r = CliRunner().invoke(app, ["leaderboard", "--only", "-c", "force-pi", "--tuned", str(out),
                                 "--splits", str(split_file), "--out", str(tmp_path / "lb")])
    assert r.exit_code == 2 and "is refused: tuned on the test split" in r.output, r.output
    assert not (tmp_path / "lb" / "results.jsonl").exists()  # refused before anything ran


def test_the_built_in_entrants_carry_their_tuning_records():
    ents = {e.spec: e for e in default_entrants()}
    for name in ("cfpc", "hfpc", "force-pi", "parallel", "impedance-ref", "adaptive-impedance", "admittance-est",
                 "ur-force-mode", "ur-force-mode-tuned", "cfpc-robust"):
        assert name in ents and isinstance(ents[name].record["scenarios"], list), name
    assert "stepped-ur5e" in ents["cfpc-robust"].record["scenarios"]  # it was tuned on UR5e-world parts
    assert any(s.endswith("examples/admittance.py:Admittance") for s in ents)
    assert (repo_root() / "benchmarks" / "splits.yaml").is_file()


def test_a_strangers_controller_is_tuned_then_placed_as_a_candidate(tmp_path):
    """`leaderboard --controller FILE.py:Name --tune N`: the one tuning procedure on the tuning split, then the
    test split, the candidate marked in the data and the tables (the example controller of the checkout)."""
    spec = str(repo_root() / "examples" / "admittance.py") + ":Admittance"
    out = tmp_path / "lb"
    r = CliRunner().invoke(app, ["leaderboard", "--only", "-c", spec, "--tune", "2", "--splits",
                                 str(_splits(tmp_path, TINY)), "--out", str(out)])
    assert r.exit_code == 0, r.output
    data = json.loads((out / "leaderboard.json").read_text())
    info = data["controllers"]["Admittance"]
    assert info["candidate"] and info["tuning"]["scenarios"] == ["plane"] and len(info["tuning"]["candidates"]) == 2
    assert info["params"][next(iter(info["tuning"]["best"]["params"]))] == \
        next(iter(info["tuning"]["best"]["params"].values()))  # it ran with the tuned parameters
    assert (out / "tune-Admittance" / "tuning.json").is_file() and (out / "index.html").is_file()
    assert all(row["controller"] == "Admittance" for w in data["worlds"].values() for row in w["rows"])
