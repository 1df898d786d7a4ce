"""The Ray path on a real multi-process cluster started as a user starts one: `ray start --head` plus
a worker node joined with `ray start --address`, both on loopback, stopped at the end whatever happens
(cfpc_mj.experiments.raycluster.LocalCluster). The worker node runs from another folder with a copy of the
package first on its PYTHONPATH, so nothing works unless the driver ships its code and files.

Checked: bench, sweep and the robustness grid give the same metrics as the process pool, bit for
bit; results reach results.jsonl as they finish; the shipped package (not the node's copy, not the
checkout) is what runs; a user's file.py controller and scenario YAML reach the workers although
the originals are gone; a worker node killed mid-run costs only the cases it held, which run again
on the head, and every case is accounted for.

Needs the optional `ray` extra (skipped without it). One cluster (2 nodes of 1 CPU, 80 MB object
store each) serves the module; the node-kill test replaces the node it kills.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.slow

from cfpc_mj.experiments import bench, ray_exec  # noqa: E402
from cfpc_mj.experiments.raycluster import LocalCluster  # noqa: E402
from cfpc_mj.outputs import dumps_strict  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
DUR = 4.5  # simulated s per case: short, every case still touches, settles and begins its traverse (ok)


def _metrics(results) -> dict[str, str]:
    # bit-exact for finite floats (repr round-trips); NaN as null, as results.jsonl holds it (strict JSON)
    return {r.case.key: dumps_strict(r.metrics) for r in results}


def _cases(seeds: int) -> list:
    return bench.matrix(["plane"], ["constant"], ["hfpc", "cfpc"], seeds, duration=DUR)


@pytest.fixture(scope="module")
def pooled() -> dict[str, str]:
    """The process pool's metrics of every case the tests below run on the cluster (5 seeds)."""
    return _metrics(bench.execute(_cases(5), jobs=2))


def _subset(ref: dict[str, str], cases) -> dict[str, str]:
    return {c.key: ref[c.key] for c in cases}


@pytest.fixture(scope="module")
def node_copy(tmp_path_factory) -> Path:
    """Another folder holding a copy of the package, first on the worker node's PYTHONPATH, with a
    marker: a worker that imports it (instead of the shipped code) is seen."""
    site = tmp_path_factory.mktemp("node-site")
    shutil.copytree(ROOT / "cfpc_mj", site / "cfpc_mj", ignore=shutil.ignore_patterns("__pycache__"))
    with (site / "cfpc_mj" / "__init__.py").open("a") as f:
        f.write("\nNODE_COPY = True\n")
    return site


@pytest.fixture(scope="module")
def cluster(node_copy):
    saved = {k: os.environ.get(k) for k in ("RAY_AUTH_TOKEN", "RAY_ADDRESS")}
    c = LocalCluster(workers=1, num_cpus=1, node_env={"PYTHONPATH": str(node_copy)}, node_cwd=node_copy)
    try:
        c.start()
        os.environ["RAY_AUTH_TOKEN"] = c.token
        yield c
    finally:
        c.stop()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        assert not c.left, f"ray processes left running: {c.left}"


def test_cluster_has_two_nodes_and_runs_the_shipped_package(cluster, tmp_path, node_copy):
    code = ray_exec.stage_package(tmp_path / "code")
    ray.init(address=cluster.address, runtime_env=ray_exec.runtime_env(code, tmp_path / "files"), logging_level="ERROR",
             log_to_driver=False)
    try:
        assert sum(n["Alive"] for n in ray.nodes()) == 2

        @ray.remote(num_cpus=1)
        def where() -> tuple[str, bool, str]:
            import cfpc_mj
            import cfpc_mj.resources as p

            return cfpc_mj.__file__, hasattr(cfpc_mj, "NODE_COPY"), str(p.scenarios_dir())

        # one task per node: 1 CPU each, so two running at once land on both nodes
        got = ray.get([where.options(scheduling_strategy="SPREAD").remote() for _ in range(4)])
    finally:
        ray.shutdown()
    for file, node_copy_used, scen in got:
        assert not node_copy_used, file
        assert not file.startswith(str(ROOT)) and not file.startswith(str(node_copy)), file
        assert "_data" in scen  # the built-in scenarios travel inside the shipped package


def test_bench_on_the_cluster_matches_the_pool_and_streams_results(cluster, tmp_path, pooled):
    cases = _cases(3)
    out = tmp_path / "bench"
    seen: list[tuple[float, int, bool]] = []

    def on_result(r) -> None:  # the record is in results.jsonl before the next one is taken
        lines = (out / "results.jsonl").read_text().splitlines()
        seen.append((time.monotonic(), len(lines), r.worker in cluster.node_pids(1)))

    summary = bench.bench(cases, out, ray=cluster.address, on_result=on_result)
    assert [n for _, n, _ in seen] == list(range(1, len(cases) + 1))
    assert any(on_node for *_, on_node in seen), "no case ran on the worker node"
    recs = bench.load_results(out / "results.jsonl")
    assert _metrics(recs) == _subset(pooled, cases)
    assert all(r.status == "ok" for r in recs)
    assert summary["meta"]["ray"] == cluster.address and summary["meta"]["n_failed"] == 0
    # results arrive while others still run (2 CPUs for 6 cases), not all at the end
    assert seen[-1][0] - seen[0][0] > 0.5 * min(r.wall_time for r in recs)


def test_sweep_and_robustness_grid_on_the_cluster_match_the_pool(cluster, tmp_path):
    from cfpc_mj.experiments.robustness import Episode, Grid, read_records, run_grid

    a = bench.sweep("lam", [0.5, 2.0], tmp_path / "sweep-pool", controllers=("cfpc",), duration=DUR, jobs=2)
    b = bench.sweep("lam", [0.5, 2.0], tmp_path / "sweep-ray", controllers=("cfpc",), duration=DUR,
                    ray=cluster.address)
    assert len(b["cells"]) == 2
    assert {k: c["metrics"] for k, c in a["cells"].items()} == {k: c["metrics"] for k, c in b["cells"].items()}
    grid = Grid(controllers=("hfpc",), scenarios=("plane",), sensors=("ur-e-builtin",), lags=(1,),
                robots=("ideal",), k_e=(2e4,), speeds=(0.02,), seeds=2,
                episode=Episode(start_height=0.003, dwell=0.2, traverse_length=0.005, slack=0.1))
    run_grid(grid, tmp_path / "grid-pool", jobs=2)
    run_grid(grid, tmp_path / "grid-ray", ray=cluster.address)

    def recs(d: str) -> dict[str, str]:
        return {r["key"]: dumps_strict([r["metrics"], r["failed"], r["causes"]])
                for r in read_records(tmp_path / d / "results.jsonl")}

    assert recs("grid-pool") == recs("grid-ray") and len(recs("grid-ray")) == 2


def test_user_files_reach_the_workers_without_a_shared_filesystem(cluster, tmp_path, monkeypatch):
    """A file.py:Name controller and a scenario YAML (plus a --controller-config) given by path: the
    originals are deleted once staged, so a worker that read the driver's path would fail; and every
    task starts in a folder of its own (as when Ray unpacks a working_dir again under a running
    worker), so a worker that read a path relative to its working folder would fail too."""
    user = tmp_path / "user"
    user.mkdir()
    shutil.copy(ROOT / "examples" / "admittance.py", user / "my_ctrl.py")
    shutil.copy(ROOT / "scenarios" / "plane.yaml", user / "my-plane.yaml")
    (user / "ctrl.yaml").write_text("b: 1500.0\n")
    cases = bench.matrix([str(user / "my-plane.yaml")], ["constant"], [f"{user / 'my_ctrl.py'}:Admittance"], 2,
                         duration=DUR, controller_config=str(user / "ctrl.yaml"))
    bench.check_cases(cases)
    pooled = bench.execute(cases, jobs=2)
    assert all(r.status == "ok" for r in pooled), [r.reason for r in pooled]
    real = ray_exec.stage_cases

    def stage_then_delete(cs, root):
        staged = real(cs, root)
        shutil.rmtree(user)  # from here on only the staged copies exist
        return staged

    remote_run = ray_exec._remote_run

    def run_elsewhere(*args):  # defined here, so Ray ships it by value
        import os
        import tempfile

        os.chdir(tempfile.mkdtemp(prefix="cfpc-elsewhere-"))
        return remote_run(*args)

    monkeypatch.setattr(ray_exec, "stage_cases", stage_then_delete)
    monkeypatch.setattr(ray_exec, "_remote_run", run_elsewhere)
    on_ray = bench.execute(cases, ray=cluster.address)
    assert not user.exists()
    assert [r.case for r in on_ray] == cases  # results under the driver's own cases (keys, cells)
    assert all(r.status == "ok" for r in on_ray), [r.reason for r in on_ray]
    assert _metrics(on_ray) == _metrics(pooled)
    assert on_ray[0].case.cell == "my-plane/constant/Admittance"


def test_staging_copies_files_a_yaml_names(tmp_path):
    """A scenario YAML's relative and absolute file references (a mesh, a heightfield) are staged
    with it: relative ones in place, others beside it with the copy's value rewritten."""
    src = tmp_path / "src"
    (src / "parts").mkdir(parents=True)
    (src / "parts" / "part.stl").write_bytes(b"solid x\n")
    other = tmp_path / "elsewhere.png"
    other.write_bytes(b"\x89PNG")
    (src / "s.yaml").write_text(f"surface:\n  mesh: parts/part.stl\n  heightfield: {other}\nname: plain\n")
    case = bench.Case(str(src / "s.yaml"), "constant", "cfpc", 0)
    staged, n = ray_exec.stage_cases([case, case], tmp_path / "stage")
    assert n == 1 and staged[0] == staged[1] and staged[0].surface.endswith("s.yaml")
    import yaml

    copy = tmp_path / "stage" / staged[0].surface
    data = yaml.safe_load(copy.read_text())
    assert data["surface"]["mesh"] == "parts/part.stl"
    assert (copy.parent / "parts" / "part.stl").read_bytes() == b"solid x\n"
    assert (copy.parent / data["surface"]["heightfield"]).read_bytes() == b"\x89PNG"
    assert data["name"] == "plain"


def test_a_task_names_the_staged_files_by_absolute_path(tmp_path):
    """The bundle a task gets is unpacked once per content, in a folder named by its hash, and the
    case's staged paths (scenario, file.py controller, controller config) become absolute paths
    into it; built-in names and a module:Name spec stay as they are."""
    src = tmp_path / "src"
    src.mkdir()
    (src / "s.yaml").write_text("name: plain\n")
    (src / "c.py").write_text("X = 1\n")
    (src / "k.yaml").write_text("b: 2.0\n")
    user = bench.Case(str(src / "s.yaml"), "constant", f"{src / 'c.py'}:X", 0, controller_config=str(src / "k.yaml"))
    builtin = bench.Case("plane", "constant", "examples.admittance:Admittance", 0)
    staged, _ = ray_exec.stage_cases([user, builtin], tmp_path / "stage")
    bundle = ray_exec.bundle_files(tmp_path / "stage")
    assert len(bundle) == 3 and all(not Path(k).is_absolute() for k in bundle)

    node = tmp_path / "node"
    root = ray_exec.unpack_files(bundle, node)
    assert ray_exec.unpack_files(bundle, node) == root  # same content: the folder already there
    assert [p.name for p in node.iterdir()] == [root.name]  # no half-written copy left beside it
    a, b = (ray_exec.rebase_case(c, root, bundle.keys()) for c in staged)
    assert Path(a.surface).read_text() == "name: plain\n" and Path(a.surface).is_absolute()
    target, _, attr = a.controller.rpartition(":")
    assert attr == "X" and Path(target).read_text() == "X = 1\n"
    assert Path(a.controller_config).read_text() == "b: 2.0\n"
    assert b == builtin

    (src / "s.yaml").write_text("name: other\n")  # new content: a folder of its own
    ray_exec.stage_cases([user], tmp_path / "stage2")
    other = ray_exec.unpack_files(ray_exec.bundle_files(tmp_path / "stage2"), node)
    assert other != root and (root / staged[0].surface).read_text() == "name: plain\n"


#: Holds the head node's one CPU with an actor pinned there (Ray's `node:__internal_head__` resource) until
#: its stdin closes: while it holds, every case must run on the worker node.
HOLD_HEAD = """
import ray, sys
ray.init(address=sys.argv[1], logging_level="ERROR")

@ray.remote(num_cpus=1, resources={"node:__internal_head__": 0.001})
class Hold:
    def ready(self):
        return True

h = Hold.remote()
ray.get(h.ready.remote())
print("held", flush=True)
sys.stdin.read()
"""


def test_a_killed_worker_node_costs_only_its_cases(cluster, tmp_path, pooled):
    """Kill the worker node's processes by PID when its first case comes back: the cases it still held run
    again on the head, the matrix completes with every case once, and the metrics are the pool's. A new worker
    node replaces the dead one afterwards.

    Deterministic on a busy machine: the head's CPU is held until the kill, so every case goes to the worker
    node (it once lost a race with the head for all four), and the kill waits for a result, not for the node's
    process count to grow (a count taken as the baseline before the run, which once left the node never
    killed on a loaded machine: the baseline may have included the previous test's idle workers, or the
    polling thread may not have got a CPU in time; which of the two was not found)."""
    import subprocess
    import sys

    cases = _cases(4)
    killed: set[int] = set()
    first_on_node: list[bool] = []
    on_head: list[bool] = []  # for each later result: the head ran it
    hold = subprocess.Popen([sys.executable, "-c", HOLD_HEAD, cluster.address], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env=cluster.env())

    def kill_at_its_first_result(r) -> None:
        if killed:
            on_head.append(r.worker in cluster.node_pids(0))
            return
        # the node runs one case at a time (1 CPU) and the head none: at least two of the four are still its
        first_on_node.append(r.worker in cluster.node_pids(1))
        killed.update(cluster.kill_node(1))
        hold.stdin.close()  # the head's CPU is free: the lost cases run there

    out = tmp_path / "kill"
    try:
        assert hold.stdout.readline().strip() == "held", "could not hold the head's CPU"
        summary = bench.bench(cases, out, ray=cluster.address, on_result=kill_at_its_first_result)
    finally:
        if hold.poll() is None:
            hold.kill()
        hold.wait(timeout=30)
        if killed:
            cluster.restart_worker(1)
    assert first_on_node == [True], "the first case did not run on the worker node although the head was held"
    assert killed, "the worker node was never killed"
    assert on_head and all(on_head), f"the cases after the kill did not all run on the head: {on_head}"
    recs = bench.load_results(out / "results.jsonl")
    assert sorted(r.case.key for r in recs) == sorted(c.key for c in cases)  # each case once
    assert all(r.status == "ok" for r in recs), [r.reason for r in recs if r.status != "ok"]
    assert _metrics(recs) == _subset(pooled, cases)
    assert summary["meta"]["n_failed"] == 0


@pytest.mark.realtime  # "within 2 s" of Ctrl-C: run once more beside busy processes
def test_driver_interrupted_or_killed_then_resume_on_the_cluster(cluster, tmp_path, pooled):
    """`cfpc-bench bench --ray ADDRESS` as a user runs it: SIGINT stops it (exit 130, finished cases
    kept, summary interrupted); SIGKILL of a second driver loses nothing recorded; --resume on the
    cluster then runs only the cases not in results.jsonl, and the metrics are the pool's."""
    import signal
    import subprocess
    import sys

    out = tmp_path / "out"
    args = [sys.executable, "-m", "cfpc_mj.cli.main", "bench", "--surfaces", "plane", "--profiles", "constant",
            "--controllers", "hfpc", "--controllers", "cfpc", "--seeds", "5", "--duration", str(DUR),
            "--ray", cluster.address, "--out", str(out)]
    env = cluster.env({**os.environ, "PYTHONPATH": str(ROOT)})
    cases = _cases(5)

    def start(extra: list[str] = ()) -> subprocess.Popen:
        log = (tmp_path / f"driver{len(list(tmp_path.glob('driver*')))}.log").open("w")
        # SIGINT by default in the child even if pytest was started with it ignored (see test_interrupts)
        return subprocess.Popen([*args, *extra], cwd=tmp_path, env=env, stdout=log, stderr=subprocess.STDOUT,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))

    def lines() -> list[str]:
        p = out / "results.jsonl"
        return p.read_text().splitlines() if p.exists() else []

    def wait_for(p: subprocess.Popen, n: int) -> None:
        deadline = time.monotonic() + 300
        while len(lines()) < n and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(lines()) >= n, (p.poll(), [x.read_text()[-2000:] for x in tmp_path.glob("driver*.log")])

    p = start()
    wait_for(p, 2)
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    p.wait(timeout=60)
    took = time.monotonic() - t0
    assert p.returncode == 130
    load = os.getloadavg()[0] / (os.cpu_count() or 1)  # the limit stretched on a machine loaded over 2x its cores
    assert took < 2.0 * (load if load > 2.0 else 1.0), f"{took:.2f} s from SIGINT to the exit"
    meta = json.loads((out / "summary.json").read_text())["meta"]
    assert meta["interrupted"] is True and meta["n_done"] == len(lines()) < len(cases)
    n_stop = len(lines())
    p = start(["--resume"])
    wait_for(p, n_stop + 1)
    p.kill()  # the driver dies outright; the cluster drops its job
    p.wait(timeout=30)
    kept = lines()
    assert len(kept) < len(cases), "the matrix finished before the driver was killed"
    p = start(["--resume"])
    assert p.wait(timeout=600) == 0, [x.read_text()[-2000:] for x in tmp_path.glob("driver*.log")]
    final = lines()
    assert final[: len(kept)] == kept  # nothing finished was redone
    assert sorted(json.loads(x)["key"] for x in final) == sorted(c.key for c in cases)
    assert _metrics(bench.load_results(out / "results.jsonl")) == _subset(pooled, cases)
