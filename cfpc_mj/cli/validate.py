"""`cfpc-bench validate`: a recorded real force trace against the simulation of the cell that models it."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape
from rich.table import Table

from cfpc_mj.cli.console import console, err_console, fail


def _fmt(v: object) -> str:
    return "n/a" if v is None else f"{v:.3f}" if isinstance(v, float) else str(v)


def validate(
    recording: Path = typer.Argument(..., help="real trace: .npz (t, force[, f_desired_line]), .csv (t,force), or "
                                             "the folder of a `cfpc-bench run` (trace.npz + meta.json)"),
    scenario: str | None = typer.Option(None, "--scenario", "-s", help="the scenario modelling the recorded cell "
                                        "(required for .npz / .csv; a run folder: default its own scenario)"),
    profile: str | None = typer.Option(None, help="desired-force profile of the scenario (e.g. f35)"),
    controller: str | None = typer.Option(None, "--controller", "-c", help="controller modelling the run "
                                          "(default: a run folder's own controller and parameters, else "
                                          "ur-force-mode)"),
    param: list[str] | None = typer.Option(None, "--param", "-p", help="controller parameter key=value (repeat)"),
    seed: int | None = typer.Option(None, help="sensor-noise seed, >= 0 (default: the scenario's)"),
    world: Path | None = typer.Option(None, "--world", help="world file (cfpc-bench identify's world.yaml): "
                                      "simulate the scenario in it (robot, sensor, part stiffness)"),
    out: Path = typer.Option(Path("runs/validate"), help="folder for validation.json, validation.png, the trace"),
) -> None:
    """Simulate the scenario with the controller and put its force signatures beside the recording's:
    impact peak (first second after contact), dominant frequency (0.3-4 s), holding mean and ripple
    (2-4 s), time without contact (0.5-5 s), settling; and an overlay plot. A run folder (a run on the
    robot or against `cfpc-bench emulate`) is re-simulated with its own scenario, duration, profile and
    controller unless told otherwise, and the run metrics of both (overshoot, settling, RMSE, peak, on the
    true force if the recording has it, else on both sides' measured force) are put side by side with
    their relative differences. Exit 1 when the peak is not within 40 % or the frequency within 30 % of
    the recording's."""
    from cfpc_mj.analysis.validation import (
        RecordingError,
        compare_metrics,
        compare_signatures,
        is_run_dir,
        load_recording,
        load_run,
        run_metrics,
        run_recording,
        sim_recording,
    )
    from cfpc_mj.api import ControllerError
    from cfpc_mj.loop.runner import run
    from cfpc_mj.outputs import OutputError, atomic_write_json, hold_out_dir
    from cfpc_mj.scene.scenario import Scenario, ScenarioError, apply_world, load_scenario

    from_run = is_run_dir(recording)
    try:
        real = load_run(recording) if from_run else load_recording(recording)
    except RecordingError as exc:
        fail(str(exc))
    meta = real.trace.meta if from_run else {}
    if scenario is None and not from_run:
        fail("--scenario is required for a .npz / .csv recording (a run folder names its own)")
    try:
        if scenario is not None:
            scn = load_scenario(scenario)
            if from_run:  # as long as the recorded run
                scn = type(scn).model_validate({**scn.model_dump(), "timing": {
                    **scn.timing.model_dump(), "duration": meta["scenario"]["timing"]["duration"]}})
        else:
            scn = Scenario.model_validate(meta["scenario"])
        if world is not None:
            scn = apply_world(scn, world)
    except ScenarioError as exc:
        fail(str(exc))
    except (ValueError, KeyError, TypeError) as exc:
        fail(f"{recording}/meta.json: its scenario does not load ({' '.join(str(exc).split())[:160]})")
    if profile is None and from_run and meta.get("profile") in scn.profiles:
        profile = meta["profile"]
    if profile is not None and profile not in scn.profiles:
        fail(f"unknown profile {profile!r}; scenario {scn.name!r} has: {', '.join(scn.profiles)}")
    if seed is not None:
        if seed < 0:
            fail(f"--seed must be an integer >= 0, got {seed}")
        scn = type(scn).model_validate({**scn.model_dump(), "seed": seed})
    try:
        spec = _spec(controller, param, meta)
        spec.build()
    except ControllerError as exc:
        fail(str(exc))
    try:
        lock = hold_out_dir(out)
    except OutputError as exc:
        fail(str(exc))
    try:
        result = run(scn, spec, profile)
        result.trace.save(out)
        if from_run:
            sim = run_recording(result.trace, real.force_source)
            mets = compare_metrics(run_metrics(real, str(meta.get("status") or "ok")),
                                   run_metrics(sim, result.status))
        else:
            sim, mets = sim_recording(result.trace), None
        cmp = compare_signatures(real, sim)
        cmp.update(recording=str(recording), scenario=scn.name, profile=profile or scn.default_profile,
                   controller=spec.name, params=dict(spec.overrides), run_status=result.status,
                   run_reason=result.reason, world=None if world is None else str(world),
                   force_source=real.force_source if from_run else "true")
        if mets is not None:
            cmp["metrics"] = mets
        atomic_write_json(out / "validation.json", cmp)
        where = f" in {world}" if world is not None else ""
        _plot(real, sim, out / "validation.png", f"{recording.name} vs {scn.name} / {spec.name}{where}", mets)
    finally:
        lock.release()
    table = Table(title=f"{escape(recording.name)}: real vs {escape(scn.name)} / {escape(spec.name)}"
                        + (f" in {escape(str(world))}" if world is not None else ""))
    for col in ("signature", "real", "sim", "sim / real", "verdict"):
        table.add_column(col, justify="left" if col == "signature" else "right")
    for name, v_real in cmp["real"].items():
        v_sim = cmp["sim"][name]
        chk = cmp["checks"].get(name)
        ratio = chk["ratio"] if chk else (v_sim / v_real if v_real and v_sim is not None else None)
        verdict = "" if chk is None else ("[green]within[/]" if chk["ok"] else "[red]outside[/]") + \
            f" {chk['tol']:.0%}"
        table.add_row(name, _fmt(v_real), _fmt(v_sim), _fmt(ratio), verdict)
    if mets is not None:
        table.add_section()
        for name, unit in mets["units"].items():
            rel = mets["rel_diff"][name]
            table.add_row(f"run: {name} ({unit})", _fmt(mets["real"][name]), _fmt(mets["sim"][name]),
                          "n/a" if rel is None else f"{rel:+.1%}", "")
    console.print(table)
    if mets is not None:
        console.print(f"run metrics on the {mets['force_source']} force of both runs (recorded: "
                      f"{mets['status']['real']}, simulated: {mets['status']['sim']}); the differences are "
                      "(sim - real) / |real|")
    console.print(f"wrote {out / 'validation.json'}, {out / 'validation.png'} and the simulated trace")
    if result.status != "ok":
        err_console.print(f"[yellow]the simulated run ended {result.status}:[/] {escape(result.reason)}")
    if not all(c["ok"] for c in cmp["checks"].values()):
        raise typer.Exit(1)


def _spec(controller: str | None, param: list[str] | None, meta: dict):
    """The controller: the one named (with --param), else a run folder's own (its name and parameters as
    recorded in meta.json, --param over them), else ur-force-mode."""
    from cfpc_mj.controllers.registry import parse_param_args, resolve

    params = parse_param_args(param or [])
    rec = meta.get("controller") if isinstance(meta.get("controller"), dict) else None
    if controller is None and rec and isinstance(rec.get("name"), str):
        spec = resolve(rec["name"])
        d = spec.defaults
        fields = getattr(d, "__dataclass_fields__", {})
        recorded = {k: v for k, v in rec.items() if k in fields and v is not None and v != getattr(d, k)
                    and not (isinstance(v, list) and tuple(v) == getattr(d, k))}  # only what the run changed
        return spec.with_overrides({**recorded, **params})
    return resolve(controller or "ur-force-mode", params)


def _plot(real, sim, path: Path, title: str, mets: dict | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cfpc_mj.outputs import atomic_savefig

    src = "true contact force" if real.force_source == "true" else "measured force"
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(real.t, real.force, lw=0.8, label="real (recorded" + (f", {src})" if mets else ")"))
    ax.plot(sim.t, sim.force, lw=0.8, label=f"simulated ({src if mets else 'true contact force'})")
    ax.set_xlim(-0.5, min(8.0, max(float(real.t[-1]), float(sim.t[-1]))))
    ax.set_xlabel("time since first contact (s)")
    ax.set_ylabel("normal force (N)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    if mets:
        rows = ["run metrics     real      sim     diff"]
        for k, unit in (("overshoot_pct", "%"), ("settling_time", "s"), ("rmse", "N"), ("peak_force_n", "N")):
            r, s, d = mets["real"][k], mets["sim"][k], mets["rel_diff"][k]
            rows.append(f"{k.split('_')[0]:<9s}{unit:>2s} {_fmt_num(r):>8s} {_fmt_num(s):>8s} "
                        f"{'n/a' if d is None else f'{d:+.0%}':>7s}")
        ax.text(0.99, 0.40, "\n".join(rows), transform=ax.transAxes, ha="right", va="bottom", family="monospace",
                fontsize=7.5, bbox=dict(boxstyle="round", fc="white", alpha=0.85))
    atomic_savefig(fig, path)
    plt.close(fig)


def _fmt_num(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3g}"


def register(app: typer.Typer) -> None:
    """Add `validate` to the cfpc-bench app."""
    app.command("validate")(validate)


__all__ = ["register", "validate"]
