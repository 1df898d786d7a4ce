"""Loop speed and controller-API cost of this checkout against an earlier revision, side by side in one run.

    python benchmarks/bench_speed_vs.py [--against a5cd7b2] [--new HEAD] [--rounds 7] [--controllers cfpc hfpc]

Issue 21 asks that adding UR's force mode to the controller API (first landed in b9ff1c2; its parent
a5cd7b2 is the default `--against`) does not make the loop or the API's cost per tick worse by more than
5 % for pose controllers. This script measures that: it exports the package and data of both revisions
(`--against`, `--new`: committed trees, so edits in the checkout during the run change neither side) with
`git archive` into a temporary folder and runs the same measuring script, `bench_speed.py` of this
checkout (it has not changed since a5cd7b2; the script refuses a revision where it differs, since the two
sides would then not be measured alike), with each tree first on PYTHONPATH (each subprocess prints where
`cfpc_mj` came from, and the run stops when it is not the tree meant). Every side first runs once
unrecorded (numba compiles its kernels into each tree's cache), then the rounds alternate the order
(old-new, new-old, ...), so a machine that slows down over the run weighs on both sides alike. Figures
per round and side, for each control rate (125 and 500 Hz):
- tick_us: the whole control tick (us), physics included, from bench_speed's stage timers;
- control_us: the tick less the physics (us): what the controller side costs;
- tick_over_mj_step: tick_us / (n_sub x bare `mj_step` from the loop's in-contact state, timed in the same
  run): the whole tick, our code around MuJoCo included, in units of MuJoCo's own step, which is the same
  code on both sides and slows with the machine;
- control_over_physics: control_us / the physics stage's us (SimBackend.step: MuJoCo plus the friction model
  and the backend's own Python; shown, not judged, since a slower backend step would lower it);
- api_us: the controller API's own work per tick (us; building the Observation and the Command, the
  loop's checks of it, writing its channels; bench_speed.api_cost_us, 20000 repetitions);
- rtf: real-time factor of the timed loop; runner_rtf: of `runner.run` on the same case.
Reported: the median and the minimum over the rounds for each side, and the ratios new / old. Judged
against the 5 % budget: the median of tick_over_mj_step (the loop) and of api_us (the API), a ratio
over 1.05 is a regression. Absolute times are shown, not judged: on a shared 2-core machine whole runs
come out up to 1.7x slower, physics as much as control, on either side (a first 9-round run here had
the new side's cfpc at 125 Hz 1.6x slower in 6 of 9 rounds, its control / physics at 0.71-0.75 in all 9).
Writes benchmarks/speed_vs.json (every round's figures too) and prints a table. Times: us per control
tick; ratios: new / old.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = Path(__file__).with_name("bench_speed.py")
#: the figures compared, per control rate; the ones a regression is judged on
FIGURES = ("tick_us", "tick_over_mj_step", "control_us", "control_over_physics", "api_us", "rtf", "runner_rtf")
JUDGED = ("tick_over_mj_step", "api_us")
BUDGET = 1.05


def git(*args: str) -> bytes:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True).stdout


def export_tree(rev: str, dest: Path) -> None:
    """The package and its data (cfpc_mj/, assets/, scenarios/) of revision rev, unpacked into dest."""
    blob = git("archive", "--format=tar", rev, "cfpc_mj", "assets", "scenarios")
    with tarfile.open(fileobj=BytesIO(blob)) as tar:
        tar.extractall(dest, filter="data")


def measure(tree: Path, controller: str, scenario: str, out: Path) -> dict[str, dict[str, float]]:
    """Run bench_speed.py with tree first on PYTHONPATH; its figures per control rate ("125", "500")."""
    env = {**os.environ, "PYTHONPATH": str(tree), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    where = subprocess.run([sys.executable, "-c", "import cfpc_mj; print(cfpc_mj.__file__)"], env=env, cwd=tree,
                           check=True, capture_output=True, text=True).stdout.strip()
    if not Path(where).resolve().is_relative_to(tree.resolve()):
        sys.exit(f"cfpc_mj came from {where}, not from {tree}: the comparison would not be of that tree")
    subprocess.run([sys.executable, str(SCRIPT), "--scenario", scenario, "--controller", controller,
                    "--out", str(out)], env=env, check=True, capture_output=True, text=True, cwd=tree)
    doc = json.loads(out.read_text())
    figs = {}
    for r in doc["results"]:
        if r["status"] != "ok" or r["runner_status"] not in ("ok", "degraded"):
            sys.exit(f"{tree}: {controller} at {r['control_rate']:g} Hz ran {r['status']}/{r['runner_status']}")
        tick = sum(r["us_per_tick"].values())
        figs[f"{r['control_rate']:g}"] = {"tick_us": tick, "control_us": r["control_us"],
                                          "tick_over_mj_step": tick / (r["n_sub"] * r["contact_mj_step_us"]),
                                          "control_over_physics": r["control_over_physics"],
                                          "api_us": r["api_us"]["total"], "rtf": r["rtf"],
                                          "runner_rtf": r["runner_rtf"]}
    return figs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", default="a5cd7b2", help="the earlier revision (git rev)")
    ap.add_argument("--new", default="HEAD", help="the revision measured against it (git rev)")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--controllers", nargs="+", default=["cfpc", "hfpc"], help="pose controllers")
    ap.add_argument("--scenario", default="plane")
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("speed_vs.json"))
    args = ap.parse_args()
    old_rev = git("rev-parse", args.against).decode().strip()
    new_rev = git("rev-parse", args.new).decode().strip()
    for rev in (old_rev, new_rev):
        if git("diff", rev, "--", str(SCRIPT.relative_to(ROOT))):
            sys.exit(f"{SCRIPT.name} differs from {rev[:7]}'s: the two sides would not be measured alike")

    rounds: dict[str, dict[str, list]] = {c: {"old": [], "new": []} for c in args.controllers}
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"old": Path(tmp) / "old", "new": Path(tmp) / "new"}
        export_tree(old_rev, trees["old"])
        export_tree(new_rev, trees["new"])
        out = Path(tmp) / "speed.json"
        t0 = time.perf_counter()
        for tree in trees.values():  # warm-up: numba's kernels compiled and cached in each tree
            measure(tree, args.controllers[0], args.scenario, out)
        for i in range(args.rounds):
            order = ("old", "new") if i % 2 == 0 else ("new", "old")
            for c in args.controllers:
                for side in order:
                    rounds[c][side].append(measure(trees[side], c, args.scenario, out))
            print(f"round {i + 1}/{args.rounds} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)

    summary: dict[str, dict] = {}
    regressions = []
    for c, sides in rounds.items():
        summary[c] = {}
        for rate in sides["old"][0]:
            row = {}
            for f in FIGURES:
                old = statistics.median(r[rate][f] for r in sides["old"])
                new = statistics.median(r[rate][f] for r in sides["new"])
                old_min = min(r[rate][f] for r in sides["old"])
                new_min = min(r[rate][f] for r in sides["new"])
                row[f] = {"old": old, "new": new, "ratio": new / old, "old_min": old_min, "new_min": new_min,
                          "ratio_min": new_min / old_min}
                if f in JUDGED and new / old > BUDGET:
                    regressions.append(f"{c} {rate} Hz {f}: {new / old:.3f}")
            summary[c][rate] = row
    doc = {"against": old_rev, "head": new_rev, "scenario": args.scenario, "rounds": args.rounds,
           "budget": BUDGET, "judged": list(JUDGED), "python": platform.python_version(),
           "machine": platform.machine(), "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
           "summary": summary, "regressions": regressions, "raw": rounds}
    args.out.write_text(json.dumps(doc, indent=1))

    print(f"{args.scenario}, {args.rounds} rounds: median of {new_rev[:7]} against "
          f"{old_rev[:7]}, ratio new / old")
    print("(median old > new, ratio; minimum ratio; * judged)")
    print(f"{'controller':<10} {'rate':>6} " + " ".join(f"{f + ('*' if f in JUDGED else ''):>28}" for f in FIGURES))
    for c, by_rate in summary.items():
        for rate, row in by_rate.items():
            cells = " ".join(f"{row[f]['old']:7.2f}>{row[f]['new']:7.2f} {row[f]['ratio']:5.3f} "
                             f"{row[f]['ratio_min']:5.3f}" for f in FIGURES)
            print(f"{c:<10} {rate + ' Hz':>6} {cells}")
    print("within the 5 % budget" if not regressions else "over the 5 % budget: " + "; ".join(regressions))


if __name__ == "__main__":
    main()
