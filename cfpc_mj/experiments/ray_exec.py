"""Cases on a Ray cluster, with no shared filesystem assumed (bench.execute(ray=ADDRESS) lands here).

What is sent to the workers (Ray's runtime environment, uploaded once to the cluster's GCS by
content hash and unpacked on every node that runs a case, and one object with the user's files):
- `py_modules`: this process's own `cfpc_mj` package (the code the driver imports, so every node
  runs the same code, bit for bit, whatever it has installed), with the built-in scenarios and the
  arm's MJCF assets inside it (`cfpc_mj/_data/`, where paths.py looks when the package stands alone);
- the user's files named by the cases, as one object in the cluster's object store (`ray.put`,
  passed to every task): scenario YAML files (and any file a YAML names by a path relative to it or
  absolute, e.g. a mesh or heightfield), `file.py:Name` controllers and `--controller-config` YAML
  files, each under `files/<hash>/<name>`. A task writes them once per node into a folder named by
  their content hash (FILES_DIR) and runs its case with absolute paths into it; the results come
  back under the driver's original cases, so keys, cells and results.jsonl are the same as on the
  pool. (They once travelled as Ray's `working_dir`, named relative to a worker's working folder,
  and in one fresh-clone CI run a case found no file there. A likely cause: Ray 2.61's agent unpacks
  a working_dir again by removing its folder first, which leaves a worker started in it in a deleted
  folder. Nothing here depends on a worker's working folder any more.)
- `working_dir`: an empty folder (see runtime_env);
- `env_vars`: one BLAS/OpenMP thread per worker (as pool.py's workers), and numba's cache in a
  folder of the node (NUMBA_CACHE) so that a node compiles the kernels once.

A case is a Ray task of 1 CPU with `max_retries` = RETRIES: a task whose worker process or node
dies (a node lost, a worker killed) is run again by Ray on a live node; a case that itself raises
never reaches Ray (run_case turns it into a 'failed' result). A task still lost after its retries is
recorded as 'failed' with Ray's reason, so every case is accounted for. Results are recorded in the
order they finish. Ctrl-C / SIGTERM cancels every task not finished and re-raises.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
import tempfile
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import Any

import cfpc_mj
from cfpc_mj.resources import assets_dir, scenarios_dir

#: Ray re-runs a case whose worker or node died this many times before recording it as failed.
RETRIES = 3
_THREADS = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: numba's compiled kernels cached per node (the shipped package has none of the checkout's
#: __pycache__): a node compiles them once, not once per worker process and run.
NUMBA_CACHE = "/tmp/cfpc-bench-numba-cache"
#: The user's files of a run, unpacked on a node (one folder per content hash, left for the next run
#: of the same files; small: YAML, controllers, the meshes a YAML names).
FILES_DIR = "/tmp/cfpc-bench-ray-files"
_YAML = (".yaml", ".yml")


def stage_package(dest: Path) -> Path:
    """A copy of the imported cfpc_mj package in dest/cfpc_mj (no __pycache__), with the data it
    reads (scenarios/, assets/) under cfpc_mj/_data/ when they live outside the package; returns it."""
    src = Path(cfpc_mj.__file__).resolve().parent
    pkg = dest / "cfpc_mj"
    shutil.copytree(src, pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.so.tmp"))
    data = pkg / "_data"
    for name, folder in (("scenarios", scenarios_dir()), ("assets", assets_dir().parent)):
        if not (data / name).is_dir():
            shutil.copytree(folder, data / name, ignore=shutil.ignore_patterns("__pycache__"))
    return pkg


class _Files:
    """The user's files of a matrix, copied into one folder (the working_dir sent to the workers)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.n = 0
        self._done: dict[Path, str] = {}

    def add(self, path: str | Path) -> str:
        """Copy one file (a YAML with the files it names) once; returns its path relative to root."""
        src = Path(path).resolve()
        if src in self._done:
            return self._done[src]
        sub = Path("files") / hashlib.sha1(str(src).encode()).hexdigest()[:12]
        (self.root / sub).mkdir(parents=True, exist_ok=True)
        rel = str(sub / src.name)
        self._done[src] = rel
        if src.suffix in _YAML:
            self._add_yaml(src, self.root / sub)
        else:
            shutil.copy2(src, self.root / rel)
        self.n += 1
        return rel

    def _add_yaml(self, src: Path, folder: Path) -> None:
        """Copy a YAML and every file its string values name (relative to the YAML, or absolute):
        relative ones inside the YAML's folder keep their place; others are copied beside it under
        _ref/ and the copy's value is rewritten to point there."""
        import yaml

        text = src.read_text()
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError:
            data = None  # not ours to judge here: the worker reports the error as for a local run
        changed = False

        def visit(x: Any) -> Any:
            nonlocal changed
            if isinstance(x, dict):
                return {k: visit(v) for k, v in x.items()}
            if isinstance(x, list):
                return [visit(v) for v in x]
            if isinstance(x, str) and x and "\n" not in x and len(x) < 4096:
                p = Path(x) if Path(x).is_absolute() else src.parent / x
                try:
                    is_file = p.is_file()
                except OSError:
                    is_file = False
                if is_file:
                    ref = p.resolve()
                    inside = not Path(x).is_absolute() and ".." not in Path(x).parts
                    if inside:
                        (folder / x).parent.mkdir(parents=True, exist_ok=True)
                        shutil.copy2(ref, folder / x)
                        return x
                    name = f"_ref/{hashlib.sha1(str(ref).encode()).hexdigest()[:8]}-{ref.name}"
                    (folder / name).parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(ref, folder / name)
                    changed = True
                    return name
            return x

        new = visit(data)
        if changed:
            (folder / src.name).write_text(yaml.safe_dump(new, sort_keys=False))
        else:
            shutil.copy2(src, folder / src.name)


def stage_cases(cases: Sequence[Any], root: Path) -> tuple[list[Any], int]:
    """The cases as the workers get them: every file they name (scenario YAML, file.py controller,
    controller config) copied under root and named by its path relative to root. Returns the cases
    (in order) and the number of files staged. Built-in names and module:Name specs are unchanged."""
    files = _Files(root)
    out = []
    for c in cases:
        change: dict[str, Any] = {}
        if c.surface.endswith(_YAML) and Path(c.surface).is_file():
            change["surface"] = files.add(c.surface)
        target, sep, attr = c.controller.rpartition(":")
        if sep and target.endswith(".py") and Path(target).is_file():
            change["controller"] = f"{files.add(target)}:{attr}"
        if c.controller_config and Path(c.controller_config).is_file():
            change["controller_config"] = files.add(c.controller_config)
        out.append(dataclasses.replace(c, **change) if change else c)
    return out, files.n


def bundle_files(root: Path) -> dict[str, bytes]:
    """Every file under root (as stage_cases left it), by its POSIX path relative to root."""
    return {f.relative_to(root).as_posix(): f.read_bytes() for f in sorted(root.rglob("*")) if f.is_file()}


def unpack_files(bundle: dict[str, bytes], base: Path | None = None) -> Path:
    """The bundle written under base (FILES_DIR by default) in a folder named by its content hash;
    returns that folder. Written once per node: into a temporary sibling, then renamed into place,
    so a task never sees a half-written folder and one already there is used as it is."""
    h = hashlib.sha1()
    for name in sorted(bundle):
        h.update(name.encode() + b"\0" + hashlib.sha1(bundle[name]).digest())
    base = Path(base or FILES_DIR)
    dest = base / h.hexdigest()[:16]
    if dest.is_dir():
        return dest
    base.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".part-", dir=base))
    try:
        for name, data in bundle.items():
            (tmp / name).parent.mkdir(parents=True, exist_ok=True)
            (tmp / name).write_bytes(data)
        tmp.rename(dest)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
        if not dest.is_dir():  # not another task on this node that renamed its copy first
            raise
    return dest


def rebase_case(case: Any, root: Path, names: Collection[str]) -> Any:
    """The case with each path stage_cases made (a key of the bundle: its scenario YAML, its
    file.py controller, its controller config) made absolute under root; other values unchanged."""
    change: dict[str, Any] = {}
    if case.surface in names:
        change["surface"] = str(root / case.surface)
    target, sep, attr = case.controller.rpartition(":")
    if sep and target in names:
        change["controller"] = f"{root / target}:{attr}"
    if case.controller_config and case.controller_config in names:
        change["controller_config"] = str(root / case.controller_config)
    return dataclasses.replace(case, **change) if change else case


def _remote_run(run: Callable[[Any], Any], case: Any, bundle: dict[str, bytes] | None = None) -> Any:
    """What a Ray task runs: one case, its files unpacked on this node and named by absolute path
    (whatever the worker's working folder is)."""
    for k, v in _THREADS.items():
        os.environ.setdefault(k, v)
    if bundle:
        case = rebase_case(case, unpack_files(bundle), bundle.keys())
    return run(case)


def runtime_env(code: Path, empty: Path) -> dict[str, Any]:
    """The runtime environment of the tasks: code as py_modules, and an empty folder as working_dir
    (without a working_dir Ray puts the driver's current folder on the workers' sys.path, and a
    worker on the same machine would import the checkout found there)."""
    empty.mkdir(parents=True, exist_ok=True)
    return {"py_modules": [str(code)], "working_dir": str(empty),
            "env_vars": {**_THREADS, "NUMBA_CACHE_DIR": NUMBA_CACHE}}


def execute_ray(cases: Sequence[Any], address: str, record: Callable[[Any], None],
                run: Callable[[Any], Any], on_crash: Callable[[Any, BaseException], Any]) -> None:
    """Run every case as a Ray task on the cluster at address ('auto', 'HOST:PORT', 'ray://HOST:10001',
    or 'local' for a Ray started in this process); hand each result to record as it finishes (under
    the driver's own case). on_crash(case, exc) makes the result of a task Ray gave up on. The Ray
    connection is made here with the runtime environment above and closed at the end; a connection
    already open in this process (ray.init by the caller) is used as it is, with the caller's
    runtime environment and the cases' own paths, and left open."""
    import ray

    tmp = Path(tempfile.mkdtemp(prefix="cfpc-ray-"))
    own = not ray.is_initialized()
    refs: dict[Any, Any] = {}
    try:
        staged, _ = stage_cases(cases, tmp / "files")
        if own:  # a local folder (the code) can only be shipped at the job level (ray.init), not per task
            env = runtime_env(stage_package(tmp / "code"), tmp / "empty")
            ray.init(address=None if address == "local" else address, runtime_env=env, logging_level="ERROR",
                     log_to_driver=False)
            bundle = ray.put(bundle_files(tmp / "files"))  # once; every task gets the same object
        else:
            staged, bundle = list(cases), None  # the caller's connection: its runtime environment, its paths
        task = ray.remote(_remote_run).options(num_cpus=1, max_retries=RETRIES, retry_exceptions=False)
        refs = {task.remote(run, sc, bundle): c for sc, c in zip(staged, cases, strict=True)}
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            if len(refs) > 1:  # whatever else is ready too, in one call
                more, _ = ray.wait([r for r in refs if r not in ready], num_returns=len(refs) - 1, timeout=0)
                ready = ready + more
            for ref in ready:
                case = refs.pop(ref)
                try:
                    r = ray.get(ref)
                    r = dataclasses.replace(r, case=case)
                except Exception as exc:  # noqa: BLE001 - a task lost after its retries is a failed case
                    r = on_crash(case, exc)
                record(r)
    except BaseException:  # Ctrl-C / SIGTERM: the cluster stops working on what is left
        # Our own connection: ray.shutdown() below ends the job, and Ray ends a finished job's tasks.
        # Force-cancelling them first raced with tasks completing and aborted the driver inside Ray 2.61
        # ("Tried to complete task that was not pending", seen in CI), so only a caller's connection,
        # which stays up, gets its tasks cancelled.
        if not own:
            for ref in refs:
                try:
                    ray.cancel(ref)
                except Exception:  # noqa: BLE001, S110 - a task that finished meanwhile
                    pass
        raise
    finally:
        if own:
            ray.shutdown()
        shutil.rmtree(tmp, ignore_errors=True)
