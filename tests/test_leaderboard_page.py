"""The leaderboard's static page (cfpc_mj.viz.leaderboard_page) on a synthetic leaderboard dict: what it
holds (every controller, every figure, escaped text, n/a for undefined means, recordings), its Markdown,
and the page in a real headless Chromium (no console or page error, sortable headers, images decoded,
every relative link resolving to a file).

The browser tests need Playwright (`pip install playwright`) and a Chromium binary (Debian: `apt-get install
chromium`; or the path in $CFPC_CHROMIUM); they are skipped, saying which is missing, without them. Set
$CFPC_PAGE_SCREENSHOT to a .png path to keep a full-page screenshot of the fixture's page.
"""

from __future__ import annotations

import copy
import os
import re
import shutil
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest
from PIL import Image

from cfpc_mj.viz.leaderboard_page import (
    LeaderboardDataError,
    heatmap_figure,
    write_markdown,
    write_page,
)

SCENARIOS = {"idealised": ["plane", "slope"], "ur5e": ["plane-ur5e", "slope-ur5e"]}
SEEDS = [0, 1]
RRD = "rrd/idealised/plane/cfpc/seed0.rrd"  # written as a dummy file: the one recording that exists
ABS_RRD = "rrd/ur5e/plane-ur5e/cfpc/seed0.rrd"  # given as an absolute path
MISSING_RRD = "rrd/idealised/slope/cfpc/seed1.rrd"  # named by its cell but not there
DOLLARS = "force above $3 f_d$ for 0.1 s"  # not mathtext in the figures
EVIL = '<script>alert("x")</script> & <b>bold</b>'


def _stat(mean, lo=None, hi=None):
    if mean is None:
        return {"mean": None, "lo": None, "hi": None}
    return {"mean": mean, "lo": mean * 0.8 if lo is None else lo, "hi": mean * 1.2 if hi is None else hi}


def _row(ctrl, rank, n_failed, overshoot, settling, rmse, peak=None):
    return {"controller": ctrl, "rank": rank, "n_runs": 4, "n_failed": n_failed,
            "failure_rate": _stat(n_failed / 4, max(n_failed / 4 - 0.3, 0.0), min(n_failed / 4 + 0.3, 1.0)),
            "overshoot_pct": _stat(overshoot), "peak_force_n": _stat(peak), "settling_time": _stat(settling),
            "rmse": _stat(rmse), "contact_losses": _stat(None if overshoot is None else 0.0, 0.0, 0.5)}


def _cells(world, ctrl, fail, rrd=None, cause="lost contact: force below 1 N for 0.5 s"):
    out = []
    for s in SCENARIOS[world]:
        for seed in SEEDS:
            failed = fail(s, seed)
            out.append({"controller": ctrl, "scenario": s, "seed": seed, "status": "failed" if failed else "ok",
                        "failed": failed, "cause": cause if failed else "",
                        "overshoot_pct": None if failed else 0.5 + seed, "peak_force_n": None if failed else 10.2,
                        "settling_time": None if failed else 0.3, "rmse": None if failed else 0.05,
                        "rrd": (rrd or {}).get((s, seed))})
    return out


def make_board() -> dict:
    """3 controllers x 2 worlds x 2 scenarios x 2 seeds: cfpc (an escaped-text trap in its description,
    the one recording), hfpc (every run failed: null means), mine (a tuned candidate; ties cfpc in ur5e)."""
    never, always = (lambda s, k: False), (lambda s, k: True)
    return {
        "version": 1, "created": "2026-12-16T18:30:00+0000", "git": "abc1234",
        "protocol": {"test_split": {"scenarios": SCENARIOS, "seeds": SEEDS, "profile": "constant"},
                     "tuning_split": {"scenarios": ["plane"], "seeds": [100, 101, 102]}, "ci": 0.95,
                     "bootstrap": 2000, "failure": "a run that loses contact or exceeds 3x the desired force",
                     "rank_rule": "by failure rate, then overshoot; overlapping intervals tie"},
        "controllers": {
            "cfpc": {"label": "CFPC", "description": EVIL, "source": "built-in",
                     "params": {"beta": 0.02, "gains": [1, 2]}, "law": "u = K_p e + K_d ė\n  (two lines)",
                     "reference": "Doe et al., Coupled force-position control, 2020", "candidate": False,
                     "tuning": None},
            "hfpc": {"label": "HFPC", "description": "hybrid force/position", "source": "built-in",
                     "params": {"kp": 0.01}, "law": "s = 1 on the force axis", "reference": "Raibert & Craig 1981",
                     "candidate": False, "tuning": None},
            "mine": {"label": "My law", "description": "a user's controller", "source": "file my_law.py",
                     "params": {"k": 3.0}, "law": "u = k e", "reference": "", "candidate": True,
                     "tuning": {"split": "tuning", "scenarios": ["plane"], "seeds": [100, 101, 102],
                                "budget": 16, "objective": "overshoot + settling"}},
        },
        "worlds": {
            "idealised": {
                "rows": [_row("cfpc", 1, 0, 2.0, 0.30, 0.05, 10.2), _row("mine", 2, 1, 0.8, 0.55, 0.08, 10.5),
                         _row("hfpc", 3, 4, None, None, None)],
                "cells": (_cells("idealised", "cfpc", never, {("plane", 0): RRD, ("slope", 1): MISSING_RRD})
                          + _cells("idealised", "mine", lambda s, k: s == "slope" and k == 1, cause=DOLLARS)
                          + _cells("idealised", "hfpc", always)),
            },
            "ur5e": {
                "rows": [_row("cfpc", 1, 0, 3.0, 0.40, 0.06, 11.0), _row("mine", 1, 0, 2.5, 0.45, 0.07, 11.1),
                         _row("hfpc", 3, 4, None, None, None)],
                "cells": (_cells("ur5e", "cfpc", never) + _cells("ur5e", "mine", never)
                          + _cells("ur5e", "hfpc", always)),
            },
        },
    }


@pytest.fixture(scope="module")
def page(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("leaderboard")
    (out / RRD).parent.mkdir(parents=True)
    (out / RRD).write_bytes(b"RRF2 dummy recording")
    board = make_board()
    # a recording named by its absolute path inside the folder: linked relative to the page all the same
    (out / ABS_RRD).parent.mkdir(parents=True)
    (out / ABS_RRD).write_bytes(b"RRF2 dummy recording")
    cell = next(c for c in board["worlds"]["ur5e"]["cells"] if c["controller"] == "cfpc")
    cell["rrd"] = str(out / ABS_RRD)
    return write_page(board, out)


def _row_html(text: str, table_id: str, ctrl: str) -> str:
    table = text.split(f'id="{table_id}"', 1)[1].split("</table>", 1)[0]
    m = re.search(rf'<tr data-controller="{ctrl}">(.*?)</tr>', table, re.S)
    assert m, f"no row of {ctrl} in {table_id}"
    return m.group(1)


# --------------------------------------------------------------------------------------------------
# The page's content
# --------------------------------------------------------------------------------------------------
def test_every_controller_has_a_row_per_world_and_a_section(page):
    text = page.read_text()
    assert page.name == "index.html"
    for ctrl, label in (("cfpc", "CFPC"), ("hfpc", "HFPC"), ("mine", "My law")):
        for world in ("idealised", "ur5e"):
            assert label in _row_html(text, f"table-{world}", ctrl)
        assert f'id="ctrl-{ctrl}"' in text
    assert text.count('<span class="badge">candidate</span>') == 1 + 2  # mine's section and its two rows
    assert "defaults, not tuned" in text and "overshoot + settling" in text  # cfpc/hfpc; mine's record
    # the protocol, at the top
    head = text.split('id="world-', 1)[0]
    for fact in ("plane-ur5e, slope-ur5e", "100, 101, 102", "95% confidence interval (bootstrap, 2000 resamples)",
                 "exceeds 3x the desired force", "overlapping intervals tie", "abc1234"):
        assert fact in head, fact


def test_every_png_is_written_and_referenced(page):
    text = page.read_text()
    srcs = set(re.findall(r'<img src="([^"]+)"', text))
    written = {f"fig/{p.name}" for p in (page.parent / "fig").glob("*.png")}
    expected = {"fig/front-idealised.png", "fig/front-ur5e.png",
                "fig/heatmap-cfpc.png", "fig/heatmap-hfpc.png", "fig/heatmap-mine.png"}
    assert srcs == written == expected
    for src in srcs:
        with Image.open(page.parent / src) as im:
            im.verify()
            assert im.format == "PNG" and im.size[0] > 300 and im.size[1] > 200, (src, im.size)


def test_text_from_the_data_is_escaped(page):
    text = page.read_text()
    assert EVIL not in text and "<b>bold</b>" not in text
    assert "&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt; &amp; &lt;b&gt;bold&lt;/b&gt;" in text
    assert text.count("<script>") == 1  # the page's own sorting script only
    assert DOLLARS in text  # in the table of runs, whole


def test_undefined_means_show_as_na_and_sort_keys_empty(page):
    text = page.read_text()
    row = _row_html(text, "table-idealised", "hfpc")
    assert row.count(">n/a<") == 5  # overshoot, peak force, settling, RMSE, contact losses
    assert row.count('data-sort=""') == 5
    assert "100%" in row  # its failure rate is defined
    good = _row_html(text, "table-idealised", "cfpc")
    assert "n/a" not in good and '<span class="ci">[1.6, 2.4]</span>' in good  # overshoot 2.0 [1.6, 2.4]
    assert ">1=<" in _row_html(text, "table-ur5e", "cfpc")  # a tie is marked


def test_recordings_are_linked_with_their_command(page):
    text = page.read_text()
    assert f'<a href="{RRD}">seed0.rrd</a>' in text
    assert f"cfpc-bench view {RRD}" in text
    assert f'<a href="{ABS_RRD}">seed0.rrd</a>' in text and f"cfpc-bench view {ABS_RRD}" in text
    assert str(page.parent) not in text  # the page does not depend on where its folder is
    assert f"{MISSING_RRD} (not found)" in text and f'href="{MISSING_RRD}"' not in text


def test_heatmap_writes_the_cause_in_failed_cells():
    from cfpc_mj.viz.leaderboard_page import _Board

    fig = heatmap_figure(_Board(make_board()), "mine")
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    causes = [" ".join(t.split()) for t in texts if "force above" in t]  # wrapped in the cell
    assert causes == [r"force above \$3 f_d\$ for 0.1 s"]  # slope, seed 1, idealised
    assert texts.count("ok") == 7


def test_markdown_has_a_table_per_world_with_intervals():
    md = write_markdown(make_board())
    assert md.count("| Rank | Controller | Failure rate | Overshoot (%) | Settling time (s) | RMSE |") == 2
    assert "## Idealised world" in md and "## UR5e world" in md
    assert "| 1 | CFPC | 0% [0%, 30%] | 2 [1.6, 2.4] | 0.3 [0.24, 0.36] | 0.05 [0.04, 0.06] |" in md
    assert "| 3 | HFPC | 100% [70%, 100%] | n/a | n/a | n/a |" in md
    assert "| 1= | My law (candidate) |" in md


def test_a_board_of_another_format_version_is_refused(tmp_path):
    data = copy.deepcopy(make_board())
    data["version"] = 2
    with pytest.raises(LeaderboardDataError, match="format version 2"):
        write_page(data, tmp_path)
    assert not (tmp_path / "index.html").exists()


# --------------------------------------------------------------------------------------------------
# In a real browser
# --------------------------------------------------------------------------------------------------
def _chromium() -> str | None:
    env = os.environ.get("CFPC_CHROMIUM")
    if env:
        return env if Path(env).is_file() else None
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        if path := shutil.which(name):
            return path
    return None


def _missing(why: str):
    """Skip without a browser, except where one is required (CI sets CFPC_REQUIRE_BROWSER=1: a browser
    test that silently skips there would be a test that cannot fail)."""
    if os.environ.get("CFPC_REQUIRE_BROWSER") == "1":
        pytest.fail(f"CFPC_REQUIRE_BROWSER=1 but {why}")
    pytest.skip(why)


@pytest.fixture(scope="module")
def browser():
    try:
        from playwright import sync_api
    except ImportError:
        _missing("playwright is not installed (pip install 'cfpc-bench[browser]'): no browser test")
    exe = _chromium()
    if exe is None:
        _missing("no Chromium binary (apt-get install chromium, or set CFPC_CHROMIUM): no browser test")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=exe, headless=True)
        try:
            yield b
        finally:
            b.close()


def _order(pg, world: str) -> list[str]:
    return pg.eval_on_selector_all(f"#table-{world} tbody tr", "rows => rows.map(r => r.dataset.controller)")


def test_the_page_in_chromium(page, browser, tmp_path):
    pg = browser.new_page(viewport={"width": 1280, "height": 900})
    errors: list[str] = []
    pg.on("console", lambda m: errors.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
    pg.on("pageerror", lambda exc: errors.append(f"page error: {exc}"))
    pg.on("requestfailed", lambda r: errors.append(f"request failed: {r.url} {r.failure}"))
    pg.goto(page.resolve().as_uri())
    pg.wait_for_load_state("load")

    # every image decoded
    images = pg.eval_on_selector_all("img", "ims => ims.map(i => [i.getAttribute('src'), i.complete, i.naturalWidth])")
    assert len(images) == 5
    assert all(complete and width > 0 for _, complete, width in images), images

    # every link and source: a fragment names an element of the page, a relative path an existing file
    refs = pg.eval_on_selector_all("[href], [src]",
                                   "els => els.map(e => e.getAttribute('href') ?? e.getAttribute('src'))")
    assert refs
    for ref in refs:
        parts = urlsplit(ref)
        if ref.startswith("#"):
            assert pg.locator(f"[id='{ref[1:]}']").count() == 1, ref
        elif parts.scheme == "data":
            continue
        else:
            assert not parts.scheme and not parts.netloc, f"{ref}: the page must not leave the file system"
            assert (page.parent / unquote(parts.path)).is_file(), f"{ref} does not resolve to a file"

    # the description with a script tag is shown as text
    assert EVIL in pg.inner_text("#ctrl-cfpc .desc")

    # the page as a person sees it, every run listed (the details opened): kept at $CFPC_PAGE_SCREENSHOT
    pg.eval_on_selector_all("details", "ds => ds.forEach(d => { d.open = true; })")
    assert pg.locator(f"a[href='{RRD}']").is_visible()
    shot = Path(os.environ.get("CFPC_PAGE_SCREENSHOT") or tmp_path / "page.png")
    pg.screenshot(path=str(shot), full_page=True)
    assert shot.stat().st_size > 10_000

    # sorting: by overshoot ascending, n/a last; again: descending, n/a still last; by rank back
    assert _order(pg, "idealised") == ["cfpc", "mine", "hfpc"]
    header = pg.locator("#table-idealised thead th", has_text="Overshoot")
    header.click()
    assert _order(pg, "idealised") == ["mine", "cfpc", "hfpc"]
    assert header.get_attribute("aria-sort") == "ascending"
    header.click()
    assert _order(pg, "idealised") == ["cfpc", "mine", "hfpc"]
    assert header.get_attribute("aria-sort") == "descending"
    pg.locator("#table-idealised thead th", has_text="Controller").click()
    assert _order(pg, "idealised") == ["cfpc", "hfpc", "mine"]
    rank = pg.locator("#table-idealised thead th", has_text="Rank")
    rank.click()  # the page starts sorted by rank ascending: a first click on another column, then rank asc
    assert _order(pg, "idealised") == ["cfpc", "mine", "hfpc"]
    rank.click()
    assert _order(pg, "idealised") == ["hfpc", "mine", "cfpc"]
    assert _order(pg, "ur5e") == ["cfpc", "mine", "hfpc"]  # the other table is left alone

    assert not errors, errors
    pg.close()
