"""The smaller rough edges a new user met (issue 25, item 9): an empty `--out`, a silent first import,
`replay` without units, an HFPC recording listing another preset's channels."""

from __future__ import annotations

import subprocess
import sys
import threading

import pytest
from typer.testing import CliRunner

from cfpc_mj.analysis.replay import COMPARE_UNITS, compare
from cfpc_mj.cli.main import app, empty_argument, notice_if_slow
from cfpc_mj.controllers.registry import resolve


@pytest.mark.parametrize("argv, bad", [
    (["run", "plane", "--out", ""], "--out"),
    (["run", "plane", "--out="], "--out"),
    (["run", ""], "an argument"),
    (["bench", "--out", "runs/x", "--surfaces", ""], "--surfaces"),
    (["run", "plane", "--out", "runs/x"], None),
])
def test_an_empty_value_is_named(argv, bad):
    assert empty_argument(argv) == bad


def test_empty_out_exits_2_and_writes_nothing(tmp_path):
    """`--out ""` would have meant the current folder: refused before anything runs."""
    proc = subprocess.run([sys.executable, "-c", "from cfpc_mj.cli.main import main; main()", "run", "plane",
                           "--out", ""], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "--out was given an empty value" in proc.stderr and "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_slow_block_says_why_and_a_fast_one_says_nothing():
    said: list[str] = []
    printed = threading.Event()

    def echo(msg: str) -> None:
        said.append(msg)
        printed.set()

    with notice_if_slow("compiling", after_s=60.0, echo=echo):
        pass
    assert said == []  # cancelled when the block ended, long before 60 s
    with notice_if_slow("compiling", after_s=0.01, echo=echo):
        assert printed.wait(30.0)  # the block outlives the delay: the notice is printed while it runs
    assert said == ["compiling"]


def test_replay_prints_a_unit_for_every_number(tmp_path):
    from cfpc_mj.loop import runner
    from cfpc_mj.scene.scenario import load_scenario

    scn = load_scenario("plane")
    scn = scn.model_copy(update={"timing": scn.timing.model_copy(update={"duration": 3.0})})
    res = runner.run(scn, resolve("cfpc"))
    res.trace.save(tmp_path / "run")
    assert set(compare(res.trace, res.trace)) == set(COMPARE_UNITS)
    out = CliRunner().invoke(app, ["replay", str(tmp_path / "run")], env={"COLUMNS": "120"})
    assert out.exit_code == 0, out.output
    assert "unit" in out.output
    ripple = next(line for line in out.output.splitlines() if "f_ripple_after" in line)
    assert ripple.rstrip(" │|").endswith("N")


def test_each_preset_declares_only_the_channels_it_fills():
    """HFPC and CFPC have no force-controlled feed: their recordings must not list feed, s_lag, slope."""
    for name in ("hfpc", "cfpc", "hfpc-naive"):
        assert not {"feed", "s_lag", "slope"} & set(resolve(name).build().channels()), name
    assert {"feed", "s_lag", "slope"} <= set(resolve("cfpc-robust").build().channels())
