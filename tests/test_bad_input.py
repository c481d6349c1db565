"""What a demanding user feeds the command line: broken files (not UTF-8, binary, nested too deeply, truncated, of
the wrong JSON type), absurd numbers, directories and overlong names where files are expected, out-of-range
options. Each is refused with exit code 2 and one line naming the field (never a traceback), and nothing nonsensical
is accepted silently; a non-finite result is never "ok"."""
import json

import pytest

from swimopt.app.cli import main
from swimopt.assets import EXAMPLES_DIR, PRESETS_DIR
from swimopt.optim.jobs import JobSpec, run_job
from swimopt.optim.study import load_preset

GAIT = json.loads((EXAMPLES_DIR / "ref3_sample.json").read_text())
PRESET = json.loads((PRESETS_DIR / "testA.json").read_text())
LONG = "x" * 5000


def refused(capsys, argv, needle):
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("swimopt: error: ") and needle in err, err
    assert len(err) < 600, err  # an overlong value is shortened, not echoed whole


BROKEN = {"utf-16": json.dumps(GAIT).encode("utf-16"), "latin-1": '{"name": "caf\xe9"}'.encode("latin-1"),
          "binary": bytes(range(256)), "deep": b"[" * 3000 + b"]" * 3000, "deep object": b'{"a":' * 3000 + b"1" + b"}" * 3000,
          "truncated": json.dumps(GAIT).encode()[:40], "list": b"[]", "number": b"5", "null": b"null"}


@pytest.mark.parametrize("kind", BROKEN)
@pytest.mark.parametrize("where", ["--gait", "--preset"])
def test_a_broken_gait_or_preset_file_is_one_line(tmp_path, capsys, kind, where):
    path = tmp_path / "input.json"
    path.write_bytes(BROKEN[kind])
    argv = ["evaluate", "--preset", "ref3", "--gait", path] if where == "--gait" else ["evaluate", "--preset", path]
    refused(capsys, argv, str(path))


@pytest.fixture(scope="module")
def job_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("ws") / "job"
    run_job(JobSpec(study=load_preset("testA"), strategy="source", updates=2), out)
    return out


@pytest.mark.parametrize("name,content,needle", [
    ("job.json", BROKEN["utf-16"], "job.json"), ("job.json", b"[]", "job.json"), ("job.json", b'{"strat', "job.json"),
    ("job.json", BROKEN["deep"], "job.json"), ("history.jsonl", bytes(range(256)), "history.jsonl"),
    ("history.jsonl", b'{"id": 0}\n', "history.jsonl line 1"), ("history.jsonl", b"[1, 2]\n", "history.jsonl line 1")])
def test_export_of_a_broken_job_directory_is_one_line(tmp_path, capsys, job_dir, name, content, needle):
    import shutil

    job = tmp_path / "job"
    shutil.copytree(job_dir, job)
    (job / name).write_bytes(content)
    refused(capsys, ["export", job, "--out", tmp_path / "g.json"], needle)


@pytest.mark.parametrize("argv,needle", [
    (["evaluate", "--preset", "ref3", "--gait", "."], "--gait"),
    (["evaluate", "--preset", "ref3", "--gait", LONG], "--gait"),
    (["evaluate", "--preset", "ref3", "--gait", ""], "--gait = '': must name a file"),
    (["evaluate", "--preset", "."], "preset"),
    (["evaluate", "--preset", LONG], "preset"),
    (["evaluate", "--preset", LONG + ".json"], "preset"),
    (["optimize", "--preset", "testA", "--out", LONG + "/job"], "--out"),
    (["jobs", "--workspace", LONG], "--workspace"),
    (["kill", "job", "--workspace", LONG], "--workspace"),
    (["evaluate", "--preset", "ref3", "--set", "A1=" + "9" * 401], "gait.amplitudes[0]"),
    (["evaluate", "--preset", "ref3", "--w-target", "1" + "0" * 400], "w_target"),
    (["evaluate", "--preset", "ref3", "--fidelity", "coarse", "--cycles", "-1"], "--cycles = -1"),
    (["evaluate", "--preset", "ref3", "--fidelity", "coarse", "--cycles", "0"], "--cycles = 0"),
    (["evaluate", "--preset", "ref3", "--fidelity", "coarse", "--frames-per-cycle", "-2", "--record", "r.rrd"],
     "--frames-per-cycle = -2"),
    (["optimize", "--preset", "testA", "--strategy", "target", "--target-grid", "surrogate", "--out", "w/j"],
     "--target-grid = 'surrogate'"),
    (["evaluate", "--preset", "testA", "--fidelity", "coarse", "--record-last", "1"], "--record-last = 1: needs --record"),
    (["evaluate", "--preset", "testA", "--fidelity", "coarse", "--record-last", "0", "--record", "r.rrd"],
     "--record-last = 0"),
    (["evaluate", "--preset", "testA", "--fidelity", "coarse", "--record-last", "1", "--record", "r.rrd",
      "--until-periodic", "0.01"], "--record-last = 1: cannot be combined with --until-periodic"),
    (["optimize", "--preset", "testA", "--strategy", "chain", "--middle-grid", "surrogate", "--target-grid", "default",
      "--out", "w/j"], "--middle-grid = 'surrogate'"),
    (["optimize", "--preset", "testA", "--strategy", "chain", "--middle-grid", "default", "--target-grid", "default",
      "--out", "w/j"], "middle_grid = 'default'"),
    (["optimize", "--preset", "testA", "--strategy", "chain", "--middle-updates", "0", "--target-grid", "default",
      "--out", "w/j"], "middle_updates = 0"),
    (["optimize", "--preset", "testA", "--strategy", "ctl", "--target-patience", "0", "--out", "w/j"],
     "target_patience = 0"),
    (["optimize", "--preset", "testA", "--strategy", "ctl", "--target-patience", "3", "--target-min-gain", "2",
      "--out", "w/j"], "target_min_gain = 2"),
    (["optimize", "--preset", "testA", "--out", "w/j", "--rerun-url", "not a url"], "--rerun-url = 'not a url'"),
    (["optimize", "--preset", "testA", "--out", "w/j", "--start-at", "A1=0.3", "--start-at", "A2=0.6"],
     "start_design = {'A1': 0.3, 'A2': 0.6}: must lie in the study's feasible set (A2 <= A1"),
    (["optimize", "--preset", "testA", "--out", "w/j", "--start-at", "phi2=-1"],
     "--start-at = ['phi2']: is not a free parameter of testA (A1, A2)"),
    (["optimize", "--preset", "testA", "--out", "w/j", "--start-at", "A1"], "--start-at = 'A1': must be NAME=VALUE"),
    (["bench", "surrogate", "--batch", "0"], "--batch = 0"),
    (["bench", "surrogate", "--batch", "-1"], "--batch = -1"),
    (["bench", "surrogate", "--repeat", "0"], "--repeat = 0"),
    (["bench", "transfer", "--seeds", "0"], "--seeds = 0"),
    (["bench", "job", "--updates", "0"], "--updates = 0"),
])
def test_bad_options_are_one_line(tmp_path, capsys, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)
    refused(capsys, argv, needle)
    assert not (tmp_path / "w").exists()


@pytest.mark.parametrize("objectives", [5, None, "speed", [], ["flying"]])
def test_a_preset_with_bad_objectives_is_one_line(tmp_path, capsys, objectives):
    path = tmp_path / "p.json"
    path.write_text(json.dumps({**PRESET, "objectives": objectives}))
    refused(capsys, ["evaluate", "--preset", path], "objectives")


def test_export_refuses_an_empty_or_directory_target_and_leaves_nothing(tmp_path, capsys, job_dir):
    refused(capsys, ["export", job_dir, "--out", ""], "--out = '': must name a file")
    target = tmp_path / "dir"
    target.mkdir()
    refused(capsys, ["export", job_dir, "--out", target], "--out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir"]


@pytest.mark.parametrize("change", [{"gait.frequency": 1e308}, {"body.major_axes[0]": 1e308}, {"body.gap": 1e300},
                                    {"body.density": 1e300}, {"gait.frequency": 1e-300},
                                    {"body.minor_axis": 1e-320}])
def test_a_non_finite_result_is_never_ok(tmp_path, capsys, change):
    ((where, value),) = change.items()
    doc = json.loads(json.dumps(GAIT))
    section, key = where.split(".")
    if key.endswith("]"):
        key, index = key[:-3], int(key[-2])
        doc[section][key][index] = value
    else:
        doc[section][key] = value
    path = tmp_path / "g.json"
    path.write_text(json.dumps(doc))
    for json_flag in (["--json"], []):
        code = main(["evaluate", "--preset", "ref3", "--gait", str(path), *json_flag])
        captured = capsys.readouterr()
        assert "Traceback" not in captured.err
        if code == 2:  # refused as input
            assert len(captured.err.strip().splitlines()) == 1
            continue
        assert code == 1, captured.out
        if json_flag:
            record = json.loads(captured.out)
            assert record["status"] != "ok" and record["reason"]
