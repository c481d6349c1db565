"""The paper's six studies in the product: their plans, `swimopt studies` (shipped optima and searches in a
workspace), `swimopt studies run`, and `swimopt evaluate --study` replaying a shipped optimum."""
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from swimopt.app import studies as studies_cli
from swimopt.app.cli import main
from swimopt.assets import ASSETS_DIR
from swimopt.optim.gaitfile import GaitFile
from swimopt.optim.jobs import JobSpec, export_gait, read_history, run_job
from swimopt.optim.paper_studies import (STRATEGY_COMPARISONS, STUDIES, STUDIES_DIR, PaperStudy, get_study, ship,
                                         strategy_comparison, strategy_verdict)
from swimopt.optim.study import load_preset
from swimopt.solver.errors import ConfigError
from support import searched_testA

SHIPPED = sorted(STUDIES_DIR.glob("*.json")) if STUDIES_DIR.exists() else []
RECORDINGS = sorted(STUDIES_DIR.glob("*.rrd")) if STUDIES_DIR.exists() else []


def test_the_six_studies_are_each_preset_with_each_of_its_objectives():
    expected = {(p, o) for p in ("ref3", "eq5", "var3") for o in load_preset(p).objectives}
    assert {(s.preset, s.objective) for s in STUDIES} == expected and len(STUDIES) == 6
    assert [s.name for s in STUDIES][:2] == ["ref3-efficiency", "ref3-speed"]  # the compute plan's order
    for s in STUDIES:
        spec = s.job_spec(workers=2)
        assert spec.study.objective.kind == s.objective and spec.study.name == s.preset
        assert [p.fidelity for p in spec.phases()] == ["surrogate", "coarse", "default"]
        assert not spec.record_frames and spec.workers == 2
        # the plateau rule ends the default phase of every study searched after it was adopted
        assert spec.phases()[-1].patience == (None if s.name == "ref3-efficiency" else 3)
        assert JobSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec  # what the store keeps


def test_an_unknown_study_is_one_line(capsys):
    with pytest.raises(ConfigError, match="ref3-efficiency"):
        get_study("ref3-fastest")
    assert main(["evaluate", "--study", "ref3-fastest"]) == 2
    assert "study = 'ref3-fastest'" in capsys.readouterr().err
    assert main(["evaluate", "--study", "ref3-efficiency", "--preset", "eq5"]) == 2
    assert "--preset = 'eq5': cannot be combined with --study" in capsys.readouterr().err


def test_studies_lists_the_searches_of_a_workspace(tmp_path, capsys):
    """A study's search is the workspace's job named after it; the listing gives the best on each fidelity."""
    spec = JobSpec(study=load_preset("ref3").with_objective("efficiency"), strategy="source", updates=4)
    run_job(spec, tmp_path / "ref3-efficiency")
    assert main(["studies", "--workspace", str(tmp_path), "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert list(rows) == [s.name for s in STUDIES + STRATEGY_COMPARISONS]
    search = rows["ref3-efficiency"]["search"]
    evaluations = [e for e in read_history(tmp_path / "ref3-efficiency") if e["type"] == "evaluation"]
    assert search["status"] == "finished" and search["evaluations"] == {"surrogate": len(evaluations)}
    assert search["updates_per_fidelity"] == {"surrogate": 4} and search["update_budget"] == {
        "surrogate": 200, "coarse": 20, "default": 10}
    assert search["best"]["surrogate"]["objective"] == max(e["objective"] for e in evaluations)
    assert search["compute_s"] == {"surrogate": pytest.approx(sum(e["metrics"]["wall_s"] for e in evaluations))}
    assert search["compute_s"]["surrogate"] > 0
    assert all(rows[n]["search"] is None for n in rows if n != "ref3-efficiency")
    assert main(["studies", "--workspace", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "best on surrogate" in text and "swimopt studies run ref3-speed" in text
    assert "updates: 4 of at most 200 on surrogate, 0 of at most 20 on coarse, 0 of at most 10 on default" in text
    assert "compute: 0 s on surrogate (the evaluations' wall times, summed)" in text  # four updates, milliseconds
    assert "ref3-speed          chain: surrogate -> coarse -> default, verified at paper; default ends once its best " \
           "gains at most 0.1% in 3 updates" in text


def test_studies_run_starts_then_resumes_the_same_search(tmp_path, monkeypatch, capsys):
    plan = PaperStudy("testA", "efficiency", middle_grid="surrogate", target_grid="surrogate", updates=6,
                      middle_updates=3, target_updates=2)
    monkeypatch.setattr(studies_cli, "get_study", lambda name: plan)
    argv = ["studies", "run", "testA-efficiency", "--workspace", str(tmp_path)]
    assert main(argv) == 0
    first = read_history(tmp_path / "testA-efficiency")
    phases = [e["phase"] for e in first if e["type"] == "phase"]
    assert phases == ["source", "middle", "target"]
    assert main(argv + ["--workers", "3"]) == 0  # a finished search is resumed, not started again: nothing new
    assert read_history(tmp_path / "testA-efficiency") == first
    from swimopt.optim.store import Store
    assert Store(tmp_path).job("testA-efficiency")["spec"]["workers"] == 3  # a resumed search takes the new pool
    assert "finished" in capsys.readouterr().out


def test_a_search_begun_with_another_plan_resumes_with_its_own_until_restarted(tmp_path, monkeypatch, capsys):
    """A study whose plan changed since its search began (here the target phase's plateau rule) is resumed with
    the plan it began with, and `studies run` says so; `--restart` runs the current plan, and every evaluation the
    two plans share is served by the store: the same designs, none computed again."""
    plan = PaperStudy("testA", "efficiency", middle_grid="surrogate", target_grid="surrogate", updates=6,
                      middle_updates=3, target_updates=8, target_patience=None)
    monkeypatch.setattr(studies_cli, "get_study", lambda name: plan)
    argv = ["studies", "run", plan.name, "--workspace", str(tmp_path)]
    assert main(argv) == 0
    first = read_history(tmp_path / plan.name)
    capsys.readouterr()
    plan = replace(plan, target_patience=1, target_min_gain=1.0)  # any gain below 100 % is a plateau
    assert main(argv) == 0
    assert read_history(tmp_path / plan.name) == first
    assert "began with another plan (target_patience, target_min_gain differ)" in capsys.readouterr().err
    assert main(argv + ["--restart"]) == 0
    again = [e for e in read_history(tmp_path / plan.name) if e["type"] == "evaluation"]
    before = [e for e in first if e["type"] == "evaluation"]
    assert [e["design"] for e in again] == [e["design"] for e in before[:len(again)]]
    assert len([e for e in again if e["phase"] == "target"]) == 2 * plan.job_spec().population_size
    assert all(e["metrics"]["cached"] for e in again)
    from swimopt.optim.store import Store
    assert Store(tmp_path, readonly=True).job(plan.name)["spec"]["target_patience"] == 1


def test_studies_run_in_the_background_is_a_job_of_the_workspace(tmp_path, monkeypatch, capsys):
    from support import wait_until

    from swimopt.optim.store import Store

    plan = PaperStudy("testA", "speed", middle_grid="surrogate", target_grid="surrogate", updates=4,
                      middle_updates=2, target_updates=2)
    monkeypatch.setattr(studies_cli, "get_study", lambda name: plan)
    assert main(["studies", "run", plan.name, "--workspace", str(tmp_path), "--background"]) == 0
    assert "running in the background" in capsys.readouterr().out
    assert wait_until(lambda: Store(tmp_path, readonly=True).job(plan.name)["status"] != "running", 120)
    row = Store(tmp_path, readonly=True).job(plan.name)
    assert row["status"] == "finished" and row["spec"]["strategy"] == "chain", row
    assert [e["phase"] for e in read_history(tmp_path / plan.name) if e["type"] == "phase"] == \
        ["source", "middle", "target"]


def test_the_ctl_comparison_takes_the_chains_surrogate_phase_from_the_store_and_says_where_each_search_got(
        tmp_path, monkeypatch, capsys):
    """The strategy comparison of a study is the same search with CTL and the chain's seed: its surrogate phase is
    the chain's, served by the store; the comparison counts each search's target evaluations and its compute after
    the surrogate, and finds where each first came within 1 % of the best of both. Nothing of it ships."""
    from swimopt.optim.store import Store

    assert [s.name for s in STRATEGY_COMPARISONS] == ["ref3-efficiency-ctl"]
    assert get_study("ref3-efficiency-ctl").job_spec().phases()[-1].fidelity == "default"
    with pytest.raises(ConfigError, match="nothing of it ships"):
        ship(STRATEGY_COMPARISONS[0], tmp_path)
    chain = PaperStudy("testA", "efficiency", middle_grid="surrogate", target_grid="surrogate", updates=6,
                       middle_updates=3, target_updates=3)
    ctl = replace(chain, strategy="ctl", target_updates=5)
    assert ctl.name == "testA-efficiency-ctl" and ctl.update_budget == {"surrogate": 5}  # one grid, one entry
    for plan in (chain, ctl):
        run_job(plan.job_spec(), tmp_path / plan.name)
    history = {p.name: [e for e in read_history(tmp_path / p.name) if e["type"] == "evaluation"] for p in (chain, ctl)}
    source = {name: [e["design"] for e in events if e["phase"] == "source"] for name, events in history.items()}
    assert source[ctl.name] == source[chain.name]
    assert all(e["metrics"]["cached"] for e in history[ctl.name] if e["phase"] == "source")

    store = Store(tmp_path, readonly=True)
    found = strategy_comparison(store, [chain, ctl])
    store.close()
    for name, events in history.items():
        search, after = found["searches"][name], [e for e in events if e["phase"] != "source"]
        target = [e["objective"] for e in after if e["phase"] == "target"]
        assert search["target_evaluations"] == len(target) > 0 and search["best"] == max(target)
        assert search["compute_s"] == pytest.approx(sum(e["metrics"]["wall_s"] for e in after))
        assert [p["best"] for p in search["curve"]] == list(np.maximum.accumulate(target))
        first = next(k for k, v in enumerate(np.maximum.accumulate(target)) if v >= 0.99 * found["reference"])
        assert search["reached"] == search["curve"][first]
    assert found["reference"] == max(s["best"] for s in found["searches"].values())
    assert found["verdict"] == {m: strategy_verdict(found["searches"], m) for m in ("target_evaluations", "compute_s")}
    assert all(v["faster"] in history for v in found["verdict"].values())

    monkeypatch.setattr(studies_cli, "STRATEGY_COMPARISONS", (ctl,))
    monkeypatch.setattr(studies_cli, "get_study", {p.name: p for p in (chain, ctl)}.__getitem__)
    assert main(["studies", "results", ctl.name, "--workspace", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert f"Search strategies for {chain.name}" in text and f"{ctl.name} (ctl): best" in text
    assert "by target-grid evaluations: " in text and "by fluid compute: " in text


def test_a_strategy_comparison_is_decided_once_no_search_can_reach_the_level_with_less():
    """The faster search is the one that reached the level with the least compute (or the fewest target-grid
    evaluations); the verdict waits while another search has not reached it but has spent less than that (it could
    still get there sooner). The two measures can disagree: the chain spends its first fluid evaluations on a
    cheaper grid."""
    def search(compute_s, reached_at=None, n=0, n_reached=None):
        return {"compute_s": compute_s, "target_evaluations": n,
                "reached": None if reached_at is None else {"compute_s": reached_at, "target_evaluations": n_reached}}

    assert strategy_verdict({"chain": search(5.0), "ctl": search(3.0)}) is None
    assert strategy_verdict({"chain": search(20.0, 10.0), "ctl": search(6.0)}) == \
        {"faster": "chain", "compute_s": 10.0, "decided": False, "pending": ["ctl"]}
    assert strategy_verdict({"chain": search(20.0, 10.0), "ctl": search(10.5)})["decided"]
    assert strategy_verdict({"chain": search(20.0, 10.0), "ctl": search(9.0, 8.0)}) == \
        {"faster": "ctl", "compute_s": 8.0, "decided": True, "pending": []}
    # ref3-efficiency's case: the chain came within 1 % after 2 `default` evaluations (and 10.5 h, mostly `coarse`);
    # CTL had spent 16 `default` evaluations (2.1 h) without getting there
    both = {"chain": search(86.0, 10.5, 80, 2), "ctl": search(2.1, n=16)}
    assert strategy_verdict(both, "target_evaluations") == \
        {"faster": "chain", "target_evaluations": 2, "decided": True, "pending": []}
    assert strategy_verdict(both, "compute_s") == {"faster": "chain", "compute_s": 10.5, "decided": False,
                                                   "pending": ["ctl"]}


def test_killing_a_studys_search_says_how_to_resume_it(tmp_path, capsys):
    """`swimopt kill NAME` on a study's search names the command that resumes it: `swimopt studies run NAME`."""
    from support import wait_until

    from swimopt.optim.jobs import JobManager

    manager = JobManager(tmp_path)
    spec = JobSpec(study=load_preset("eq5").with_objective("efficiency"), strategy="source", updates=400,
                   population=64)
    manager.start(spec, "ref3-efficiency")
    assert wait_until(lambda: len(manager.history("ref3-efficiency")) > 5, 60)
    assert main(["kill", "ref3-efficiency", "--workspace", str(tmp_path)]) == 0
    assert f"resume it with: swimopt studies run ref3-efficiency --workspace {tmp_path}" in capsys.readouterr().out
    assert manager.wait("ref3-efficiency", 30).status == "cancelled"


def test_a_shipped_study_replays_on_the_surrogate(tmp_path):
    """The shipping path end to end: a study's exported optimum in assets/studies/<name>.json is listed by
    `swimopt studies` and replayed by `swimopt evaluate --study`, which gives the metrics the file carries."""
    assets = tmp_path / "assets"
    shutil.copytree(ASSETS_DIR, assets, ignore=shutil.ignore_patterns("__pycache__", "*.py"))
    study = get_study("ref3-efficiency")
    run_job(JobSpec(study=load_preset("ref3").with_objective("efficiency"), strategy="source", updates=4),
            tmp_path / "ws" / study.name)
    (assets / "studies").mkdir(exist_ok=True)
    shipped = export_gait(tmp_path / "ws" / study.name).write(assets / "studies" / f"{study.name}.json")
    env = {**os.environ, "SWIMOPT_ASSETS": str(assets)}

    def cli(*args):
        out = subprocess.run([sys.executable, "-m", "swimopt.app.cli", *args], capture_output=True, text=True,
                             env=env, timeout=300, cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout)

    rows = {r["name"]: r for r in cli("studies", "--json")}
    gf = GaitFile.read(shipped)
    assert rows[study.name]["shipped"]["objective"] == pytest.approx(gf.objective.value(gf.metrics))
    record = cli("evaluate", "--study", study.name, "--json")
    assert record["status"] == "ok" and record["objective"]["kind"] == "efficiency"
    for key in ("speed", "work", "efficiency"):
        assert record[key] == pytest.approx(gf.metrics[key], rel=1e-9)


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_every_shipped_study_file_is_a_valid_gait_that_replays_on_the_surrogate(path, tmp_path, capsys):
    study = get_study(path.stem)  # the file is named after its study
    gf = GaitFile.read(path)  # the gait schema, then the physics
    assert gf.objective.kind == study.objective and gf.provenance["preset"] == study.preset
    verification = gf.provenance["verification"]  # shipped only verified: periodic on both grids, a local optimum
    assert verification["grid"] == study.verify_grid and gf.provenance["grid"] == study.target_grid
    assert all(change < 0.01 for change in verification["last_change"].values())
    assert verification["objective"] == gf.objective.value(verification["metrics"])
    assert main(["evaluate", "--study", study.name, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "ok"
    assert main(["studies", "--workspace", str(tmp_path)]) == 0  # listed with both grids' objectives
    assert (f"shipped ({path.name}): objective {gf.objective.value(gf.metrics):.6g} on {study.target_grid}, "
            f"{verification['objective']:.6g} on {study.verify_grid}") in capsys.readouterr().out


@pytest.mark.parametrize("path", RECORDINGS, ids=[p.stem for p in RECORDINGS])
def test_every_shipped_recording_is_one_period_of_a_shipped_optimum(path):
    """A recording ships beside its optimum's gait file and holds what the explorer's "Open its recording" shows:
    the flow, the body and the joint powers, over one period."""
    from swimopt.app.recording import entity_rows, recording_entities

    get_study(path.stem)
    assert (STUDIES_DIR / f"{path.stem}.json").exists()
    assert {"/flow/world/vorticity", "/flow/world/pressure", "/flow/world/body/outline", "/power/total"} \
        <= recording_entities(path)
    times = sorted(entity_rows(path, "/power/total", index="t_over_T"))
    assert len(times) >= 10 and 0.85e9 <= times[-1] - times[0] <= 1.0e9  # one period: 10 frames, in ns of t / T


def test_studies_results_tabulates_each_optimum_and_compares_the_presets(tmp_path, capsys):
    """`swimopt studies results`: each search's best on every grid with its works, and var3 against ref3 in per
    cent on a grid both reached. On the surrogate (a perfect fluid) the hinges' work over a period is reversible:
    all the positive work comes back (|W-| / W+ = 1)."""
    for preset in ("ref3", "var3"):
        spec = JobSpec(study=load_preset(preset).with_objective("efficiency"), strategy="source", updates=3)
        run_job(spec, tmp_path / f"{preset}-efficiency")
    assert main(["studies", "results", "--workspace", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {}
    for preset in ("ref3", "var3"):
        evaluations = [e for e in read_history(tmp_path / f"{preset}-efficiency") if e["type"] == "evaluation"]
        best = max(evaluations, key=lambda e: e["objective"])
        (row,) = out["tables"][f"{preset}-efficiency"]
        assert (row["stage"], row["fidelity"], row["params"]) == ("search", "surrogate", best["params"])
        for key in ("speed", "work", "positive_work", "negative_work", "efficiency", "speed_score"):
            assert row[key] == best["metrics"][key]
        assert row["returned"] == pytest.approx(1.0, abs=1e-9)
        rows[preset] = row
    assert out["tables"]["eq5-efficiency"] == [] and out["tables"]["ref3-speed"] == []
    (comparison,) = out["comparisons"]
    assert (comparison["study"], comparison["reference"], comparison["fidelity"]) == (
        "var3-efficiency", "ref3-efficiency", "surrogate")
    for key in ("efficiency", "speed", "work"):
        assert comparison["change_percent"][key] == pytest.approx(100 * (rows["var3"][key] / rows["ref3"][key] - 1))
    assert main(["studies", "results", "--workspace", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "| ref3-efficiency | best of the search on surrogate" in text and "| eq5-speed | no search" in text
    assert "var3-efficiency against ref3-efficiency on surrogate (search): F_eta" in text
    from swimopt.optim.paper_studies import compare
    with pytest.raises(ConfigError, match="fidelity"):
        compare({**rows["var3"], "fidelity": "coarse"}, rows["ref3"])


def test_the_share_given_back_is_nil_when_p_tot_is_never_negative():
    """|W-| / W+ is 0 (printed 0.000, not -0.000) for a design whose P_tot never goes negative (W- = 0)."""
    from swimopt.optim.paper_studies import result_row

    metrics = {"speed": 1.09, "work": 17.55, "positive_work": 17.55, "negative_work": 0.0, "efficiency": 0.016,
               "speed_score": 1.09}
    returned = result_row("search", "a test", "coarse", {"A1": 0.5}, metrics)["returned"]
    assert returned == 0.0 and f"{returned:.3f}" == "0.000"


def test_a_comparison_takes_each_studys_optimum_on_the_grid():
    """On a grid where a study's table has both its search's best and the better design the verification took from
    the store (another job's), the parametric comparison uses the better one, and the verified design on the
    verification grid; grids only one of the two studies reached are not compared."""
    from swimopt.optim.paper_studies import comparisons, result_row

    def row(stage, fidelity, eta, speed, work):
        metrics = {"speed": speed, "work": work, "positive_work": work, "negative_work": 0.0, "efficiency": eta,
                   "speed_score": speed}
        return result_row(stage, "a test", fidelity, {"A1": 0.5}, metrics)

    tables = {"ref3-efficiency": [row("search", "coarse", 0.010, 0.5, 20.0),
                                  row("search", "default", 0.016, 0.6, 22.0),
                                  row("best stored", "default", 0.020, 0.8, 32.0),
                                  row("verified", "paper", 0.018, 0.7, 27.0)],
              "var3-efficiency": [row("search", "default", 0.024, 0.9, 30.0),
                                  row("verified", "paper", 0.027, 1.4, 70.0)],
              "eq5-efficiency": [row("search", "surrogate", 0.5, 1.0, 2.0)]}
    found = {(c["study"], c["fidelity"]): c for c in comparisons(tables)}
    assert set(found) == {("var3-efficiency", "default"), ("var3-efficiency", "paper")}
    default, paper = found["var3-efficiency", "default"], found["var3-efficiency", "paper"]
    assert default["stages"] == ["search", "best stored"] and paper["stages"] == ["verified", "verified"]
    assert default["change_percent"] == pytest.approx({"efficiency": 20.0, "speed": 12.5, "work": -6.25})
    assert paper["change_percent"] == pytest.approx({"efficiency": 50.0, "speed": 100.0, "work": 100 * (70 / 27 - 1)})


def test_verify_then_ship_an_optimum(tmp_path):
    """The verification end to end on a real fluid run: a surrogate search's best design, its neighbours on the
    search grid, all through the store; while a neighbour improves on it, verifying again checks that neighbour
    (climbing to a local optimum, nothing evaluated on the finer grid meanwhile); the local optimum is re-evaluated
    on `coarse` (2 periods), its last period recorded from the frames that run kept (no second run); shipping
    refuses an optimum that is not periodic and writes the gait file with the verification in its provenance, and
    the recording beside it, once it passes."""
    from swimopt.app.recording import entity_rows, recording_entities

    from swimopt.optim.environments import make_environment
    from swimopt.optim.paper_studies import results_table, ship
    from swimopt.optim.store import Store
    from swimopt.optim.verify import verify_job

    plan = PaperStudy("testA", "efficiency", verify_grid="coarse")
    job_dir = tmp_path / "ws" / plan.name
    study = searched_testA(job_dir)
    def record(frames):  # what `swimopt studies verify` does with the frames of the finer grid's run
        return studies_cli._record_verification(frames, job_dir, plan)

    check = verify_job(job_dir, grid="coarse", step=0.05, workers=1, record=record)
    best = max((e for e in read_history(job_dir) if e["type"] == "evaluation"), key=lambda e: e["objective"])
    assert check["design"] == best["design"] and check["search"]["objective"] == best["objective"]
    assert check["found_by"] == {"job": plan.name, "evaluation": best["id"], "objective": best["objective"]}
    feasible = study.feasible_set()
    env = make_environment("surrogate", study.case, study.objective)
    climbed = 0
    while True:
        for n in check["local"]["neighbours"] + check["local"]["skipped"]:
            j = study.names.index(n["parameter"])
            delta = np.array(n["stepped"]) - np.array(check["design"])
            assert abs(delta[j]) == pytest.approx(0.05 * feasible.extent[j]) and np.count_nonzero(delta) == 1
        for n in check["local"]["neighbours"]:
            assert feasible.contains(np.array(n["design"]))
            assert n["objective"] == pytest.approx(study.objective.value(env.evaluate([study.configs(n["design"])])[0]))
        assert not any(feasible.contains(np.array(n["design"])) for n in check["local"]["skipped"])
        assert not any(n["mirrored"] for n in check["local"]["neighbours"])  # testA fixes phi2: no mirror in its set
        improving = [n for n in check["local"]["neighbours"] if n["objective"] > check["local"]["centre"]]
        assert check["local"]["local_optimum"] == (not improving)
        assert check["local"]["improving"] == [n["parameter"] for n in improving]
        if check["local"]["local_optimum"]:
            break
        assert check["verify"] is None and check["recording"] is None  # no fluid run: not a local optimum
        again = verify_job(job_dir, grid="coarse", step=0.05, workers=1, record=record)
        assert again["design"] == max(improving, key=lambda n: n["objective"])["design"]
        assert again["found_by"] is None and again["local"]["centre"] > check["local"]["centre"]
        check, climbed = again, climbed + 1
        assert climbed < 40
    fine = check["verify"]
    assert fine["grid"] == "coarse" and fine["status"] == "ok" and fine["metrics"]["cycles"] == 2
    assert fine["objective"] == study.objective.value(fine["metrics"]) and fine["last_change"] is not None
    # the recording: the last of the two periods, flow, body and joint powers, made from the run's frames
    recording = job_dir / check["recording"]
    assert check["recording"] == "verification.rrd" and not (job_dir / "verification-frames").exists()
    assert {"/flow/world/vorticity", "/flow/world/pressure", "/flow/world/body/midline", "/power/total"} \
        <= recording_entities(recording)
    times = sorted(entity_rows(recording, "/power/total", index="t_over_T"))
    assert len(times) == 10 and 1.0e9 - 1e3 <= times[0] and times[-1] <= 2.0e9  # t / T in the last period, ns
    # the store keeps results, never the path of the frames
    with sqlite3.connect(tmp_path / "ws" / "swimopt.db") as db:
        assert db.execute("SELECT COUNT(*) FROM results WHERE metrics LIKE ?", (f"%{tmp_path}%",)).fetchone() == (0,)
    # the results table: the search's best on the surrogate, the design verified, re-evaluated in the fluid
    store = Store(tmp_path / "ws", readonly=True)
    rows = results_table(store, plan, tmp_path / "ws")
    store.close()
    assert [(r["stage"], r["fidelity"]) for r in rows] == [("search", "surrogate")] + (
        [("best stored", "surrogate")] if climbed else []) + [("verified", "coarse")]
    assert rows[0]["efficiency"] == best["objective"] and rows[0]["params"] == best["params"]
    assert rows[-1]["params"] == check["params"] and rows[-1]["efficiency"] == fine["metrics"]["efficiency"]
    # in the viscous fluid the hinges' net work is the positive work less what the fluid gives back
    assert rows[-1]["work"] == pytest.approx(rows[-1]["positive_work"] + rows[-1]["negative_work"])
    assert 0.0 <= rows[-1]["returned"] < 1.0
    n_results = Store(tmp_path / "ws").count_results()
    assert verify_job(job_dir, grid="coarse", workers=1) == check  # a repeated verification is served by the store
    assert Store(tmp_path / "ws").count_results() == n_results

    # two periods from rest are not periodic: shipping is refused, naming why
    assert fine["periodic"] is False
    with pytest.raises(ConfigError, match="not periodic at coarse"):
        ship(plan, tmp_path / "ws", tmp_path / "shipped")
    check = verify_job(job_dir, grid="coarse", periodic_tol=1e9, workers=1)
    gf = GaitFile.read(ship(plan, tmp_path / "ws", tmp_path / "shipped"))
    assert gf.provenance["study"] == plan.name and gf.provenance["verification"]["grid"] == "coarse"
    assert gf.provenance["verification"]["objective"] == fine["objective"]
    assert gf.objective.value(gf.metrics) == check["local"]["centre"] and gf.provenance["found_by"] == check["found_by"]
    assert study.design_of(gf.body, gf.gait).tolist() == check["design"]
    assert gf.provenance["search"]["updates"] == {"target": 12}  # the search's plan, from its job
    assert gf.provenance["search"]["target_patience"] == 30
    shipped, made = tmp_path / "shipped" / f"{plan.name}.rrd", recording.read_bytes()
    assert check["recording"] == "verification.rrd" and shipped.read_bytes() == made
    # shipped again without the recording in the workspace (a clean checkout's): the one of this design stays ...
    recording.unlink()
    assert verify_job(job_dir, grid="coarse", periodic_tol=1e9, workers=1)["recording"] is None
    gait_path = ship(plan, tmp_path / "ws", tmp_path / "shipped")
    assert shipped.read_bytes() == made
    # ... and a recording of another design shipped before is removed, not left beside this one
    amplitudes = (gf.gait.amplitudes[0] * 0.5,) + tuple(gf.gait.amplitudes[1:])
    replace(gf, gait=replace(gf.gait, amplitudes=amplitudes)).write(gait_path)
    ship(plan, tmp_path / "ws", tmp_path / "shipped")
    assert not shipped.exists() and GaitFile.read(gait_path).gait == gf.gait


def test_studies_verify_climbs_to_a_local_optimum_and_tells_each_evaluation_as_it_is_known(
        tmp_path, monkeypatch, capsys):
    """`swimopt studies verify` climbs: while a neighbour improves on the design it verifies again from the best
    neighbour (the store's best design), at most --climb times, and evaluates the finer grid only at a local
    optimum; each evaluation is printed as its result is known, a neighbour with its change against the design.
    Stopped by --climb, it says so, and the same command goes on from there, served by the store."""
    import re

    from swimopt.optim.store import Store
    from swimopt.optim.verify import read_verification, step_label, verify_job

    plan = PaperStudy("testA", "efficiency", verify_grid="coarse")
    workspace = tmp_path / "ws"
    job_dir = workspace / plan.name
    searched_testA(job_dir, updates=2)  # two updates: its best is some steps below a local optimum
    monkeypatch.setattr(studies_cli, "get_study", lambda name: plan)  # this plan verifies on coarse, not paper
    command = ["studies", "verify", plan.name, "--workspace", str(workspace), "--workers", "1"]
    climbed = re.compile(r"not a local optimum: (\S+ [+-] \S+) scores (\S+) against (\S+); climbing "
                         r"\((\d+) of at most (\d+)\)")
    capsys.readouterr()
    assert main(command + ["--climb", "1"]) == 0
    out = capsys.readouterr().out
    steps = climbed.findall(out)
    assert [(int(k), int(n)) for *_, k, n in steps] == [(1, 1)] and float(steps[0][1]) > float(steps[0][2])
    first = read_verification(job_dir)
    assert first["verify"] is None and first["local"]["improving"]  # one step up, still not a local optimum
    assert first["local"]["centre"] >= float(steps[0][1]) * (1 - 1e-5)  # the best neighbour or the pattern move
    assert "coarse    not evaluated: not a local optimum on surrogate after 1 climbing steps; swimopt studies " \
           "verify testA-efficiency goes on from the best design stored" in out
    centre = first["local"]["centre"]
    for n in first["local"]["neighbours"]:
        assert f"surrogate {step_label(n)}: {n['objective']:.6g} ({n['objective'] / centre - 1:+.2%} against the " \
               "design)" in out

    assert main(command) == 0  # goes on: climbs until no neighbour improves, then the finer grid
    out = capsys.readouterr().out
    steps = climbed.findall(out)
    final = read_verification(job_dir)
    assert steps and [int(k) for *_, k, _ in steps] == list(range(1, len(steps) + 1))
    # from where the first command stopped: its best neighbour, now the store's best design
    assert float(steps[0][2]) == pytest.approx(max(n["objective"] for n in first["local"]["neighbours"]), rel=1e-5)
    scores = [float(c) for _, _, c, *_ in steps] + [final["local"]["centre"]]
    assert all(b > a for a, b in zip(scores, scores[1:]))  # every step an improvement
    for (_, better, _, *_), after in zip(steps, scores[1:]):  # each step to the best neighbour or the pattern move
        assert after >= float(better) * (1 - 1e-5)
    assert final["local"]["local_optimum"] and not final["local"]["improving"]
    assert all(n["objective"] <= final["local"]["centre"] for n in final["local"]["neighbours"])
    assert final["verify"]["grid"] == "coarse" and final["verify"]["status"] == "ok"
    assert re.search(rf"coarse    the design: {final['verify']['objective']:.6g}, \d+ (s|min)\n", out)
    # what a climb by repeated verifications reaches: served by the store, nothing computed again
    count = Store(workspace).count_results()
    assert verify_job(job_dir, grid="coarse", workers=1) == final and Store(workspace).count_results() == count
    assert main(command) == 0 and not climbed.findall(capsys.readouterr().out)
    assert main(command + ["--climb", "-1"]) == 2
    assert "--climb = -1: must be from 0 to 1000" in capsys.readouterr().err


def test_the_pattern_move_of_a_climb_takes_each_parameters_better_improving_step_at_once():
    """Hooke and Jeeves' pattern move: from the design, the better improving step of every parameter that has one,
    together; as its mirror when it crosses ref3's A2 <= A1; none when fewer than two parameters improve."""
    from swimopt.optim.verify import pattern_move

    spec = JobSpec(study=load_preset("ref3").with_objective("efficiency"))

    def check(design, scored):
        neighbours = [{"parameter": p, "step": d, "objective": v, "mirrored": False} for p, d, v in scored]
        return {"design": design, "local": {"grid": "default", "centre": 1.0, "neighbours": neighbours,
                                            "improving": sorted({p for p, _, v in scored if v > 1.0})}}

    scored = [("A1", 0.05, 0.9), ("A1", -0.05, 1.1), ("A2", 0.05, 1.3), ("A2", -0.05, 1.2), ("phi2", 0.31, 0.8)]
    move = pattern_move(spec, check([0.9, 0.8, -2.0], scored))
    assert move["design"] == pytest.approx([0.85, 0.85, -2.0], abs=1e-12)  # A2's better step, +0.05
    assert move["label"] == "A1 - 0.05, A2 + 0.05 at once"
    crossing = pattern_move(spec, check([0.9, 0.88, -2.0], scored))  # A2 = 0.93 > A1 = 0.85: read from the other end
    assert crossing["design"] == pytest.approx(spec.study.mirror([0.85, 0.93, -2.0]).tolist(), abs=1e-12)
    assert crossing["label"] == "A1 - 0.05, A2 + 0.05 at once (as its mirror)"
    assert pattern_move(spec, check([0.9, 0.8, -2.0], [("A1", -0.05, 1.1), ("A2", 0.05, 0.9)])) is None


def test_a_finer_grid_evaluation_that_fails_is_reported_as_failed_not_a_traceback(tmp_path, monkeypatch, capsys):
    """The finer grid's run of a local optimum fails (here: over the job's time limit per evaluation, recorded as a
    "timeout" like a diverging run's "diverged"): `swimopt studies verify` names the failure and exits 1, and
    shipping is refused."""
    from dataclasses import replace as replaced

    plan = PaperStudy("testA", "efficiency", verify_grid="coarse")
    workspace = tmp_path / "ws"
    study = load_preset("testA").with_objective("efficiency")
    study = replaced(study, case=replaced(study.case, cycles=2))
    run_job(JobSpec(study=study, strategy="target", target_grid="surrogate", target_updates=12, target_patience=30,
                    eval_timeout_s=1.0), workspace / plan.name)
    monkeypatch.setattr(studies_cli, "get_study", lambda name: plan)
    capsys.readouterr()
    assert main(["studies", "verify", plan.name, "--workspace", str(workspace), "--workers", "1"]) == 1
    out = capsys.readouterr().out
    assert "coarse    the design: failed (timeout)" in out
    assert "coarse    failed (timeout): no result within 1 s" in out and "Traceback" not in out
    with pytest.raises(ConfigError):
        ship(plan, workspace, tmp_path / "shipped")


VERIFY_THEN_TERMINATE = """
import sys
sys.path.insert(0, sys.argv[2])  # the tests' folder
from support import searched_testA
from swimopt.app.cli import Terminated, sigterm_interrupts
from swimopt.optim.verify import verify_job

job_dir = sys.argv[1]
searched_testA(job_dir)
while verify_job(job_dir, grid="coarse", workers=1)["verify"] is None:  # climb to a local optimum
    pass
print("verified on coarse", flush=True)
try:
    with sigterm_interrupts():  # what the swimopt command runs each command in
        verify_job(job_dir, grid="paper", workers=1)
except Terminated:
    sys.exit(143)
"""


def test_a_verification_terminated_on_its_finer_grid_leaves_no_worker_behind_and_keeps_the_last_one(tmp_path):
    """SIGTERM while the verification's `paper` evaluation runs in its worker: the command ends at once, its worker
    is killed with it instead of computing on for nobody (minutes on `paper`), nothing of the cut evaluation is
    stored, and the previous verification (on `coarse`) stays in place."""
    from support import pool_workers, wait_until

    from swimopt.optim.store import pid_alive as alive

    job_dir = tmp_path / "ws" / "testA"
    proc = subprocess.Popen([sys.executable, "-c", VERIFY_THEN_TERMINATE, str(job_dir), str(Path(__file__).parent)],
                            stdout=subprocess.PIPE, text=True)
    workers = []
    try:
        assert proc.stdout.readline().strip() == "verified on coarse"
        assert wait_until(lambda: pool_workers(proc.pid), 120, step=0.5)
        workers = pool_workers(proc.pid)
        before = (job_dir / "verification.json").read_text()
        time.sleep(5)  # the worker has built the paper grid and is stepping
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 143
        assert wait_until(lambda: not any(alive(w) for w in workers), 10)
        assert (job_dir / "verification.json").read_text() == before
        assert json.loads(before)["verify"]["grid"] == "coarse"
        with sqlite3.connect(tmp_path / "ws" / "swimopt.db") as db:
            assert {f for f, in db.execute("SELECT DISTINCT fidelity FROM results")} == {"surrogate", "coarse"}
    finally:  # whatever happened, leave no process behind
        for p in [proc.pid, *workers]:
            if alive(p):
                os.kill(p, signal.SIGKILL)


def test_a_step_across_ref3s_symmetry_bound_is_evaluated_as_its_mirror_and_the_stores_best_design_is_verified(
        tmp_path, monkeypatch, capsys):
    """ref3's surrogate optimum lies by A2 = A1; a step of A1 below A2 leaves the set, and beyond that bound lies the
    same gait read from the other end: the verification evaluates its mirror (A2, A1, -2 pi - phi2), whose objective
    is the stepped design's own. The design verified is the best of the study the store holds on the search grid:
    once a better one is stored (whoever computed it), a verification made before it cannot ship, and verifying
    again checks the better design."""
    from swimopt.optim.backends import EnvSpec, make_backend
    from swimopt.optim.environments import make_environment
    from swimopt.optim.jobs.runner import evaluate_designs
    from swimopt.optim.store import Store
    from swimopt.optim.verify import verify_job

    plan = PaperStudy("ref3", "efficiency", verify_grid="coarse")
    study = load_preset("ref3").with_objective("efficiency")
    study = replace(study, case=replace(study.case, cycles=2))
    job_dir = tmp_path / "ws" / plan.name
    spec = JobSpec(study=study, strategy="target", target_grid="surrogate", target_updates=40)
    run_job(spec, job_dir)
    check = verify_job(job_dir, grid="coarse", workers=1, periodic_tol=1e9)
    env = make_environment("surrogate", study.case, study.objective)
    mirrored = [n for n in check["local"]["neighbours"] if n["mirrored"]]
    assert mirrored and {(n["parameter"], n["step"] > 0) for n in mirrored} <= {("A1", False), ("A2", True)}
    for n in mirrored:
        assert not study.feasible_set().contains(np.array(n["stepped"]))
        assert n["design"] == pytest.approx(study.mirror(n["stepped"]), abs=0)
        unfolded = study.objective.value(env.evaluate([study.configs(n["stepped"])])[0])
        assert n["objective"] == pytest.approx(unfolded, rel=1e-6)
    # the design verified is the best the store held (the search's own); its neighbours are in the store now
    searched = [e["objective"] for e in read_history(job_dir) if e["type"] == "evaluation"]
    assert check["store"]["grid"] == "surrogate" and check["local"]["centre"] == max(searched)
    assert check["found_by"]["job"] == plan.name and check["found_by"]["objective"] == max(searched)

    # a better design enters the store, by no job: the best of a sample around the surrogate's optimum (ref3's
    # surrogate phase found F_eta 0.197 at A1 = 0.995, A2 = 0.980, phi2 = -2.25; docs/studies.md)
    rng = np.random.default_rng(1)
    sample = [x for x in rng.uniform([0.98, 0.96, -2.3], [1.0, 0.99, -2.2], (200, 3)) if x[1] <= x[0]]
    values = [study.objective.value(r) for r in env.evaluate([study.configs(x) for x in sample])]
    better = [float(v) for v in sample[int(np.argmax(values))]]
    assert max(values) > max([check["local"]["centre"]] + [n["objective"] for n in check["local"]["neighbours"]])
    store = Store(tmp_path / "ws")
    options = spec.evaluation_options("surrogate")
    backend = make_backend("local", EnvSpec("surrogate", study.case.to_dict(), study.objective.to_dict(), options))
    evaluate_designs(store, backend, study, "surrogate", options, [better])
    store.close()
    # a verification made before it is stale: shipping is refused, naming the better design
    with pytest.raises(ConfigError, match="store holds a better design on surrogate than the one verified "
                                          r"\(A1 = .* scores .*\): verify it again"):
        ship(plan, tmp_path / "ws", tmp_path / "shipped")
    capsys.readouterr()
    assert main(["studies", "--workspace", str(tmp_path / "ws")]) == 0  # the listing says so too
    listing = capsys.readouterr().out
    assert "verification: " in listing and "the store holds a better design on surrogate than the one" in listing
    again = verify_job(job_dir, grid="coarse", workers=1, periodic_tol=1e9)
    assert again["design"] == better and again["found_by"] is None and again["local"]["centre"] == max(values)
    assert {n["parameter"] for n in again["local"]["neighbours"] + again["local"]["skipped"]} == set(study.names)
    monkeypatch.setattr(studies_cli, "get_study", lambda name: plan)  # this plan verifies on coarse, not paper
    capsys.readouterr()
    assert main(["studies", "verify", plan.name, "--workspace", str(tmp_path / "ws"), "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert f"design: A1 = {better[0]:.4g}, A2 = {better[1]:.4g}, phi2 = {better[2]:.4g} scores {max(values):.6g} " \
           "on surrogate, the best of" in out
    assert "(evaluated by no search: a verification's neighbour; the search's own best scores " \
           f"{max(searched):.6g})" in out


def test_a_verification_after_a_solver_change_compares_the_neighbours_with_the_centre_on_the_new_solver(
        tmp_path, monkeypatch):
    """The search's results and a later verification may come from different solvers (the store serves a result
    only to the solver that computed it). A new solver that raises every objective of the search grid by the same
    factor, enough to lift each neighbour above the search's own value of the centre, leaves the local check's
    verdict unchanged: the centre is evaluated again by the new solver and the neighbours are compared with that."""

    from swimopt.optim import backends, store as store_module
    from swimopt.optim.paper_studies import optimum_by_grid, results_table, verification_status
    from swimopt.optim.verify import verify_job

    job_dir = tmp_path / "ws" / "testA-efficiency"
    searched_testA(job_dir, updates=30)
    before = verify_job(job_dir, grid="coarse", workers=1)
    local = before["local"]
    assert local["centre"] == before["search"]["objective"]  # the same solver: the search's own result
    assert len(local["improving"]) < len(local["neighbours"])
    factor = 1.01 * local["centre"] / min(n["objective"] for n in local["neighbours"])
    assert factor > 1.0

    inline_map = backends.InlineBackend.map

    def scaled(self, tasks):
        for i, record in inline_map(self, tasks):
            yield i, {**record, "efficiency": factor * record["efficiency"]}

    monkeypatch.setattr(backends.InlineBackend, "map", scaled)
    monkeypatch.setattr(store_module, "solver_fingerprint", lambda: "a newer solver")
    plan, workspace = PaperStudy("testA", "efficiency", verify_grid="coarse"), tmp_path / "ws"

    def stale():
        store = store_module.Store(workspace, readonly=True)
        try:
            return verification_status(store, plan, workspace)["stale"] or ""
        finally:
            store.close()

    assert "another version of the solver" in stale()  # `swimopt studies` says so, and ship refuses it
    after = verify_job(job_dir, grid="coarse", workers=1)
    assert "another version of the solver" not in stale() and after["solver"] == "a newer solver"
    assert after["design"] == before["design"] and after["search"]["objective"] == after["local"]["centre"]
    assert after["local"]["centre"] == pytest.approx(factor * local["centre"], rel=1e-12)
    assert all(n["objective"] > before["search"]["objective"] for n in after["local"]["neighbours"])
    assert after["local"]["improving"] == local["improving"]
    assert after["local"]["local_optimum"] == local["local_optimum"]
    # the results table gives the search's best as the search evaluated it and, beside it, as the solver of the
    # verification evaluated it again; that row stands for the study's optimum on the grid
    store = store_module.Store(workspace, readonly=True)
    rows = results_table(store, plan, workspace)
    store.close()
    searched, again = (r for r in rows if r["fidelity"] == after["search"]["grid"])
    assert (searched["stage"], again["stage"]) == ("search", "best stored") and "evaluated again" in again["source"]
    assert searched["params"] == again["params"] == after["params"]
    assert searched["efficiency"] == before["search"]["objective"]
    assert again["efficiency"] == after["search"]["objective"] == pytest.approx(factor * searched["efficiency"])
    assert optimum_by_grid(rows)[after["search"]["grid"]] is again


def test_after_a_solver_change_the_verification_goes_on_from_the_best_design_an_earlier_solver_found(
        tmp_path, monkeypatch):
    """A verification climbs through the store: its improving neighbour is the next verification's centre. After a
    solver change the store serves nothing of the old solver's, so without more the climb would start again from
    the search's own best; instead the best design of each earlier solver is evaluated again by the new one and
    competes, and the climb goes on from where it was (here the new solver agrees with the old one, so that design
    stays the best)."""
    from swimopt.optim import store as store_module
    from swimopt.optim.store import Store
    from swimopt.optim.verify import best_stored, verify_job

    job_dir = tmp_path / "ws" / "testA-efficiency"
    searched_testA(job_dir, updates=2)
    first = verify_job(job_dir, grid="coarse", workers=1)
    assert not first["local"]["local_optimum"] and first["verify"] is None  # a neighbour improved: no fluid run
    climbed = max((n for n in first["local"]["neighbours"]), key=lambda n: n["objective"])
    monkeypatch.setattr(store_module, "solver_fingerprint", lambda: "a newer solver")
    spec = JobSpec.from_dict(Store(tmp_path / "ws").job("testA-efficiency")["spec"])
    store = Store(tmp_path / "ws")
    assert best_stored(store, spec, "surrogate")[0] is None  # nothing by the new solver yet
    store.close()
    after = verify_job(job_dir, grid="coarse", workers=1)
    assert after["design"] == climbed["design"] != first["design"]
    assert after["local"]["centre"] == pytest.approx(climbed["objective"], rel=1e-12)
    assert after["job_best"]["design"] == first["job_best"]["design"]  # the search's own best, evaluated again


def test_the_stores_best_design_of_a_study_ignores_the_other_swimmers_in_the_workspace(tmp_path):
    """One workspace holds the searches of every study: the best design of eq5 (five links) that the store holds
    is among eq5's own evaluations, never read off a three-link record, and the other way round; reading a design
    off another swimmer is a clear error."""
    from swimopt.optim.store import Store
    from swimopt.optim.verify import best_stored

    specs = {}
    for preset in ("ref3", "eq5"):
        specs[preset] = JobSpec(study=load_preset(preset).with_objective("efficiency"), strategy="source", updates=2)
        run_job(specs[preset], tmp_path / f"{preset}-efficiency")
    store = Store(tmp_path, readonly=True)
    try:
        for preset, spec in specs.items():
            own = [e for e in read_history(tmp_path / f"{preset}-efficiency") if e["type"] == "evaluation"]
            best, seen = best_stored(store, spec, "surrogate")
            assert seen == len({tuple(e["design"]) for e in own})
            assert best["objective"] == max(e["objective"] for e in own)
            assert len(best["design"]) == len(spec.study.names)
    finally:
        store.close()
    ref3, eq5 = (specs[p].study for p in ("ref3", "eq5"))
    with pytest.raises(ConfigError, match="body = '3 links': must have the 5 links of preset eq5's swimmer"):
        eq5.design_of(ref3.body, ref3.gait)
