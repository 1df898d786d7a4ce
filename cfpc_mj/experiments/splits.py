"""The leaderboard's protocol as data: the tuning split and the test split (benchmarks/splits.yaml).

A test entry is a scenario (a built-in name or a YAML path), or a variant {name, scenario, set} with dotted
overrides of the scenario's fields. Worlds group the test entries (e.g. `idealised`, `ur5e`); the
leaderboard writes one table per world.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from cfpc_mj.errors import CfpcError
from cfpc_mj.resources import repo_root

#: The committed protocol of the checkout.
DEFAULT_SPLITS = "benchmarks/splits.yaml"


class SplitsError(CfpcError, ValueError):
    """The splits file cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class TestEntry:
    """One test scenario. name: its name in the tables; scenario: the scenario it runs; overrides:
    (dotted path, value) pairs applied to the scenario."""

    name: str
    scenario: str
    overrides: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class Split:
    """The tuning split (scenarios, seeds, profile, duration in s or None) and the test split (worlds ->
    entries, seeds, profile)."""

    tuning_scenarios: tuple[str, ...]
    tuning_seeds: tuple[int, ...]
    tuning_profile: str
    tuning_duration: float | None
    worlds: dict[str, tuple[TestEntry, ...]] = field(default_factory=dict)
    test_seeds: tuple[int, ...] = (0, 1, 2)
    test_profile: str = "constant"
    path: str = ""

    def test_names(self) -> set[str]:
        """Every name a test entry can be known by: its table name and the scenario it runs, unless it
        runs it with overrides (a variant is another part, not the scenario tuned on)."""
        out: set[str] = set()
        for entries in self.worlds.values():
            for e in entries:
                out.add(e.name)
                if not e.overrides:
                    out.add(Path(e.scenario).stem if e.scenario.endswith((".yaml", ".yml")) else e.scenario)
        return out

    def to_json(self) -> dict[str, Any]:
        return {"tuning_split": {"scenarios": list(self.tuning_scenarios), "seeds": list(self.tuning_seeds),
                                 "profile": self.tuning_profile, "duration": self.tuning_duration},
                "test_split": {"scenarios": {w: [e.name for e in es] for w, es in self.worlds.items()},
                               "variants": {e.name: {"scenario": e.scenario, "set": dict(e.overrides)}
                                            for es in self.worlds.values() for e in es if e.overrides},
                               "seeds": list(self.test_seeds), "profile": self.test_profile},
                "file": _shown(self.path)}


def _shown(path: str) -> str:
    """A splits file's path as recorded: relative to the checkout when inside it (no machine's folders)."""
    p = Path(path).resolve()
    return p.relative_to(repo_root()).as_posix() if p.is_relative_to(repo_root()) else str(path)


def default_splits_path() -> Path:
    return repo_root() / DEFAULT_SPLITS


def _seeds(raw: Any, where: str) -> tuple[int, ...]:
    if not isinstance(raw, list) or not raw or not all(isinstance(s, int) and s >= 0 for s in raw):
        raise SplitsError(f"{where}: seeds must be a non-empty list of integers >= 0, got {raw!r}")
    return tuple(raw)


def _entry(raw: Any, where: str) -> TestEntry:
    if isinstance(raw, str) and raw:
        return TestEntry(Path(raw).stem if raw.endswith((".yaml", ".yml")) else raw, raw)
    if isinstance(raw, dict) and isinstance(raw.get("name"), str) and isinstance(raw.get("scenario"), str):
        sets = raw.get("set") or {}
        if not isinstance(sets, dict):
            raise SplitsError(f"{where}: 'set' must be a mapping of dotted.field: value")
        return TestEntry(raw["name"], raw["scenario"], tuple(sorted(sets.items())))
    raise SplitsError(f"{where}: a test entry is a scenario name or {{name, scenario, set}}, got {raw!r}")


def load_splits(path: str | Path | None = None) -> Split:
    """The protocol from a splits YAML (default: the checkout's benchmarks/splits.yaml). Raises
    SplitsError naming the file and the field for anything malformed, and when a test entry's name is
    also a tuning scenario (nothing may be tested on what it was tuned on)."""
    p = Path(path) if path is not None else default_splits_path()
    if not p.is_file():
        raise SplitsError(f"splits file not found: {p} (give one with --splits)")
    try:
        raw = yaml.safe_load(p.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise SplitsError(f"{p} is not valid YAML: {' '.join(str(exc).split())}") from None
    if not isinstance(raw, dict) or not isinstance(raw.get("tuning"), dict) or not isinstance(raw.get("test"), dict):
        raise SplitsError(f"{p}: the top level needs the mappings 'tuning' and 'test'")
    tu, te = raw["tuning"], raw["test"]
    scen = tu.get("scenarios")
    if not isinstance(scen, list) or not scen or not all(isinstance(s, str) and s for s in scen):
        raise SplitsError(f"{p}: tuning.scenarios must be a non-empty list of scenario names")
    worlds_raw = te.get("worlds")
    if not isinstance(worlds_raw, dict) or not worlds_raw:
        raise SplitsError(f"{p}: test.worlds must map a world name to a list of scenarios")
    worlds: dict[str, tuple[TestEntry, ...]] = {}
    for w, entries in worlds_raw.items():
        if not isinstance(entries, list) or not entries:
            raise SplitsError(f"{p}: test.worlds.{w} must be a non-empty list")
        worlds[str(w)] = tuple(_entry(e, f"{p}: test.worlds.{w}[{i}]") for i, e in enumerate(entries))
    dur = tu.get("duration")
    if dur is not None and not (isinstance(dur, (int, float)) and dur > 0):
        raise SplitsError(f"{p}: tuning.duration must be a number of seconds > 0, got {dur!r}")
    split = Split(tuple(scen), _seeds(tu.get("seeds"), f"{p}: tuning"), str(tu.get("profile", "constant")),
                  None if dur is None else float(dur), worlds, _seeds(te.get("seeds"), f"{p}: test"),
                  str(te.get("profile", "constant")), str(p))
    names = [e.name for es in worlds.values() for e in es]
    if len(set(names)) != len(names):
        raise SplitsError(f"{p}: a test entry name appears twice: {sorted({n for n in names if names.count(n) > 1})}")
    both = set(split.tuning_scenarios) & split.test_names()
    if both:
        raise SplitsError(f"{p}: {', '.join(sorted(both))} is in both the tuning and the test split")
    return split


__all__ = ["DEFAULT_SPLITS", "Split", "SplitsError", "TestEntry", "default_splits_path", "load_splits"]
