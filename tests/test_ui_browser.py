"""End to end: the explorer in Debian's headless Chromium, driven by Selenium through Debian's chromedriver.

Like a user with a mouse and a keyboard: the page loads from 127.0.0.1 and connects its websocket; typing a
contradictory constraint row into the Rows field reaches the app and the page shows the live "Feasible set: empty"
verdict; a gait file uploaded through the page's file input is read (a malformed one is answered on the page); in
the Jobs tab (Mantine tabs switch on real mouse events only) a small surrogate job is started on ref3 with the real
job engine, seen finished, and "Export gait JSON" makes the browser download a valid gait file; a reload shows the
same job. Then a fluid job with the smallest budget (coarse grid, one period, one update of two candidates) is
started from the form, its card shows the evaluation in flight and the frames arrive (the latest vorticity frame is
drawn under the swimmer), it is cancelled from the page, and its recording holds the flow of the evaluation in
flight with every image placed where its level was. The animation is off (the browser renders in software; the
animation itself is tested through the handles in test_ui.py). Skipped when chromium or chromedriver is missing.
"""
from __future__ import annotations

import time
from pathlib import Path

import pytest
from support import HAVE_BROWSER, assert_flow_lines_up, button, chromium, choose, click, field, folder, free_port, page_text, tab, type_over, wait_text, \
    wait_until

pytestmark = pytest.mark.skipif(not HAVE_BROWSER, reason="needs Debian's chromium and chromedriver "
                                "(apt-get install chromium chromium-driver)")
viser = pytest.importorskip("viser", reason="the web UI needs viser")
pytest.importorskip("selenium", reason="the browser tests need selenium (pip install -e '.[test]')")

JOB_TIMEOUT_S = 150.0     # a 2-update surrogate job takes 10-20 s (process start-up and imports dominate)


@pytest.fixture
def downloads(tmp_path):
    path = tmp_path / "downloads"
    path.mkdir()
    return path


@pytest.fixture
def browser(downloads):
    driver = chromium(downloads=downloads)
    yield driver
    driver.quit()


def test_explorer_in_headless_chromium(browser, downloads, tmp_path):
    from selenium.webdriver.common.by import By

    from swimopt.app.ui import ExplorerApp
    from swimopt.assets import EXAMPLES_DIR
    from swimopt.optim.gaitfile import GaitFile

    t0 = time.monotonic()
    step = lambda what: print(f"[{time.monotonic() - t0:5.1f} s] {what}", flush=True)  # noqa: E731 (shown on failure)
    with ExplorerApp(port=free_port(), workspace=tmp_path / "runs", animate=False) as app:   # the real JobManager
        assert type(app.backend.manager).__module__ == "swimopt.optim.jobs.manager"
        browser.get(app.url)
        assert wait_text(browser, "Start from", 60), "the Study panel never rendered"
        text = page_text(browser)
        for label in ("Links", "Free parameters", "Constraints", "Feasible set", "What to do"):
            assert label in text, label
        assert browser.find_elements(By.TAG_NAME, "canvas"), "no 3D canvas"
        assert wait_until(lambda: bool(app.server.get_clients()), 30), "the page never connected its websocket"
        step("page rendered and connected")

        rows = field(browser, "Rows")
        type_over(browser, rows, "A2 <= A1\nA1 + A2 <= -1")
        assert wait_until(lambda: "A1 + A2 <= -1" in app.state.form.rows, 20), app.state.form.rows
        app.wait_idle()
        assert wait_text(browser, "Feasible set: empty"), "the live check did not reach the page"
        assert wait_text(browser, "has no feasible design"), "the status line did not follow the check"
        type_over(browser, rows, "A2 <= A1")                                  # back to the preset's study
        assert wait_until(lambda: app.state.form.rows == "A2 <= A1", 20), app.state.form.rows
        app.wait_idle()
        assert wait_text(browser, "Feasible set: non-empty"), "the feasible set did not come back"
        step("live check shown")

        # Gait tab: upload a malformed file, then the example, through the page's file input.
        click(browser, tab(browser, "Gait"))
        click(browser, folder(browser, "Import gait JSON"))
        bad = tmp_path / "deep.json"
        bad.write_text("[" * 5000 + "]" * 5000)
        upload = browser.find_element(By.CSS_SELECTOR, "input[type=file]")
        upload.send_keys(str(bad))
        assert wait_until(lambda: "nests JSON too deeply" in app.state.import_text, 20), app.state.import_text
        assert wait_text(browser, "nests JSON too deeply"), "the malformed upload's error is not on the page"
        upload.send_keys(str(EXAMPLES_DIR / "ref3_sample.json"))
        assert wait_until(lambda: app.state.imported is not None, 20), app.state.import_text
        assert wait_text(browser, "ref3_sample.json"), "the uploaded file is not described on the page"
        step("uploads answered")

        # The Jobs tab, a 2-update surrogate job, and the page seeing it finish.
        click(browser, tab(browser, "Jobs"))
        assert wait_until(lambda: tab(browser, "Jobs").get_attribute("aria-selected") == "true", 20), \
            "the Jobs tab did not open on a mouse click"
        assert app.jobs.h.strategy.value == "source"
        type_over(browser, field(browser, "Updates"), "2")
        assert wait_until(lambda: app.jobs.h.updates.value == 2, 20), f"Updates = {app.jobs.h.updates.value}"
        type_over(browser, field(browser, "Name"), "browser-run")
        assert wait_until(lambda: app.jobs.h.name.value == "browser-run", 20), app.jobs.h.name.value
        click(browser, button(browser, "Start"))
        started = app.jobs.h.start_md
        assert wait_until(lambda: "started job" in started.content or "✗" in started.content, 20), \
            "clicking Start did nothing"
        assert "started job" in started.content, started.content
        job_id = started.content.split("`")[1]
        step("job started")
        assert wait_until(lambda: "browser-run — " in page_text(browser), 30), \
            f"the job's card never appeared; the page shows: {page_text(browser)[-800:]!r}"
        finished = wait_text(browser, "browser-run — finished", JOB_TIMEOUT_S)
        info = app.backend.manager.get(job_id)
        assert finished, (f"the page never showed the job finished (engine: {info.status}, {info.error}; log: "
                          f"{(Path(info.out_dir) / 'log.txt').read_text()[-1000:]!r})")
        assert info.status == "finished" and info.spec["updates"] == 2 and info.spec["strategy"] == "source"
        step("job finished on the page")

        click(browser, button(browser, "Export gait JSON"))
        expected = downloads / "browser-run_best.json"
        assert wait_until(expected.exists, 30), \
            f"no download in {downloads}: {sorted(p.name for p in downloads.iterdir())}; " \
            f"status: {app.jobs.cards[job_id].status.content!r}"
        assert wait_until(lambda: expected.read_bytes() == app.state.last_download[1], 10)
        gf = GaitFile.read(expected)
        assert gf.body.n_links == 3 and len(gf.gait.amplitudes) == 2
        assert gf.provenance["preset"] == "ref3" and gf.provenance["fidelity"] == "surrogate"
        assert gf.objective.value(gf.metrics) == pytest.approx(info.best_objective)
        step("downloaded")

        browser.refresh()                                                  # a reload shows the same job
        assert wait_text(browser, "Start from", 60)
        click(browser, tab(browser, "Jobs"))
        assert wait_text(browser, "browser-run — finished"), "the reloaded page lost the job"
        step("reloaded")


FLUID_TIMEOUT_S = 420.0   # job start (imports, Taichi) and the first frames of a coarse evaluation


def test_a_fluid_job_from_the_browser(browser, tmp_path):
    from swimopt.app.ui import ExplorerApp, recording_command
    from swimopt.app.ui_jobs import JobsBackend

    t0 = time.monotonic()
    step = lambda what: print(f"[{time.monotonic() - t0:5.1f} s] {what}", flush=True)  # noqa: E731
    workspace = tmp_path / "runs"
    backend = JobsBackend(workspace, command=recording_command(None))      # as `swimopt serve`: jobs record
    with ExplorerApp(port=free_port(), workspace=workspace, backend=backend, animate=False) as app:
        browser.get(app.url)
        assert wait_text(browser, "Start from", 60), "the page never rendered"
        click(browser, tab(browser, "Jobs"))
        choose(browser, "Strategy", "target")
        assert wait_until(lambda: app.jobs.h.strategy.value == "target", 20)
        # one update of two candidates; 10 periods each, so that the job is still running when it is cancelled
        # (one coarse period takes a few seconds on a quiet machine: a 1-period job can finish before the click)
        for label, value in (("Fluid updates", "1"), ("Periods per evaluation", "10"), ("Population", "2")):
            type_over(browser, field(browser, label), value)
        assert wait_until(lambda: (app.jobs.h.target_updates.value, app.jobs.h.cycles.value,
                                   app.jobs.h.population.value) == (1, 10, 2), 20)
        assert wait_text(browser, "1 updates × 2 candidates = 2 evaluations of 10 periods on coarse")
        click(browser, button(browser, "Start"))
        assert wait_until(lambda: "started job" in app.jobs.h.start_md.content, 20), app.jobs.h.start_md.content
        job_id = app.jobs.h.start_md.content.split("`")[1]
        out = Path(app.backend.get(job_id).out_dir)
        step("fluid job started")
        assert wait_text(browser, "0 of 2 evaluations done, 2 to go", 60), page_text(browser)[-800:]
        shown = wait_text(browser, "evaluation in flight: period 1 of 10", FLUID_TIMEOUT_S)
        assert shown, f"no evaluation in flight on the page; log: {(out / 'log.txt').read_text()[-1500:]!r}"
        count = lambda: sum(len(list(d.glob("[0-9]*.npz"))) for d in (out / "frames").iterdir())  # noqa: E731
        first = count()
        assert wait_until(lambda: count() > first, 120), "the frames stopped coming"      # its progress moves
        assert wait_until(lambda: app.server.scene.get_handle_by_name("/flow/vorticity") is not None, 20), \
            "the latest vorticity frame is not under the swimmer"
        assert wait_text(browser, "s per period"), "no measured seconds per period on the card"
        step("frames arriving")
        assert app.backend.get(job_id).status == "running", "the job ended before it could be cancelled"
        click(browser, button(browser, "Cancel"))
        assert wait_until(lambda: app.backend.get(job_id).status == "cancelled", 60), app.backend.get(job_id).status
        assert wait_text(browser, "— cancelled", 30)
        step("cancelled")
    rrd = out / "recording.rrd"

    def live_frames() -> int:       # the job process flushes its recording as it exits, after its status changed
        try:
            return assert_flow_lines_up(rrd, "/live/candidate0/")
        except (OSError, ValueError, RuntimeError, AssertionError):
            return 0

    assert wait_until(lambda: live_frames() >= 2, 60, step=1.0), f"{rrd} holds {live_frames()} aligned live frames"
    assert_flow_lines_up(rrd, "/live/candidate0/")                        # every frame's image on its level's box


def test_bench_explorer_measures_the_page_at_rest():
    """`swimopt bench explorer`: the explorer's page loads in the headless browser and the CPU of browser and
    server over the measuring time is reported (a benchmark, not a speed test: no bound is asserted)."""
    from swimopt.app.bench import bench_explorer

    result = bench_explorer(seconds=2.0, settle_s=1.0)
    assert result["page_loaded"] and result["seconds"] >= 2.0
    assert 0.0 <= result["server_cores"] and 0.0 < result["browser_cores"] < 2.5  # the browser drew at least once
