"""The explorer web UI (app.ui) through viser's handle-level API and the HTTP page (the browser: test_ui_browser).

Every test runs a real viser server on 127.0.0.1 (a free port) and the real job engine (optim.jobs.JobManager) on a
tmp workspace: jobs are small surrogate jobs (strategy "source", a few updates) run by their own processes. Widget
values are set programmatically, which fires their callbacks like a browser edit does.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

viser = pytest.importorskip("viser", reason="the web UI needs viser (pip install viser==1.1.1)")

from swimopt.assets import EXAMPLES_DIR  # noqa: E402
from swimopt.app.ui import ExplorerApp, add_serve_command, serve  # noqa: E402
from swimopt.app.ui_jobs import convergence_series, display_exponent, objective_axis_label  # noqa: E402
from support import free_port, wait_until  # noqa: E402
from swimopt.optim.gaitfile import GaitFile  # noqa: E402
from swimopt.optim.jobs import STRATEGIES, JobManager  # noqa: E402
from swimopt.optim.study import load_preset  # noqa: E402
from swimopt.solver.body import BodyConfig  # noqa: E402
from swimopt.solver.gait import GaitConfig  # noqa: E402

EXAMPLE = json.loads((EXAMPLES_DIR / "ref3_sample.json").read_text())
JOB_TIMEOUT_S = 180.0        # a 3-update surrogate job takes 10-20 s, mostly process start-up (torch import)


def log_of(app, job_id) -> str:
    info = app.backend.manager.get(job_id)
    try:
        return f"{info.status} ({info.error}); log: " + (Path(info.out_dir) / "log.txt").read_text()[-1500:]
    except OSError:
        return f"{info.status} ({info.error})"


def gait_dict(gf: GaitFile) -> dict:
    """A gait file's content without its export date."""
    d = gf.to_dict()
    d["provenance"] = {k: v for k, v in d.get("provenance", {}).items() if k != "date"}
    return d


def poll_until_done(app, job_id, timeout=JOB_TIMEOUT_S):
    """Poll the manager (as the UI's thread does every second) until the job has stopped; its last row."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        app.poll_jobs()
        if job_id in app.state.jobs and app.state.jobs[job_id].status != "running":
            app.poll_jobs()                            # the poll after the status change fetches the last events
            return app.state.jobs[job_id]
        time.sleep(0.3)
    pytest.fail(f"job {job_id} still running after {timeout:g} s: {log_of(app, job_id)}")


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    ui = ExplorerApp(port=free_port(), workspace=tmp_path_factory.mktemp("ws"), poll_s=0)   # tests poll themselves
    yield ui
    for row in ui.backend.list():
        if row.status == "running":
            ui.backend.cancel(row.id)
    ui.stop()


@pytest.fixture(scope="module", autouse=True)
def small_job(app):
    """A 3-update surrogate job on testA started with the New-job form at the module's start, so it runs while the
    panel tests do (the job tests wait for it)."""
    h = app.jobs.h
    app.load_source("testA")
    app.wait_idle()
    h.strategy.value = "ctl"              # alpha_c and the grid only show for the strategies that use them
    h.alpha_c.value = 0.25
    h.grid.value = app.backend.grids[-1]
    h.strategy.value = "source"
    h.population.value = 4
    h.updates.value = 3
    h.seed.value = 1
    h.name.value = "my run"
    h.start.value = True                  # click
    started = h.start_md.content
    assert "started job" in started, started
    h.name.value = ""
    return started.split("`")[1]


@pytest.fixture
def ui(app):
    app.load_source("ref3")
    app.wait_idle()
    return app


# ---- server, page, CLI ---------------------------------------------------------------------------------------
def test_page_is_served_on_localhost(ui):
    import requests

    assert ui.server.get_host() == "127.0.0.1" and ui.port == ui.server.get_port()
    assert ui.url == f"http://127.0.0.1:{ui.port}"
    page = requests.get(ui.url, timeout=10)
    assert page.status_code == 200 and "<html" in page.text.lower()


def test_busy_port_gives_the_next_one_and_the_real_url(tmp_path, capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        app = serve("127.0.0.1", port, tmp_path, block=False, rerun=False)
        try:
            assert app.port != port and app.viewer is None and not hasattr(app.jobs, "rerun_md")
            out = capsys.readouterr().out
            assert f"http://127.0.0.1:{app.port}" in out and f"port {port} was busy" in out
            assert "rerun viewer" not in out
        finally:
            app.stop()


def test_serve_command_defaults():
    parser = argparse.ArgumentParser(prog="swimopt")
    add_serve_command(parser.add_subparsers())
    args = parser.parse_args(["serve"])
    assert (args.host, args.port, args.workspace) == ("127.0.0.1", 8080, "runs")
    args = parser.parse_args(["serve", "--host", "0.0.0.0", "--port", "9000", "--workspace", "w"])
    assert (args.host, args.port, args.workspace, args.handler.__name__) == ("0.0.0.0", 9000, "w", "cmd_serve")


def _serve_process(tmp_path, *args):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "swimopt.app.cli", "serve", "--port", str(free_port()),
                             "--workspace", str(tmp_path / "ws"), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    lines = []
    end = time.monotonic() + 120
    while time.monotonic() < end and not any(l.startswith("rerun viewer:") for l in lines):
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
    return proc, lines


def test_sigterm_to_serve_stops_the_rerun_viewer_too(tmp_path):
    from urllib.parse import urlparse

    from swimopt.app.recording import _listening

    proc, lines = _serve_process(tmp_path)
    try:
        viewer = next(l for l in lines if l.startswith("rerun viewer:")).split()[-1]
        web_port = urlparse(viewer).port
        assert _listening("127.0.0.1", web_port)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 0
        assert wait_until(lambda: not _listening("127.0.0.1", web_port), timeout=20), "the viewer still listens"
    finally:
        if proc.poll() is None:
            proc.kill()


def test_serve_on_every_interface_warns_and_prints_urls_a_remote_browser_opens(tmp_path):
    from swimopt.app.ui import reachable_address

    proc, lines = _serve_process(tmp_path, "--host", "0.0.0.0")
    try:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        err = proc.stderr.read()
        assert "warning: --host 0.0.0.0 listens on every network interface" in err
        text = "".join(lines)
        assert "0.0.0.0" not in text.split("rerun viewer:")[1]
        address = reachable_address()
        if address is None:
            assert "no network address of this machine" in err
        else:
            assert f"http://{address}:" in text and f"rerun%2Bhttp%3A%2F%2F{address}" in text
    finally:
        if proc.poll() is None:
            proc.kill()


# ---- study panel -------------------------------------------------------------------------------------------
def test_presets_fill_the_form(ui):
    ui.study.h.source.value = "var3"
    ui.wait_idle()
    st = ui.state
    assert st.form.free_names == ["A1", "A2", "phi2", "L1", "L3"]
    assert st.validation.ok and ui.study.h.derived.value == "L2 = 3 - L1 - L3"
    assert ui.study.h.params["L1"].free.value and not ui.study.h.params["L2"].free.value and ui.study.h.params["phi2"].bounds.value == "-2*pi, 0"
    assert "36 vertices" in ui.study.h.check.content and "dimension 5 of 5" in ui.study.h.check.content
    assert "L1" in ui.gait.h.sliders and "L2" not in ui.gait.h.sliders


def test_a_published_optimum_starts_the_study_with_its_gait_and_metrics(ui, tmp_path, monkeypatch):
    """"Start from: optimum: NAME" (a shipped optimum of the paper's studies): its preset, its objective, its gait in
    the preview and the shipped file shown as the imported gait, ready to re-evaluate."""
    from swimopt.app.ui_model import source_options
    from swimopt.optim import paper_studies
    from swimopt.optim.jobs import JobSpec, export_gait, run_job

    monkeypatch.setattr(paper_studies, "STUDIES_DIR", tmp_path / "studies")
    assert not any(o.startswith("optimum: ") for o in source_options())  # nothing shipped: nothing offered
    run_job(JobSpec(study=load_preset("ref3").with_objective("speed"), strategy="source", updates=3),
            tmp_path / "ws" / "ref3-speed")
    (tmp_path / "studies").mkdir()
    gf = GaitFile.read(export_gait(tmp_path / "ws" / "ref3-speed").write(tmp_path / "studies" / "ref3-speed.json"))
    assert "optimum: ref3-speed" in source_options()
    ui.study.h.source.options = source_options()   # the page built after the optimum was shipped
    ui.study.h.source.value = "optimum: ref3-speed"
    ui.wait_idle()
    st = ui.state
    assert st.form.objective == "speed" and st.form.free_names == ["A1", "A2", "phi2"]
    assert st.preview.gait.amplitudes == pytest.approx(gf.gait.amplitudes)
    assert st.preview.gait.phases == pytest.approx(gf.gait.phases)
    assert st.imported == gf and "ref3-speed.json" in ui.gait.h.import_md.content
    assert not ui.gait.h.import_eval.disabled
    _opens_its_recording(ui, tmp_path)
    ui.load_source("ref3")
    ui.wait_idle()
    assert not ui.study.h.recording.visible  # a preset has no recording to open


def _opens_its_recording(ui, tmp_path):
    """"Open its recording in Rerun": without a recording, the command that makes one; with one made into the
    workspace or shipped (which comes first) but no viewer, how to open the file; with a viewer, the recording sent
    to it whole."""
    from swimopt.optim.paper_studies import get_study
    from tests.support import SavingGrpcServer
    from tests.test_recording import _evaluation_recording

    study, h = get_study("ref3-speed"), ui.study.h
    assert h.recording.visible and not h.recording_md.visible
    h.recording.value = True  # click
    made = ui.workspace / "recordings" / "ref3-speed.rrd"
    assert h.recording_md.visible and f"swimopt evaluate --study ref3-speed --fidelity paper --record {made} " \
        "--record-last 1" in h.recording_md.content
    viewer, ui.viewer = ui.viewer, None
    _evaluation_recording(made)
    assert f"rerun {made}" in ui.study.open_recording()
    _evaluation_recording(study.recording_path)      # shipped beside the gait file
    assert f"rerun {study.recording_path}" in ui.study.open_recording()
    with SavingGrpcServer(tmp_path / "viewer.rrd") as server:
        ui.viewer = server
        assert "In the [Rerun viewer]" in ui.study.open_recording()
        assert server.received() and server.recording_ids == ["optimum-ref3-speed"]
    ui.viewer = viewer


def test_constraint_rows_are_checked_live(ui):
    ui.study.h.rows.value = "A2 - A1 <= 0\nA1 + A2 <= -1"
    ui.wait_idle()
    assert "empty" in ui.study.h.check.content and ui.state.check.info["empty"]
    ui.study.h.rows.value = "A2 <= A1\nA1 <= A2"
    ui.wait_idle()
    assert "flatter" in ui.study.h.check.content
    ui.study.h.rows.value = "A2 <= A1\nA1 ** 2 <= 1"
    ui.wait_idle()
    assert ui.study.h.rows_err.visible and "constraints.rows[1]" in ui.study.h.rows_err.content
    assert "not valid" in ui.study.h.status.content
    ui.study.h.rows.value = "A2 <= A1"
    ui.wait_idle()
    assert not ui.study.h.rows_err.visible and "6 vertices" in ui.study.h.check.content
    assert "valid** ✓" in ui.study.h.status.content


def test_field_errors_are_shown_next_to_the_field(ui):
    ui.study.h.minor.value = -0.2
    assert ui.study.h.body_err.visible and "body.minor_axis = -0.2: must be >= 1e-06" in ui.study.h.body_err.content
    ui.study.h.minor.value = 0.1
    assert not ui.study.h.body_err.visible
    ui.study.h.params["A1"].bounds.value = "0, one"
    ui.wait_idle()
    assert ui.study.h.params["A1"].error.visible and "A1" in ui.study.h.params["A1"].error.content
    ui.study.h.params["A1"].bounds.value = "0, 1"
    ui.study.h.objective.value = "speed"
    assert ui.study.h.w_target.visible
    ui.study.h.w_target.value = 0.0
    assert ui.study.h.objective_err.visible and "w_target" in ui.study.h.objective_err.content
    ui.study.h.w_target.value = 24.0
    ui.study.h.derived.value = "L2 ="
    assert ui.study.h.derived_err.visible and "derived[0]" in ui.study.h.derived_err.content


def test_scratch_links_and_lengths(ui):
    ui.study.h.source.value = "scratch"
    ui.study.h.links.value = 5
    ui.wait_idle()
    assert ui.state.form.n_links == 5 and len(ui.study.h.lengths) == 5
    assert [k for k in ui.gait.h.sliders if k.startswith("A")] == [f"A{i}" for i in range(1, 5)]
    ui.study.h.total.value = 4.0
    assert ui.state.preview.body.major_axes == pytest.approx((0.8,) * 5)
    ui.study.h.equal.value = False
    ui.study.h.lengths[0].value = 1.2
    assert ui.state.preview.body.major_axes[0] == pytest.approx(1.2)
    ui.study.h.params["L1"].free.value = True
    assert "L1" in ui.gait.h.sliders
    ui.gait.h.sliders["L1"].value = 0.9
    assert ui.state.preview.body.major_axes[0] == pytest.approx(0.9)
    ui.study.h.links.value = 12                      # out of range: an error, the form keeps 5 links
    assert ui.state.form.n_links == 5 and "body.links" in ui.study.h.body_err.content
    ui.study.h.links.value = 2
    ui.wait_idle()
    assert ui.state.form.n_links == 2 and "A2" not in ui.gait.h.sliders and len(ui.study.h.lengths) == 2
    assert ui.server.scene.get_handle_by_name("/swimmer/link2") is None


def test_a_study_from_scratch_is_named_as_such(ui):
    ui.study.h.links.value = 5                       # from ref3: five links make it a study from scratch
    ui.wait_idle()
    assert ui.study.h.source.value == "scratch" and ui.state.validation.study.name == "scratch"
    assert "Study `scratch`" in ui.study.h.status.content and "ref3" not in ui.study.h.status.content
    ui.study.h.equal.value = False
    ui.study.h.lengths[0].value = 0.2                # links of 0.2 + 4 x 1: the total follows
    assert ui.study.h.total.value == pytest.approx(0.2 + 4 * 1.0) and ui.study.h.total.disabled
    job_id = ui.backend.start(ui.state.validation.study, updates=1, name=None)
    try:
        assert job_id.startswith("scratch-") and ui.backend.get(job_id).spec["study"]["name"] == "scratch"
    finally:
        ui.backend.cancel(job_id)
        assert wait_until(lambda: ui.backend.get(job_id).status != "running", timeout=60), log_of(ui, job_id)


def test_the_view_is_a_top_down_2d_view_with_hinges(ui):
    cam = ui.server.initial_camera
    look = np.asarray(cam.look_at) - np.asarray(cam.position)
    assert np.allclose(look[:2], 0.0) and look[2] < 0                # straight down the z axis
    assert cam.fov < math.radians(10) and np.allclose(cam.up, (0, 1, 0))   # no visible perspective, +y up
    body = ui.state.preview.body
    for i in range(body.n_links - 1):                                # a hinge in the middle of each gap
        hinge = ui.server.scene.get_handle_by_name(f"/swimmer/link{i}/hinge")
        assert hinge is not None and np.allclose(hinge.position[:2], (-(body.a[i] + body.e), 0.0))
    assert ui.server.scene.get_handle_by_name(f"/swimmer/link{body.n_links - 1}/hinge") is None
    assert "What to do" in ui.guide.content


def test_nothing_is_drawn_while_paused(ui):
    ui.gait.h.play.value = False
    time.sleep(0.2)
    frames = ui.scene.frames_drawn
    time.sleep(0.5)                                                   # 12 animation ticks
    assert ui.scene.frames_drawn == frames
    ui.gait.h.play.value = True
    assert wait_until(lambda: ui.scene.frames_drawn > frames + 3, timeout=5)


# ---- preview -------------------------------------------------------------------------------------------------
def test_sliders_drive_the_surrogate_metrics(ui):
    ui.gait.h.sliders["A1"].value = 0.9
    ui.gait.h.sliders["phi2"].value = -2.2
    from swimopt.solver.surrogate import SurrogateEnvironment

    expected = SurrogateEnvironment().evaluate([(BodyConfig(), GaitConfig((0.9, 0.4), (0.0, -2.2)))])[0]
    assert ui.state.form.amplitudes == [0.9, 0.4]
    assert ui.state.preview.record["speed"] == pytest.approx(expected["speed"], rel=1e-12)
    assert f"{expected['speed']:.5g}" in ui.gait.h.metrics.content
    assert f"{expected['efficiency']:.5g}" in ui.gait.h.metrics.content
    ui.gait.h.sliders["A2"].value = 0.95                 # A2 > A1 = 0.9 leaves the feasible set
    assert "inside the study's constraints: **no**" in ui.gait.h.metrics.content


def test_scene_nodes_exist_and_move(ui):
    scene = ui.server.scene
    for path in ("/swimmer/link0", "/swimmer/link0/outline", "/swimmer/link2/fill", "/swimmer/path",
                 "/swimmer/centroid", "/grid"):
        assert scene.get_handle_by_name(path) is not None, path
    tail = scene.get_handle_by_name("/swimmer/link2")
    ui.gait.h.play.value = True
    before, frames = np.array(tail.position), ui.scene.frames_drawn
    assert wait_until(lambda: ui.scene.frames_drawn > frames + 3, timeout=5)
    assert not np.allclose(np.array(tail.position), before)
    assert np.array(tail.position)[2] == 0.0                       # the swimmer lives in the z = 0 plane
    path = scene.get_handle_by_name("/swimmer/path").points
    assert np.allclose(path[0, 0, :2], 0.0) and np.allclose(path[:, :, 2], 0.0)


def test_the_grid_marks_every_half_chord(ui):
    """The grid under the swimmer is the scale of the view: a line every 0.5 (2a), darker every 1, over [-10, 10]."""
    scene = ui.server.scene
    at = {}
    for name in ("cells", "sections"):
        pts = np.asarray(scene.get_handle_by_name(f"/grid/{name}").points)
        vertical = pts[np.isclose(pts[:, 0, 0], pts[:, 1, 0])]
        horizontal = pts[np.isclose(pts[:, 0, 1], pts[:, 1, 1])]
        assert len(vertical) + len(horizontal) == len(pts) and np.allclose(pts[:, :, 2], 0.0)
        at[name] = sorted(round(float(v), 4) for v in vertical[:, 0, 0])
        assert at[name] == sorted(round(float(v), 4) for v in horizontal[:, 0, 1])
    assert at["sections"] == [float(v) for v in np.arange(-10.0, 10.5, 1.0)]
    assert at["cells"] == [float(v) for v in np.arange(-9.5, 10.0, 1.0)]


def test_paused_time_slider_places_the_links(ui):
    ui.gait.h.play.value = False
    time.sleep(0.1)
    ui.gait.h.t_over_T.value = 0.5
    sim = ui.state.sim
    k = (len(sim["poses"]) - 1) // 2
    head = ui.server.scene.get_handle_by_name("/swimmer/link0")
    assert np.allclose(np.array(head.position)[:2], sim["poses"][k, 0, :2], atol=1e-6)
    th = sim["poses"][k, 0, 2]
    assert np.allclose(head.wxyz, (math.cos(th / 2), 0, 0, math.sin(th / 2)), atol=1e-6)
    ui.gait.h.play.value = True


def test_body_change_redraws_outlines(ui):
    outline = ui.server.scene.get_handle_by_name("/swimmer/link0/outline")
    span = np.ptp(outline.points[:, 0, 0])
    ui.study.h.total.value = 4.5                       # 2a = 1.5 per link
    outline = ui.server.scene.get_handle_by_name("/swimmer/link0/outline")
    assert np.ptp(outline.points[:, 0, 0]) == pytest.approx(1.5 * span, rel=1e-3)


# ---- gait import ----------------------------------------------------------------------------------------------
def test_import_valid_gait_previews_and_reevaluates(ui):
    data = dict(EXAMPLE)
    gf = ui.gait.import_gait_bytes("sample.json", json.dumps(data).encode())
    assert gf is not None and not ui.gait.h.import_preview.disabled
    assert "3 links" in ui.gait.h.import_md.content
    ui.gait.h.import_preview.value = True             # click
    assert ui.state.form.amplitudes == list(gf.gait.amplitudes)
    ui.gait.h.import_eval.value = True
    assert "surrogate now" in ui.gait.h.import_eval_md.content
    assert "work W (1/2 rho U_ref^2 (2a)^2)" in ui.gait.h.import_eval_md.content    # every W with its unit


def test_import_invalid_gait_shows_the_field(ui):
    bad = json.loads(json.dumps(EXAMPLE))
    bad["gait"]["amplitudes"][1] = 4
    assert ui.gait.import_gait_bytes("bad.json", json.dumps(bad).encode()) is None
    assert "gait.amplitudes[1]" in ui.gait.h.import_md.content and ui.gait.h.import_preview.disabled
    assert ui.gait.import_gait_bytes("x.json", b"{not json") is None
    assert "not valid JSON" in ui.gait.h.import_md.content


@pytest.mark.parametrize("content, expected", [
    (b"[" * 5000 + b"]" * 5000, "nests JSON too deeply"),
    (b'{"schema": ' + b"9" * 5000 + b"}", "integer too long"),
    (b"\xff\xfe{}", "not UTF-8"),
])
def test_a_malformed_upload_is_a_clear_error(ui, content, expected):
    before = list(ui.widgets.messages)
    assert ui.gait.import_gait_bytes("bad.json", content) is None
    assert expected in ui.gait.h.import_md.content and "bad.json" in ui.gait.h.import_md.content
    assert ui.gait.h.import_preview.disabled and ui.widgets.messages == before     # nothing raised or logged


def test_a_huge_number_in_a_gait_field_is_a_clear_error(ui):
    bad = json.loads(json.dumps(EXAMPLE))
    bad["gait"]["frequency"] = 10 ** 400
    assert ui.gait.import_gait_bytes("huge.json", json.dumps(bad).encode()) is None
    assert "✗" in ui.gait.h.import_md.content and "Traceback" not in ui.gait.h.import_md.content


# ---- jobs panel, on the real job engine ------------------------------------------------------------------------
def test_the_backend_is_the_real_job_manager(ui):
    assert isinstance(ui.backend.manager, JobManager)
    assert ui.backend.manager.workspace == ui.workspace.resolve()
    assert ui.jobs.h.strategy.options == STRATEGIES and ui.jobs.h.grid.options == ui.backend.grids


def test_new_job_form_follows_the_strategy_and_backend(ui):
    h = ui.jobs.h
    h.strategy.value = "ctl"
    assert h.alpha_c.visible and h.grid.visible and "transfer" in h.strategy_md.content
    assert h.updates.visible and h.target_updates.visible and h.cycles.visible
    h.strategy.value = "target"                  # the fluid budget only
    assert not h.updates.visible and h.target_updates.visible and h.cycles.visible and h.grid.visible
    h.target_updates.value, h.population.value, h.cycles.value = 2, 3, 4
    assert "2 updates × 3 candidates = 6 evaluations of 4 periods" in h.budget_md.content
    assert h.until_periodic.visible and "once periodic" not in h.budget_md.content
    h.until_periodic.value = 0.02
    assert "(fewer once periodic to 0.02)" in h.budget_md.content
    job_id = ui.start_job()                             # the fluid budget reaches the job spec
    assert job_id is not None, h.start_md.content
    ui.backend.cancel(job_id)
    spec = ui.backend.get(job_id).spec
    assert (spec["strategy"], spec["target_updates"], spec["population"], spec["study"]["case"]["cycles"],
            spec["until_periodic"]["tol"]) == ("target", 2, 3, 4, 0.02)
    assert wait_until(lambda: ui.backend.get(job_id).status != "running", timeout=60), log_of(ui, job_id)
    h.target_updates.value, h.population.value, h.cycles.value, h.until_periodic.value = 60, 0, 30, 0.0
    h.strategy.value = "source"
    assert not h.alpha_c.visible and not h.grid.visible and "surrogate only" in h.strategy_md.content
    assert not h.target_updates.visible and not h.cycles.visible and not h.until_periodic.visible
    assert h.budget_md.content == ""
    h.backend.value = "ray"
    assert h.address.visible
    h.backend.value = "local"
    assert not h.address.visible


def test_start_passes_the_options_to_the_job_spec(ui, small_job):
    spec = ui.backend.manager.get(small_job).spec            # JobSpec.to_dict() of the created job
    assert {k: spec[k] for k in ("strategy", "alpha_c", "target_grid", "population", "seed", "updates", "backend",
                                 "address", "name")} == \
        {"strategy": "source", "alpha_c": 0.25, "target_grid": ui.backend.grids[-1], "population": 4, "seed": 1,
         "updates": 3, "backend": "local", "address": None, "name": "my run"}
    assert spec["study"]["name"] == "testA" and list(spec["study"]["parameters"]) == ["A1", "A2"]
    # the Ray options and population 0 (= the preset's parallel_envs); the job is stopped at once
    h = ui.jobs.h
    ui.study.h.source.value = "testA"
    h.backend.value, h.address.value, h.population.value = "ray", "auto", 0
    h.name.value = "ray run"
    try:
        job_id = ui.start_job()
    finally:
        h.backend.value, h.address.value, h.name.value = "local", "", ""
    assert job_id is not None, h.start_md.content
    ui.backend.cancel(job_id)
    spec = ui.backend.manager.get(job_id).spec
    assert (spec["backend"], spec["address"], spec["population"], spec["name"]) == ("ray", "auto", None, "ray run")
    assert wait_until(lambda: ui.backend.get(job_id).status != "running", timeout=60), log_of(ui, job_id)


def test_polling_shows_progress_summary_and_plot(ui, small_job):
    row = poll_until_done(ui, small_job)
    assert row.status == "finished", log_of(ui, small_job)
    info, view = ui.backend.manager.get(small_job), ui.jobs.cards[small_job]
    assert view.progress.value == pytest.approx(100.0) and not view.progress.animated
    assert view.folder.label == "my run — finished" and view.cancel.disabled
    assert "**finished**" in view.summary.content and "strategy source, seed 1" in view.summary.content
    assert f"best objective: **{info.best_objective:.5g}**" in view.summary.content
    assert f"surrogate: {info.evaluations['surrogate']}" in view.summary.content
    updates = [e for e in ui.backend.manager.history(small_job) if e["type"] == "update"]
    assert 1 <= len(updates) <= 3
    x, best, mean, failed = view.plot.data
    assert list(x) == list(range(1, len(updates) + 1))              # updates count from 1, in whole numbers
    scale = 10.0 ** view.exponent                                    # shown x 10^k, and the axis says so
    best, mean = best / scale, mean / scale
    assert list(best) == pytest.approx([e["best_objective"] for e in updates])
    evaluations = [e for e in ui.backend.manager.history(small_job) if e["type"] == "evaluation"]
    first = [e["objective"] for e in evaluations if e["update"] == 1]
    assert mean[0] == pytest.approx(np.mean([v for v in first if v is not None]))
    assert failed[0] == sum(v is None for v in first)
    assert best[-1] == pytest.approx(info.best_objective)
    axes = {a["label"] for a in view.plot.axes}
    assert {"policy update", objective_axis_label(view.exponent), "failed"} <= axes


def test_history_is_fetched_incrementally_and_cancel_stops_the_job(ui):
    job_id = ui.backend.start(load_preset("eq5"), population=8, updates=100000, name="long")   # runs until cancelled
    grew, end = [], time.monotonic() + JOB_TIMEOUT_S
    while len(grew) < 3 and time.monotonic() < end:             # three polls that each brought new events
        before = len(ui.state.histories.get(job_id, []))
        ui.poll_jobs()
        after = len(ui.state.histories.get(job_id, []))
        if after > before:
            grew.append(after)
        assert ui.state.jobs[job_id].status == "running", log_of(ui, job_id)
        time.sleep(0.3)
    assert len(grew) == 3, f"the history did not grow over three polls: {grew}; {log_of(ui, job_id)}"
    hist, view = ui.state.histories[job_id], ui.jobs.cards[job_id]
    assert [e["seq"] for e in hist] == list(range(len(hist)))          # each event once, none missing
    assert view.seq == hist[-1]["seq"]
    assert len(view.plot.data[0]) == sum(e["type"] == "update" for e in hist)
    assert not view.cancel.disabled and view.progress.animated

    view.cancel.value = True                                           # click
    row = poll_until_done(ui, job_id, timeout=60)
    assert row.status == "cancelled" and row.error == "cancelled by the user", log_of(ui, job_id)
    assert view.cancel.disabled and view.folder.label == "long — cancelled" and "cancelled" in view.summary.content
    assert ui.state.histories[job_id] == ui.backend.history(job_id)   # every event, in order, once
    ui.poll_jobs()
    assert ui.state.histories[job_id] == ui.backend.history(job_id)   # a stopped job is not fetched again


def test_export_best_chosen_and_bad_ids_then_preview(ui, small_job):
    assert poll_until_done(ui, small_job).status == "finished", log_of(ui, small_job)
    manager, view = ui.backend.manager, ui.jobs.cards[small_job]
    view.evaluation.value = ""
    view.export.value = True                                           # click: the best evaluation
    name, content = ui.state.last_download
    assert name == "my_run_best.json" and "exported `my_run_best.json`" in view.status.content
    best = GaitFile.from_dict(json.loads(content))
    assert gait_dict(best) == gait_dict(manager.export(small_job))
    assert best.objective.value(best.metrics) == pytest.approx(manager.get(small_job).best_objective)
    assert (ui.workspace / "exports" / name).read_bytes() == content
    first = next(e for e in manager.history(small_job) if e["type"] == "evaluation" and e["id"] == 0)
    body, gait = load_preset("testA").configs(first["design"])
    view.evaluation.value = "0"
    view.export.value = True                                           # the chosen evaluation
    name, content = ui.state.last_download
    chosen = GaitFile.from_dict(json.loads(content))
    assert name == "my_run_eval0.json" and chosen.body == body
    assert chosen.gait.amplitudes == pytest.approx(gait.amplitudes) and chosen.metrics == first["metrics"]
    view.evaluation.value = "9999"
    view.export.value = True
    assert "must be an evaluation id of this job" in view.status.content and ui.state.last_download[0] == name
    view.evaluation.value = "abc"
    view.export.value = True
    assert "whole number" in view.status.content
    view.evaluation.value = ""
    view.load.value = True                                             # Preview this gait
    assert ui.state.form.amplitudes == pytest.approx(list(best.gait.amplitudes))
    assert ui.state.preview.gait.amplitudes == pytest.approx(best.gait.amplitudes)
    assert "shown in the Gait tab" in view.status.content


def test_start_refuses_an_invalid_study(ui):
    n = len(ui.backend.list())
    ui.study.h.rows.value = "A2 <= A1 +"
    ui.jobs.h.start.value = True
    assert "fix the study first" in ui.jobs.h.start_md.content and "constraints.rows[0]" in ui.jobs.h.start_md.content
    ui.study.h.rows.value = "A2 <= A1\nA1 + A2 <= -1"                  # parses, but nothing satisfies it
    ui.wait_idle()
    assert "no feasible design" in ui.study.h.status.content           # the status line follows the check
    ui.jobs.h.start.value = True
    assert "feasible set is empty" in ui.jobs.h.start_md.content
    ui.study.h.rows.value = "A2 <= A1"
    ui.wait_idle()
    ui.jobs.h.population.value = 1                                      # JobSpec's own check: at least 2
    try:
        ui.jobs.h.start.value = True
    finally:
        ui.jobs.h.population.value = 0
    assert "population = 1: must be from 2" in ui.jobs.h.start_md.content
    assert len(ui.backend.list()) == n


def test_small_objectives_are_plotted_scaled_so_that_their_ticks_read_apart():
    """The plot's numbers keep three decimals: a fluid F_eta of about 0.01 is shown x 1e2 (the axis says so); the
    surrogate's objectives of 0.1 and above are shown as they are."""
    nan = np.nan
    assert display_exponent(np.array([0.0012, 0.0126, nan]), np.array([nan, 0.011])) == 2
    assert display_exponent(np.array([0.05])) == 2 and display_exponent(np.array([0.0009])) == 4
    assert display_exponent(np.array([0.19, -0.5])) == 0 and display_exponent(np.array([nan])) == 0
    for values in (np.array([0.0012, 0.0126]), np.array([0.05, 0.099]), np.array([3e-5, 8e-5])):
        shown = values * 10.0 ** display_exponent(values)
        assert 1.0 <= np.abs(shown).max() < 10.0                      # two significant digits at three decimals
    assert objective_axis_label(0) == "objective" and objective_axis_label(2) == "objective x 1e2"


def test_convergence_series_keeps_failed_evaluations_apart():
    events = [{"type": "evaluation", "objective": 0.2}, {"type": "evaluation", "objective": None},
              {"type": "update", "best_objective": 0.2},
              {"type": "evaluation", "objective": 0.4}, {"type": "evaluation", "objective": 0.6},
              {"type": "update", "best_objective": 0.6}, {"type": "update", "best_objective": None}]
    x, best, mean, failed = convergence_series(events)
    assert list(x) == [1, 2, 3] and list(best[:2]) == [0.2, 0.6] and math.isnan(best[2])
    assert list(mean[:2]) == pytest.approx([0.2, 0.5]) and math.isnan(mean[2])     # no penalty in the mean
    assert list(failed) == [1, 0, 0]


def test_a_restart_shows_the_same_jobs(ui, small_job):
    ui.poll_jobs()
    with ExplorerApp(port=free_port(), workspace=ui.workspace, animate=False, poll_s=0.2) as again:  # a restart
        assert wait_until(lambda: {r.id for r in ui.backend.list()} <= set(again.state.jobs), timeout=20)
        assert again.jobs.cards[small_job].folder.label.startswith("my run — ")


def test_time_left_is_the_remaining_periods_at_the_measured_rate():
    from swimopt.app.ui_jobs import Budget, InFlight

    budget = Budget(evaluations_done=1, evaluations_total=4, cycles=2, seconds_per_period=10.0, workers=2)
    assert budget.seconds_left == pytest.approx(3 * 2 * 10.0 / 2)        # 3 evaluations x 2 periods, 2 at a time
    flight = InFlight(Path("f"), t=1.5 * 66.0, period=66.0, cycles=2, seconds_per_period=12.0, frame={})
    assert flight.period_index == 2
    budget = Budget(1, 4, 2, None, 2, current=flight)                      # no finished evaluation yet
    assert budget.seconds_left == pytest.approx((3 * 2 - 1.5) * 12.0 / 2)


def test_a_flow_frame_lies_under_the_swimmer_on_its_box_and_can_be_hidden(ui):
    from swimopt.app.ui_jobs import InFlight

    box = {"x": [-4.0, 4.0], "y": [-2.0, 6.0]}
    outlines = load_preset("ref3").body.outline(np.array([[0.0, 1.0, 1.5], [0.0, 0.0, 1.5], [0.0, -1.0, 1.5]]))
    frame = {"vorticity": np.zeros((200, 200)), "box": box, "outlines": outlines}
    ui.show_flow(InFlight(Path("frame-0"), 10.0, 66.0, 1, None, frame))
    image = ui.server.scene.get_handle_by_name("/flow/vorticity")
    assert (image.render_width, image.render_height) == (8.0, 8.0)
    assert np.allclose(image.position[:2], (0.0, 2.0)) and image.position[2] < 0     # under the swimmer
    body = ui.server.scene.get_handle_by_name("/flow/body").points
    assert np.allclose(body[:, 0, :2].min(0), outlines.reshape(-1, 2).min(0))          # world coordinates
    ui.gait.h.show_flow.value = False
    assert not ui.scene.flow_root.visible
    ui.gait.h.show_flow.value = True
    ui.gait.h.show_swimmer.value = False
    assert not ui.scene.root.visible and ui.scene.flow_root.visible
    ui.gait.h.show_swimmer.value = True
