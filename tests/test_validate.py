"""`cfpc-bench validate`: a recorded trace beside its simulation. The real UR recordings are GPL-3.0 and not
in this project, so the recording here is one the simulation itself made (the check must then agree with
itself exactly), a shifted CSV copy of it, and files that are not recordings; and the folder of a run (simulated,
and the same without its ground truth, as a robot records it), alone or in an identified world."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cfpc_mj.analysis.metrics import compute_metrics
from cfpc_mj.analysis.signatures import signatures
from cfpc_mj.analysis.validation import (
    METRIC_KEYS,
    RecordingError,
    align_contact,
    load_recording,
    load_run,
    measured_only,
    sim_recording,
)
from cfpc_mj.cli.main import app
from cfpc_mj.loop.runner import run
from cfpc_mj.loop.trace import Trace
from cfpc_mj.scene.scenario import load_scenario

ARGS = ["--scenario", "jku-sensor", "--profile", "f100", "-p", "gain_scaling=1", "-p", "damping=0"]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """The jku-sensor cell's own run, saved as a recording (t = 0 at contact, true force)."""
    scn = load_scenario("jku-sensor")
    res = run(scn, _spec(), "f100")
    rec = sim_recording(res.trace)
    d = tmp_path_factory.mktemp("rec")
    np.savez(d / "self.npz", t=rec.t, force=rec.force)
    with (d / "self.csv").open("w") as fh:  # the same, 3 s later on the clock: validate realigns it
        fh.write("t,force\n" + "".join(f"{t + 3.0:.6f},{f:.6f}\n" for t, f in zip(rec.t, rec.force, strict=True)))
    return d, rec


def _spec():
    from cfpc_mj.controllers.registry import resolve

    return resolve("ur-force-mode", {"gain_scaling": "1", "damping": "0"})


def test_a_run_validated_against_itself_agrees_exactly(recording, tmp_path):
    d, rec = recording
    r = CliRunner().invoke(app, ["validate", str(d / "self.npz"), *ARGS, "--out", str(tmp_path / "v")])
    assert r.exit_code == 0, r.output
    out = json.loads((tmp_path / "v" / "validation.json").read_text())
    assert out["checks"]["peak_N"]["ratio"] == pytest.approx(1.0, abs=1e-9)
    assert out["checks"]["f_dom_Hz"]["ratio"] == pytest.approx(1.0, abs=1e-9)
    assert (tmp_path / "v" / "validation.png").stat().st_size > 10_000
    assert out["real"]["peak_N"] > 100.0  # an impact: the cell's force mode hits the bare sensor hard


def test_a_csv_recording_with_another_clock_is_realigned_to_contact(recording):
    d, rec = recording
    csv = load_recording(d / "self.csv")
    peak = signatures(rec.t, rec.force, 100.0)["peak_N"]
    assert signatures(csv.t, csv.force, 100.0)["peak_N"] == pytest.approx(peak, rel=1e-6)
    assert abs(csv.t[np.argmax(csv.force > 20.0)]) < 0.05


def test_alignment_ignores_noise_before_contact():
    t = np.arange(-1.0, 2.0, 0.001)
    f = np.where(t >= 0, 30.0, 0.0) + np.where((t > -0.5) & (t < -0.49), 3.0, 0.0)  # 3 N of noise before contact
    assert align_contact(t, f)[np.argmax(f > 20)] == pytest.approx(0.0, abs=1e-9)  # not moved: contact is at 0


@pytest.mark.parametrize("content, message", [(b"\x00\x01binary", "not a readable"), (b"", "not a readable")])
def test_a_foreign_file_is_refused_in_one_line(tmp_path, content, message):
    bad = tmp_path / "x.npz"
    bad.write_bytes(content)
    with pytest.raises(RecordingError, match=message):
        load_recording(bad)
    r = CliRunner().invoke(app, ["validate", str(bad), *ARGS, "--out", str(tmp_path / "v")])
    assert r.exit_code == 2 and "Traceback" not in r.output


def test_an_npz_without_force_names_what_it_has(tmp_path):
    bad = tmp_path / "y.npz"
    np.savez(bad, time=np.arange(20.0))
    with pytest.raises(RecordingError, match="needs arrays 't' and 'force'; it has: time"):
        load_recording(bad)
    txt = tmp_path / "z.txt"
    txt.write_text("1")
    with pytest.raises(RecordingError, match="not a recording"):
        load_recording(txt)


# --- a run folder as the recording (issue 23: a run on the robot against the same run in an identified world) ---
PLANE_RUN = ["plane", "-c", "cfpc", "--duration", "4.5"]
WORLD = Path(__file__).parent / "data" / "identify" / "fast-lownoise-stiff.yaml"


@pytest.fixture(scope="module")
def plane_run(tmp_path_factory):
    """A simulated `cfpc-bench run` folder, and the same run without its ground truth (as a robot records it)."""
    d = tmp_path_factory.mktemp("run")
    r = CliRunner().invoke(app, ["run", *PLANE_RUN, "--out", str(d / "sim")])
    assert r.exit_code == 0, r.output
    measured_only(Trace.load(d / "sim")).save(d / "robot")
    return d


def test_a_run_folder_validated_against_itself_gives_its_own_metrics(plane_run, tmp_path):
    """No --scenario, no --controller: the folder's own (plane, cfpc, 4.5 s, its profile and seed)."""
    r = CliRunner().invoke(app, ["validate", str(plane_run / "sim"), "--out", str(tmp_path / "v")])
    assert r.exit_code in (0, 1), r.output
    assert "run: overshoot_pct" in r.output and "+0.0%" in r.output
    out = json.loads((tmp_path / "v" / "validation.json").read_text())
    own = json.loads((plane_run / "sim" / "metrics.json").read_text())
    m = out["metrics"]
    assert out["scenario"] == "plane" and out["controller"] == "cfpc" and m["force_source"] == "true"
    for k in METRIC_KEYS:
        assert m["real"][k] == pytest.approx(own[k]) and m["sim"][k] == pytest.approx(own[k]), k
        assert m["rel_diff"][k] == pytest.approx(0.0, abs=1e-12), k
    assert out["checks"]["peak_N"]["ratio"] == pytest.approx(1.0, abs=1e-12)
    assert (tmp_path / "v" / "validation.png").stat().st_size > 10_000


def test_without_ground_truth_both_sides_use_the_measured_force(plane_run, tmp_path):
    r = CliRunner().invoke(app, ["validate", str(plane_run / "robot"), "--out", str(tmp_path / "v")])
    assert r.exit_code in (0, 1), r.output
    out = json.loads((tmp_path / "v" / "validation.json").read_text())
    m = out["metrics"]
    assert m["force_source"] == "measured" and out["force_source"] == "measured"
    measured = compute_metrics(Trace.load(plane_run / "robot"))
    assert measured.force_source == "measured"
    assert m["real"]["overshoot_pct"] == pytest.approx(measured.overshoot_pct)
    for k in METRIC_KEYS:  # the simulated side is read on its measured force too: the same run, the same figures
        assert m["rel_diff"][k] == pytest.approx(0.0, abs=1e-12), k
    true_os = json.loads((plane_run / "sim" / "metrics.json").read_text())["overshoot_pct"]
    assert m["sim"]["overshoot_pct"] != pytest.approx(true_os)  # not the simulation's true-force figure


def test_world_simulates_the_run_in_an_identified_world(plane_run, tmp_path):
    """--world: the simulated side is `run --world FILE` of the same scenario and controller."""
    r = CliRunner().invoke(app, ["validate", str(plane_run / "robot"), "--world", str(WORLD),
                                 "--out", str(tmp_path / "v")])
    assert r.exit_code in (0, 1), r.output
    out = json.loads((tmp_path / "v" / "validation.json").read_text())
    assert out["world"] == str(WORLD)
    r = CliRunner().invoke(app, ["run", *PLANE_RUN, "--world", str(WORLD), "--out", str(tmp_path / "w")])
    assert r.exit_code in (0, 4), r.output
    in_world = compute_metrics(measured_only(Trace.load(tmp_path / "w")))
    assert out["metrics"]["sim"]["overshoot_pct"] == pytest.approx(in_world.overshoot_pct)
    assert out["metrics"]["sim"]["settling_time"] == pytest.approx(in_world.settling_time)
    assert out["metrics"]["rel_diff"]["overshoot_pct"] != pytest.approx(0.0, abs=1e-3)  # another world


def test_recording_kinds_and_their_errors(plane_run, tmp_path, recording):
    d, _ = recording
    r = CliRunner().invoke(app, ["validate", str(d / "self.npz"), "--out", str(tmp_path / "v")])
    assert r.exit_code == 2 and "--scenario is required" in r.output and "Traceback" not in r.output
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(RecordingError, match="not a run folder"):
        load_run(empty)
    (empty / "trace.npz").write_bytes(b"junk")
    with pytest.raises(RecordingError, match="meta.json"):
        load_run(empty)
    r = CliRunner().invoke(app, ["validate", str(plane_run / "robot"), "--world", str(tmp_path / "none.yaml"),
                                 "--out", str(tmp_path / "v")])
    assert r.exit_code == 2 and "world file not found" in r.output
