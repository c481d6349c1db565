"""The command line as a user meets it: subcommands, JSON output, the optimise-export flow, clear errors."""
import json
import re
import subprocess
import sys

import pytest

from swimopt.app.cli import main
from swimopt.assets import EXAMPLES_DIR

EXAMPLE = str(EXAMPLES_DIR / "ref3_sample.json")


def run(*args):
    return subprocess.run([sys.executable, "-m", "swimopt.app.cli", *args], capture_output=True, text=True, timeout=300)


def test_help_lists_the_subcommands():
    out = run("--help")
    assert out.returncode == 0
    for cmd in ("evaluate", "optimize", "export", "bench", "presets"):
        assert cmd in out.stdout


def test_evaluate_json_prints_one_metric_record(capsys):
    assert main(["evaluate", "--preset", "ref3", "--gait", EXAMPLE, "--fidelity", "surrogate", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    for key in ("status", "speed", "work", "efficiency", "speed_score", "positive_work", "negative_work", "wall_s"):
        assert key in record
    assert record["status"] == "ok" and record["speed"] > 0 and record["work"] > 0
    mass = 3 * 3.141592653589793 * 0.5 * 0.05  # three ellipses pi a b, rho = 1
    e_k = 0.5 * mass * record["speed"] ** 2 / 0.5  # 0.5 m U^2 in the reported unit 1/2 rho U_ref^2 (2a)^2
    assert record["efficiency"] == pytest.approx(e_k / record["work"])


def test_evaluate_set_overrides_and_objective(capsys):
    assert main(["evaluate", "--preset", "ref3", "--set", "A1=0.9", "--set", "phi2=0", "--objective", "speed", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["speed"] < 1e-10  # phi2 = 0 is reciprocal
    assert record["objective"] == {"kind": "speed", "value": record["speed_score"]}


def test_fluid_evaluation_says_whether_the_run_reached_its_periodic_regime(capsys):
    """Two periods from rest: the swimmer is still accelerating, and the summary says so (the per-period objective is
    in --json's per_cycle). The run asked for 3 periods but stops after 2 with a loose early stop (a change below
    100 % over one period), and the summary says that too."""
    assert main(["evaluate", "--preset", "testA", "--fidelity", "coarse", "--cycles", "3", "--until-periodic", "1",
                 "--periodic-periods", "1", "--periodic-min-cycles", "2"]) == 0
    out = capsys.readouterr().out
    assert "change of the objective over the last period" in out and "not yet periodic" in out
    assert "2 periods from rest" in out and "--until-periodic 1: stopped when periodic, after 2 of 3 periods" in out
    mach = float(re.search(r"highest lattice Mach number of the fluid: ([0-9.e-]+) ", out).group(1))
    assert 0.0 < mach <= 0.3


@pytest.mark.parametrize("args,needle", [
    (["evaluate", "--preset", "ref9"], "preset = 'ref9': unknown preset; available:"),
    (["evaluate", "--preset", "ref3", "--set", "A1=4"], "gait.amplitudes[0] = 4"),
    (["evaluate", "--preset", "ref3", "--set", "A7=0.1"], "--set = 'A7'"),
    (["evaluate", "--preset", "ref3", "--gait", "missing.json"], "file not found"),
    (["optimize", "--preset", "testA", "--objective", "speed", "--out", "x"], "preset testA is defined for efficiency"),
    (["bench", "transfer", "--strategies", "ctl,ppo"], "strategies = 'ctl,ppo': must be one or more of target, ctl"),
    (["evaluate", "--preset", "testA", "--fidelity", "coarse", "--until-periodic", "0"],
     "--until-periodic = 0: must lie in (0, 1]"),
    (["evaluate", "--preset", "testA", "--fidelity", "coarse", "--until-periodic", "0.01", "--periodic-min-cycles", "2"],
     "--periodic-min-cycles = 2: must be from 4"),
    (["evaluate", "--preset", "testA", "--until-periodic", "0.01"], "--until-periodic and --record apply to the fluid"),
    (["optimize", "--preset", "testA", "--out", "x", "--until-periodic", "2"], "--until-periodic = 2: must lie in"),
    (["bench", "explorer", "--seconds", "0"], "--seconds = 0"),
])
def test_bad_input_is_one_clear_line(capsys, args, needle):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("swimopt: error: ") and needle in err and "Traceback" not in err


def test_malformed_gait_file_names_the_field(tmp_path, capsys):
    data = json.loads(open(EXAMPLE).read())
    data["gait"]["phases"] = [0.0, "late"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    assert main(["evaluate", "--preset", "ref3", "--gait", str(bad)]) == 2
    assert "gait.phases[1]" in capsys.readouterr().err


def test_optimize_then_export(tmp_path):
    out = run("optimize", "--preset", "testA", "--fidelity", "surrogate", "--out", str(tmp_path / "run"), "--seed", "0",
              "--updates", "30")
    assert out.returncode == 0, out.stderr
    assert "best objective" in out.stdout and "source update 1:" in out.stderr  # progress lines when not a terminal
    for name in ("job.json", "history.jsonl", "best_gait.json", "policy.json"):
        assert (tmp_path / "run" / name).exists()
    again = run("optimize", "--preset", "testA", "--out", str(tmp_path / "run"))
    assert again.returncode == 2 and "already holds a job" in again.stderr
    exp = run("export", str(tmp_path / "run"), "--out", str(tmp_path / "best_gait.json"))
    assert exp.returncode == 0, exp.stderr
    gait = json.loads((tmp_path / "best_gait.json").read_text())
    assert gait["schema"] == "swimopt/gait@1" and gait["provenance"]["fidelity"] == "surrogate"
    assert gait["provenance"]["seed"] == 0 and gait["provenance"]["preset"] == "testA"
    # the exported file is accepted back by evaluate and reproduces its metrics
    ev = run("evaluate", "--preset", "testA", "--gait", str(tmp_path / "best_gait.json"), "--json")
    assert json.loads(ev.stdout)["efficiency"] == pytest.approx(gait["metrics"]["efficiency"], rel=1e-12)


def test_bench_surrogate_reports_throughput(capsys):
    assert main(["bench", "surrogate", "--batch", "64", "--repeat", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["results"]["ref3"]["links"] == 3 and result["results"]["eq5"]["links"] == 5
    assert result["results"]["ref3"]["gaits_per_s"] > 0


def test_bench_job_times_a_whole_surrogate_job_and_its_parts(capsys):
    assert main(["bench", "job", "--preset", "ref3", "--updates", "3", "--population", "4", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["status"] == "finished" and result["evaluations"] == 12 and result["updates"] == 3
    assert set(result["seconds"]) == {"optimizer", "evaluation", "bookkeeping"}
    assert 0 < sum(result["seconds"].values()) <= result["wall_s"]


def test_bench_lbm_prints_clean_json():
    """Taichi's start-up prints must not leak into machine-readable output."""
    out = run("bench", "lbm", "--n", "64", "--steps", "20", "--threads", "1", "--json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["mlups"] > 0 and result["periodic"]["ok"] and result["threads"] == 1


def test_bench_evaluate_reports_each_grid_with_shares_and_seconds_per_period():
    out = run("bench", "evaluate", "--grid", "coarse", "--cycles", "1", "--threads", "1", "--json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    (r,) = result["runs"]
    assert r["grid"] == "coarse" and r["status"] == "ok" and r["projected"]
    assert r["seconds_per_period"] == r["wall_s"] and r["projected_30_cycles_s"] == 30 * r["wall_s"]
    assert abs(sum(r["shares"].values()) - 1.0) < 1e-9 and all(v >= 0 for v in r["shares"].values())


def test_setting_a_var3_length_recomputes_the_derived_one(capsys):
    """var3's middle link follows the other two (L2 = 3 - L1 - L3): `--set L1 --set L3` evaluates the same swimmer
    as the search's design vector does, its total length kept at 3; L2 itself cannot be set."""
    from swimopt.optim.environments import make_environment
    from swimopt.optim.study import load_preset

    study = load_preset("var3")
    assert main(["evaluate", "--preset", "var3", "--set", "L1=0.9", "--set", "L3=1.3", "--json"]) == 0
    captured = capsys.readouterr()
    record = json.loads(captured.out)
    x = study.design_of(study.body, study.gait)
    x[study.names.index("L1")], x[study.names.index("L3")] = 0.9, 1.3
    body, gait = study.configs(x)
    assert body.major_axes == pytest.approx((0.9, 0.8, 1.3))
    expected = make_environment("surrogate", study.case, study.objective).evaluate([(body, gait)])[0]
    assert record["efficiency"] == pytest.approx(expected["efficiency"], rel=1e-12)
    assert record["speed"] == pytest.approx(expected["speed"], rel=1e-12)
    assert "outside" not in captured.err
    assert main(["evaluate", "--preset", "var3", "--set", "L2=1.2"]) == 2
    assert "--set L2 = 1.2: is derived in preset var3 (L2 = 3 - L1 - L3)" in capsys.readouterr().err
    assert main(["evaluate", "--preset", "var3", "--set", "L1=1.9", "--json"]) == 0  # L2 = 0.1
    assert "lies outside preset var3's parameter ranges and constraints" in capsys.readouterr().err
