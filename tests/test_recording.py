"""A surrogate job's Rerun recording holds the convergence entities, on the update timeline, and no flow; the
viewer binds loopback; a stored evaluation recording (a shipped optimum's) replays into a viewer whole."""
import json
import subprocess
import sys

from swimopt.app.recording import entity_rows, recording_entities


def test_short_job_writes_a_recording_with_the_expected_entities(tmp_path):
    out = tmp_path / "ws" / "rec"
    run = subprocess.run([sys.executable, "-m", "swimopt.app.cli", "optimize", "--preset", "ref3", "--fidelity",
                          "surrogate", "--updates", "30", "--out", str(out), "--record"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    entities = recording_entities(out / "recording.rrd")
    expected = {"/convergence/reward/mean", "/convergence/reward/best", "/convergence/policy/spread",
                "/convergence/policy/alpha", "/convergence/mean/A1", "/convergence/mean/A2", "/convergence/mean/phi2",
                "/design/samples", "/convergence/phase"}
    assert expected <= entities, expected - entities
    assert not any(e.startswith(("/live", "/best")) for e in entities)
    samples = entity_rows(out / "recording.rrd", "/design/samples", index="update")
    assert sorted(samples) == list(range(1, len(samples) + 1)) and len(samples) >= 2   # one per update


def test_an_unreachable_live_viewer_is_a_warning_and_the_recording_file_is_whole(tmp_path):
    """--rerun-url to a port nobody listens on: the job ends normally, says so in one line, keeps its recording."""
    import socket

    with socket.socket() as s:  # a free loopback port, closed again: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "ws" / "rec"
    run = subprocess.run([sys.executable, "-m", "swimopt.app.cli", "optimize", "--preset", "testA", "--fidelity",
                          "surrogate", "--updates", "2", "--out", str(out), "--record",
                          "--rerun-url", f"rerun+http://127.0.0.1:{port}/proxy"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "Traceback" not in run.stderr
    warnings = [line for line in run.stderr.splitlines() if line.startswith("swimopt: warning: the Rerun viewer")]
    assert len(warnings) == 1 and str(out / "recording.rrd") in warnings[0]
    assert "/convergence/reward/best" in recording_entities(out / "recording.rrd")


def test_rerun_viewer_binds_loopback_and_stops_completely(tmp_path):
    import socket

    from swimopt.app.recording import RerunViewer, _listening

    viewer = RerunViewer(tmp_path / "rerun").start()
    try:
        assert viewer.web_url.startswith("http://127.0.0.1:") and "rerun%2Bhttp%3A%2F%2F127.0.0.1" in viewer.web_url
        assert _listening("127.0.0.1", viewer.web_port) and _listening("127.0.0.1", viewer.grpc_port)
        other = [a for a in {i[4][0] for i in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)}
                 if not a.startswith("127.")]
        for address in other:  # not reachable on the machine's network addresses
            assert not _listening(address, viewer.web_port)
    finally:
        viewer.stop()
    assert not _listening("127.0.0.1", viewer.web_port) and not _listening("127.0.0.1", viewer.grpc_port)


def test_evaluate_records_only_the_last_periods(tmp_path):
    """`evaluate --record FILE --record-last 1`: one period of the swimmer (e.g. of a shipped optimum, docs/studies.md)
    instead of every period from rest; the frames are those of the last period, on the t/T timeline."""
    from swimopt.app.recording import TIMELINE, entity_rows

    rrd = tmp_path / "last.rrd"
    run = subprocess.run([sys.executable, "-m", "swimopt.app.cli", "evaluate", "--preset", "testA", "--fidelity",
                          "coarse", "--cycles", "2", "--record", str(rrd), "--record-last", "1", "--frames-per-cycle",
                          "5", "--json"], capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr
    record = json.loads(run.stdout)
    assert record["status"] == "ok" and record["recording"]["frames"] == 5
    t_over_t = sorted(t / 1e9 for t in entity_rows(rrd, "/power/total", index=TIMELINE))
    assert len(t_over_t) == 5 and 1.0 - 1e-6 <= t_over_t[0] and t_over_t[-1] <= 2.0 + 1e-6


def _evaluation_recording(path, frames: int = 3):
    """An evaluation recording of `frames` flow frames (a vortex pair beside a 2-link outline), as `swimopt evaluate
    --record` writes it."""
    import numpy as np

    from swimopt.app.recording import EvaluationRecorder
    from swimopt.solver.case import CaseConfig

    x, y = np.meshgrid(np.linspace(-2, 2, 40), np.linspace(-2, 2, 40), indexing="ij")
    rec = EvaluationRecorder(path, recording_id="evaluate-paper", case=CaseConfig(), period=1.0)
    for k in range(frames):
        w = np.exp(-((x - 0.5) ** 2 + y ** 2) * 4) - np.exp(-((x + 0.5) ** 2 + y ** 2) * 4)
        rec({"t": 0.5 * k, "box": {"x": [-2.0, 2.0], "y": [-2.0, 2.0]}, "vorticity": 0.02 * w * (1 + k),
             "pressure": 1e-4 * w, "outlines": np.zeros((2, 8, 2)) + [[[0.0, -0.5]], [[0.0, 0.5]]],
             "midline": np.array([[0.0, -0.5], [0.0, 0.5]]), "centroid": np.zeros(2),
             "joint_power": np.array([0.1 * k])})
    rec.close()
    return path


def test_a_stored_recording_replays_into_the_viewer_whole(tmp_path):
    """What `replay_recording` sends to a viewer's gRPC server is the stored recording: every entity, every frame's
    values, under the new recording id; a file that is no recording is an error naming it."""
    import pytest
    from rerun.chunk import RrdReader

    from swimopt.app.recording import replay_recording
    from swimopt.solver.errors import ConfigError
    from tests.support import SavingGrpcServer

    stored = _evaluation_recording(tmp_path / "optimum.rrd")
    with SavingGrpcServer(tmp_path / "received.rrd") as server:
        sent = replay_recording(stored, "optimum-ref3-efficiency", stream_url=server.url)
        received = server.received(at_least=sent)
    original = list(RrdReader(str(stored)).stream().collect().stream())
    assert sent == len(original) > 0

    def rows(chunks, entity):
        out = {}
        for chunk in chunks:
            if chunk.entity_path == entity and not chunk.is_static:
                batch = chunk.to_record_batch()
                for name in batch.schema.names:
                    if ":" in name:
                        out.setdefault(name, []).extend(map(str, batch.column(name).to_pylist()))
        return out

    entities = {c.entity_path for c in original}
    assert {c.entity_path for c in received} >= entities and "/power/total" in entities
    for entity in ("/power/total", "/flow/world/vorticity"):
        assert rows(received, entity) == rows(original, entity) != {}
    assert server.recording_ids == ["optimum-ref3-efficiency"]
    (tmp_path / "not.rrd").write_text("not a recording")
    with pytest.raises(ConfigError, match="not.rrd.*is not a readable Rerun recording"):
        replay_recording(tmp_path / "not.rrd", "x", save_to=tmp_path / "out.rrd")
