"""Jobs: strategies, the persistent store and its evaluation cache, resume after a crash or kill -9, background
jobs, and the evaluation backends' fault rule."""
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from swimopt.optim import store as store_module
from swimopt.optim.backends import EnvSpec, InlineBackend, LocalBackend
from swimopt.optim.gaitfile import GaitFile
from swimopt.optim.jobs import JobManager, JobSpec, export_gait, read_history, run_job
from swimopt.optim.jobs.runner import Cancelled
from swimopt.optim.store import pid_alive as _alive
from swimopt.optim.store import Store
from swimopt.optim.study import load_preset
from swimopt.solver.body import BodyConfig
from swimopt.solver.errors import ConfigError
from swimopt.solver.gait import GaitConfig
from support import pool_workers, wait_until


def spec(strategy="ctl", preset="ref3", **kw):
    kw.setdefault("target_grid", "surrogate")
    kw.setdefault("middle_grid", "surrogate")
    kw.setdefault("updates", 40)
    kw.setdefault("target_updates", 6)
    return JobSpec(study=load_preset(preset), strategy=strategy, **kw)


def comparable(events):
    """History without what legitimately differs between runs (timings, cache hits, process ids)."""
    out = []
    for e in events:
        e = json.loads(json.dumps(e))
        if e["type"] == "evaluation":
            for key in ("wall_s", "cached", "worker"):
                e["metrics"].pop(key, None)
        out.append(e)
    return out


class CrashAfter:
    """A reporter that simulates a crash (KeyboardInterrupt) after n evaluations."""

    def __init__(self, n):
        self.n = n

    def on_evaluation(self, event):
        self.n -= 1
        if self.n == 0:
            raise KeyboardInterrupt

    def on_update(self, event):
        pass


@pytest.mark.parametrize("strategy,crash_at", [("ctl", 45), ("ctl", 333), ("chain", 450), ("cmaes-warm", 100),
                                             ("target", 20)])
def test_resumed_job_equals_uninterrupted_job(tmp_path, strategy, crash_at):
    js = spec(strategy)
    whole = run_job(js, tmp_path / "a" / "whole")
    assert whole.status == "finished"
    with pytest.raises(KeyboardInterrupt):
        run_job(js, tmp_path / "b" / "job", reporter=CrashAfter(crash_at))
    assert Store(tmp_path / "b").job("job")["status"] == "interrupted"
    resumed = run_job(None, tmp_path / "b" / "job", resume=True)
    assert resumed.status == "finished"
    assert comparable(read_history(tmp_path / "b" / "job")) == comparable(read_history(tmp_path / "a" / "whole"))
    events = Store(tmp_path / "b").events("job")
    assert comparable(events) == comparable(read_history(tmp_path / "a" / "whole"))
    # the evaluations of the interrupted update were served from the store, not computed again
    assert any(e["metrics"]["cached"] for e in events if e["type"] == "evaluation")


def test_ctl_switches_when_alpha_falls_below_alpha_c(tmp_path):
    result = run_job(spec("ctl", alpha_c=0.3, updates=200), tmp_path / "ctl")
    events = read_history(tmp_path / "ctl")
    updates = [e for e in events if e["type"] == "update"]
    source = [u for u in updates if u["phase"] == "source"]
    target = [u for u in updates if u["phase"] == "target"]
    assert source[-1]["stats"]["policy/alpha"] < 0.3 <= min(u["stats"]["policy/alpha"] for u in source[:-1])
    assert len(target) == 6
    switch = [e for e in events if e["type"] == "phase" and e["phase"] == "target"][0]
    assert switch["start"] == "transfer" and len(switch["previous_spreads"]) == len(source) + 1
    # the target policy starts where the source policy ended (weights copied)
    first_target = [e for e in events if e["type"] == "evaluation" and e["phase"] == "target"]
    assert np.allclose(np.mean([e["design"] for e in first_target], 0), source[-1]["stats"]["policy/mean"], atol=0.25)
    assert result.status == "finished"
    # the job's best is the target task's (a surrogate objective does not compare with a fluid one), as the export's
    targets = [e for e in events if e["type"] == "evaluation" and e["phase"] == "target"]
    best_target = max(e["objective"] for e in targets)
    assert result.best["phase"] == "target" and result.best["objective"] == best_target
    assert Store(tmp_path).job("ctl")["best_objective"] == best_target == updates[-1]["best_objective"]
    assert GaitFile.read(tmp_path / "ctl" / "best_gait.json").to_dict()["objective"]["value"] == best_target


def test_a_resumed_job_takes_its_best_from_the_current_phases_evaluations(tmp_path):
    """The best of a resumed job is its current phase's best evaluation, whatever the checkpoint says: a store written
    by an older swimopt holds the best over all phases there (here a source-phase event made the largest)."""
    with pytest.raises(KeyboardInterrupt):
        run_job(spec("ctl"), tmp_path / "job", reporter=CrashAfter(333))  # 40 x 8 source evaluations, then target
    store = Store(tmp_path)
    stale = next(e for e in store.events("job") if e["type"] == "evaluation" and e["phase"] == "source")
    stale = {**stale, "objective": 1e9}
    (seq, payload), = store.db.execute("SELECT seq, payload FROM checkpoints WHERE job_id = 'job' "
                                       "ORDER BY seq DESC LIMIT 1").fetchall()
    store.db.execute("UPDATE checkpoints SET payload = ? WHERE job_id = 'job' AND seq = ?",
                     (json.dumps({**json.loads(payload), "best": stale}), seq))
    store.db.commit()
    store.close()
    result = run_job(None, tmp_path / "job", resume=True)
    targets = [e["objective"] for e in Store(tmp_path).events("job")
               if e["type"] == "evaluation" and e["phase"] == "target"]
    assert result.best["phase"] == "target" and result.best["objective"] == max(targets)
    assert Store(tmp_path).job("job")["best_objective"] == max(targets)
    assert GaitFile.read(tmp_path / "job" / "best_gait.json").to_dict()["objective"]["value"] == max(targets)


def test_chain_transfers_twice_each_time_alpha_falls_below_alpha_c(tmp_path):
    js = spec("chain", alpha_c=0.3, updates=200, middle_updates=200)
    assert [(p.task, p.start, p.stop_alpha) for p in js.phases()] == [
        ("source", "fresh", 0.3), ("middle", "transfer", 0.3), ("target", "transfer", None)]
    result = run_job(js, tmp_path / "chain")
    events = read_history(tmp_path / "chain")
    updates = [e for e in events if e["type"] == "update"]
    for task in ("source", "middle"):  # each of the first two phases ends at its first update with alpha < alpha_c
        alphas = [u["stats"]["policy/alpha"] for u in updates if u["phase"] == task]
        assert alphas[-1] < 0.3 <= min(alphas[:-1])
    assert len([u for u in updates if u["phase"] == "target"]) == 6
    middle = [u for u in updates if u["phase"] == "middle"]
    switches = {e["phase"]: e for e in events if e["type"] == "phase"}
    assert switches["middle"]["start"] == switches["target"]["start"] == "transfer"
    # alpha of the middle phase is measured from the transferred policy's own spread: it starts at 1
    assert len(switches["target"]["previous_spreads"]) == len(middle) + 1
    # the target phase's first population is drawn from the policy the middle phase ended with
    targets = [e for e in events if e["type"] == "evaluation" and e["phase"] == "target"]
    first_target = [e["design"] for e in targets if e["update"] == targets[0]["update"]]
    assert len(first_target) == js.population_size
    assert np.allclose(np.mean(first_target, 0), middle[-1]["stats"]["policy/mean"], atol=0.25)
    assert result.status == "finished"


def test_a_target_phase_with_patience_ends_once_its_best_stops_rising(tmp_path):
    """With `target_patience`, the target phase ends at the first update after which its best has gained at most
    `target_min_gain` over that many updates, and not before; a job interrupted in that phase and resumed ends at
    the same update (the bests are rebuilt from the stored evaluations)."""
    from swimopt.optim.jobs.runner import phase_bests

    js = spec("ctl", target_updates=200, target_patience=3, target_min_gain=1e-3)
    phase = js.phases()[-1]
    assert (phase.task, phase.patience, phase.min_gain) == ("target", 3, 1e-3)
    run_job(js, tmp_path / "a" / "whole")
    events = read_history(tmp_path / "a" / "whole")
    bests = phase_bests(events, "target")
    target = [e for e in events if e["type"] == "evaluation" and e["phase"] == "target"]
    assert bests == list(np.maximum.accumulate([max(e["objective"] for e in target if e["update"] == u)
                                                for u in range(1, len(bests) + 1)]))
    assert 3 < len(bests) < 200 and bests[-1] - bests[-4] <= 1e-3 * abs(bests[-4])
    assert not any(phase.plateaued(bests[:k]) for k in range(1, len(bests)))
    crash_at = sum(1 for e in events if e["type"] == "evaluation") - len(target) + len(target) // 2
    with pytest.raises(KeyboardInterrupt):
        run_job(js, tmp_path / "b" / "job", reporter=CrashAfter(crash_at))
    run_job(None, tmp_path / "b" / "job", resume=True)
    assert comparable(read_history(tmp_path / "b" / "job")) == comparable(events)


def test_the_plateau_rule_on_ref3_efficiencys_default_phase():
    """The rule replayed on the best after each of ref3-efficiency's 10 `default` updates (its search ran them all):
    with a patience of 3 updates and a 0.1 % gain it would have ended after update 5, with 0.016480, 99.6 % of the
    0.016540 the 10 updates found. A best that is negative (a speed score under its work penalty) rises the same
    way; updates whose evaluations all failed have no best and never end a phase."""
    from swimopt.optim.jobs.spec import Phase

    bests = [0.016426, 0.016480, 0.016480, 0.016480, 0.016480, 0.016488, 0.016488, 0.016540, 0.016540, 0.016540]
    rule = Phase("target", "default", "ppo", 10, patience=3, min_gain=1e-3)
    assert [k for k in range(1, 11) if rule.plateaued(bests[:k])] == [5, 6, 7]
    assert not Phase("target", "default", "ppo", 10).plateaued(bests)
    assert rule.plateaued([-2.0, -1.9995, -1.999, -1.9985]) and not rule.plateaued([-2.0, -1.99, -1.98, -1.97])
    assert not rule.plateaued([None, None, None, None])


def test_chain_needs_a_middle_grid_other_than_its_target():
    with pytest.raises(ConfigError, match="middle_grid"):
        spec("chain", middle_grid="default", target_grid="default")
    with pytest.raises(ConfigError, match="middle_grid"):
        spec("chain", middle_grid="fine")


def test_a_moved_workspace_resumes_its_jobs(tmp_path):
    """Job directories are stored relative to the workspace: a workspace copied elsewhere (another machine, a
    repository) resumes there, and the store names no directory of the original place."""
    import shutil

    with pytest.raises(KeyboardInterrupt):
        run_job(spec("ctl"), tmp_path / "a" / "job", reporter=CrashAfter(45))
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    shutil.rmtree(tmp_path / "a")
    for path in (tmp_path / "b").rglob("*"):
        assert path.is_dir() or str(tmp_path).encode() not in path.read_bytes(), path
    assert Store(tmp_path / "b").job("job")["out_dir"] == str(tmp_path / "b" / "job")
    resumed = run_job(None, tmp_path / "b" / "job", resume=True)
    assert resumed.status == "finished" and (tmp_path / "b" / "job" / "best_gait.json").exists()
    whole = run_job(spec("ctl"), tmp_path / "c" / "whole")
    assert comparable(read_history(tmp_path / "b" / "job")) == comparable(read_history(tmp_path / "c" / "whole"))
    assert whole.status == "finished"


def test_frames_left_by_evaluations_that_never_returned_are_removed(tmp_path):
    """An evaluation cut off in flight (a crash, a cancel, a timeout, a killed worker) leaves its frames directory
    without a record naming it; the next update of the job removes it, so a job's disk use stays one frames
    directory per update."""
    with pytest.raises(KeyboardInterrupt):
        run_job(spec("ctl"), tmp_path / "job", reporter=CrashAfter(45))
    orphan = tmp_path / "job" / "frames" / "0123abcd"
    orphan.mkdir(parents=True)
    (orphan / "000000.npz").write_bytes(b"a frame of an evaluation killed in flight")
    assert run_job(None, tmp_path / "job", resume=True).status == "finished"
    assert not orphan.exists()


def test_identical_evaluations_are_served_from_the_store(tmp_path):
    js = spec("source", preset="testA", updates=5)
    run_job(js, tmp_path / "first")
    store = Store(tmp_path)
    n = store.count_results()
    run_job(js, tmp_path / "second")
    assert store.count_results() == n
    evals = [e for e in read_history(tmp_path / "second") if e["type"] == "evaluation"]
    assert evals and all(e["metrics"]["cached"] for e in evals)
    first = [e for e in read_history(tmp_path / "first") if e["type"] == "evaluation"]
    assert [e["objective"] for e in evals] == [e["objective"] for e in first]


def test_export_prefers_the_target_task_and_counts_fidelities(tmp_path):
    run_job(spec("ctl"), tmp_path / "j")
    gf = export_gait(tmp_path / "j")
    events = [e for e in read_history(tmp_path / "j") if e["type"] == "evaluation"]
    best_target = max((e for e in events if e["phase"] == "target"), key=lambda e: e["objective"])
    assert gf.objective.value(gf.metrics) == best_target["objective"]
    assert gf.provenance["evaluations"] == {"surrogate": len(events)} and gf.provenance["seed"] == 0


def test_background_job_kill_minus_9_then_resume(tmp_path):
    manager = JobManager(tmp_path)
    js = spec("ctl", updates=200, target_updates=10)
    job = manager.start(js, "bg")
    assert manager.get(job).status == "running"
    assert wait_until(lambda: len(manager.history(job)) > 60, 180)  # a loaded machine starts it slowly
    pid = manager.store.job(job)["pid"]
    os.kill(pid, signal.SIGKILL)
    assert wait_until(lambda: manager.get(job).status == "interrupted", 20)
    seen = manager.history(job)
    assert seen and seen == manager.history(job, -1)[: len(seen)]
    manager.resume(job)
    info = manager.wait(job, 120)
    assert info.status == "finished" and info.progress == 1.0
    reference = run_job(js, tmp_path / "ref")
    assert reference.status == "finished"
    assert comparable(manager.history(job)) == comparable(read_history(tmp_path / "ref"))
    later = manager.history(job, since=10)
    assert later[0]["seq"] == 11


def test_a_job_whose_pid_now_belongs_to_another_process_resumes_and_that_process_is_left_alone(tmp_path, capsys):
    """A workspace copied from another machine while its job ran (or kept across a reboot): its row says running,
    in a process whose pid here belongs to an unrelated process. The job lists as interrupted, `swimopt kill`
    signals nothing, and the job resumes to the uninterrupted job's history. The same row naming that process as
    the one that claimed it (its boot and start time) is running, and `kill` stops it."""
    from swimopt.app.cli import main
    js = spec("ctl")
    whole = run_job(js, tmp_path / "a" / "whole")
    with pytest.raises(KeyboardInterrupt):
        run_job(js, tmp_path / "b" / "job", reporter=CrashAfter(45))
    ws = tmp_path / "b"
    unrelated = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        Store(ws).update_job("job", status="running", pid=unrelated.pid, process="another-machine/12345")
        assert JobManager(ws).get("job").status == "interrupted"
        assert main(["kill", "job", "--workspace", str(ws)]) == 1
        assert "not running (interrupted)" in capsys.readouterr().out
        JobManager(ws).cancel("job")
        time.sleep(0.5)
        assert unrelated.poll() is None  # no SIGTERM reached it
        assert run_job(None, ws / "job", resume=True).status == whole.status == "finished"
        assert comparable(Store(ws).events("job")) == comparable(read_history(tmp_path / "a" / "whole"))

        Store(ws).update_job("job", status="running", pid=unrelated.pid,
                             process=store_module.process_identity(unrelated.pid))
        assert JobManager(ws).get("job").status == "running"
        assert main(["kill", "job", "--workspace", str(ws)]) == 0
        assert unrelated.wait(10) == -signal.SIGTERM
    finally:
        unrelated.kill()
        unrelated.wait()


def test_cancel_a_running_job(tmp_path):
    manager = JobManager(tmp_path)
    job = manager.start(spec("ctl", updates=400, target_updates=400, spread_tol=0.0, alpha_c=1e-9))
    assert wait_until(lambda: len(manager.history(job)) > 20, 180)
    manager.cancel(job)
    info = manager.wait(job, 30)
    assert info.status == "cancelled" and "cancelled" in info.error
    assert [j.id for j in manager.list()] == [job]


def test_a_cancel_that_lands_inside_a_store_transaction_still_ends_the_job_cancelled(tmp_path, monkeypatch):
    """SIGTERM raises `Cancelled` wherever the job is, also between a store transaction's BEGIN and the end of its
    `__enter__`, out of the `with` block's reach. The job still ends `cancelled` (as another process reads the
    store), the interrupted update leaves none of its writes, and resuming gives the uninterrupted job's history:
    nothing lost, nothing counted twice."""
    js = spec("ctl")
    whole = run_job(js, tmp_path / "a" / "whole")
    enter, begun = store_module._Transaction.__enter__, []

    def signalled_enter(self):
        out = enter(self)
        if self.outer:  # this one issued the BEGIN
            begun.append(self.db.in_transaction)
            if len(begun) == 12:  # well into the job
                raise Cancelled()
        return out

    monkeypatch.setattr(store_module._Transaction, "__enter__", signalled_enter)
    cancelled = run_job(js, tmp_path / "b" / "job")
    monkeypatch.setattr(store_module._Transaction, "__enter__", enter)
    assert cancelled.status == "cancelled" and len(begun) == 12 and begun[-1]
    row = Store(tmp_path / "b").job("job")  # a fresh connection: what another process sees
    assert row["status"] == "cancelled" and row["pid"] is None
    kept = Store(tmp_path / "b").events("job")
    assert comparable(kept) == comparable(read_history(tmp_path / "a" / "whole"))[: len(kept)]
    assert run_job(None, tmp_path / "b" / "job", resume=True).status == whole.status == "finished"
    assert comparable(Store(tmp_path / "b").events("job")) == comparable(read_history(tmp_path / "a" / "whole"))


def test_cancelling_a_fluid_job_stops_its_evaluations_in_flight(tmp_path):
    """Cancelled while its worker is inside a 30-period `coarse` evaluation (a minute or more): the job stops within
    seconds instead of waiting for a result it would discard, and its worker is gone."""
    manager = JobManager(tmp_path)
    job = manager.start(JobSpec(study=load_preset("testA"), strategy="target", target_grid="coarse", target_updates=1,
                                workers=1, record_frames=False))
    pid = manager.store.job(job)["pid"]
    workers = []
    try:
        assert wait_until(lambda: pool_workers(pid), 120, step=0.5)
        workers = pool_workers(pid)
        time.sleep(5)  # the worker has built its grid and is stepping
        manager.cancel(job)
        info = manager.wait(job, 30)  # an evaluation takes over a minute: waiting for it would time out here
        assert info.status == "cancelled"
        assert [e["type"] for e in manager.history(job)] == ["phase"]  # no evaluation finished, none recorded
        assert wait_until(lambda: not any(_alive(w) for w in workers), 10)
    finally:  # whatever happened, leave no process behind
        for p in [pid, *workers]:
            if _alive(p):
                os.kill(p, signal.SIGKILL)


def test_job_spec_validation_names_the_field():
    from swimopt.solver.errors import ConfigError

    with pytest.raises(ConfigError, match="strategy = 'fast'"):
        spec("fast")
    with pytest.raises(ConfigError, match="target_grid = 'huge'"):
        spec("ctl", target_grid="huge")
    with pytest.raises(ConfigError, match="alpha_c"):
        spec("ctl", alpha_c=1.5)
    with pytest.raises(ConfigError, match="target_patience"):
        spec("ctl", target_patience=0)
    with pytest.raises(ConfigError, match="target_min_gain"):
        spec("ctl", target_min_gain=-0.1)
    assert JobSpec.from_dict(json.loads(json.dumps(spec().to_dict()))) == spec()


def test_early_stop_is_part_of_a_fluid_evaluations_key():
    """A job's --until-periodic is stored in full (tolerance, K, minimum) and enters its fluid evaluations' options,
    hence their key in the store: a run stopped when periodic is not served for a full-length one, or the reverse.
    Surrogate evaluations (every period the same) are unaffected; bad values name the field."""
    from swimopt.optim.store import evaluation_key
    from swimopt.solver.errors import ConfigError

    stopped = spec("target", until_periodic=0.01)
    assert stopped.until_periodic == {"tol": 0.01, "periods": 3, "min_cycles": 5}
    assert JobSpec.from_dict(json.loads(json.dumps(stopped.to_dict()))) == stopped
    assert stopped.evaluation_options("coarse")["until_periodic"] == stopped.until_periodic
    assert "until_periodic" not in spec("target").evaluation_options("coarse")
    assert stopped.evaluation_options("surrogate") == spec("target").evaluation_options("surrogate")
    body, gait = BodyConfig().to_dict(), GaitConfig((0.8, 0.6), (0.0, -1.0)).to_dict()
    keys = {evaluation_key("coarse", json.dumps(s.evaluation_options("coarse"), sort_keys=True), 30, body, gait)
            for s in (spec("target"), stopped, spec("target", until_periodic={"tol": 0.01, "periods": 2}))}
    assert len(keys) == 3
    with pytest.raises(ConfigError, match="until_periodic.tol = 0: must lie in"):
        spec("target", until_periodic=0)
    with pytest.raises(ConfigError, match="until_periodic.min_cycles = 2: must be from 4"):
        spec("target", until_periodic={"tol": 0.01, "min_cycles": 2})
    with pytest.raises(ConfigError, match="until_periodic.window"):
        spec("target", until_periodic={"tol": 0.01, "window": 2})


TASKS = [(BodyConfig(), GaitConfig((0.8, 0.6), (0.0, p))) for p in (-0.5, -1.0, -1.5, -2.0, -2.5)]
ENV = EnvSpec("surrogate", load_preset("ref3").case.to_dict(), {"kind": "efficiency"}, {"samples": 64})


def test_local_pool_gives_the_inline_results_and_survives_a_dead_worker():
    inline = dict(InlineBackend(ENV).map(TASKS))
    pool = LocalBackend(ENV, workers=2)
    try:
        first = dict(pool.map(TASKS))
        assert all(first[i]["speed"] == inline[i]["speed"] for i in range(len(TASKS)))
        assert all(":" in r["worker"] for r in first.values())
        for proc in list(pool.pool._processes.values()):  # a worker dies between batches
            proc.kill()
        second = dict(pool.map(TASKS))
        assert [second[i]["status"] for i in range(len(TASKS))] == ["ok"] * len(TASKS)
    finally:
        pool.close()


def test_local_pool_marks_a_timeout_as_failed_and_goes_on():
    pool = LocalBackend(ENV, workers=1, timeout_s=1e-3)  # a fresh worker takes longer than 1 ms to start
    try:
        records = dict(pool.map(TASKS[:2]))
        assert {r["status"] for r in records.values()} == {"timeout"}
        assert "no result within" in records[0]["reason"]
    finally:
        pool.close()


def test_cli_background_jobs_and_kill(tmp_path):
    ws = tmp_path / "ws"
    cli = [sys.executable, "-m", "swimopt.app.cli"]
    out = subprocess.run(cli + ["optimize", "--preset", "eq5", "--fidelity", "surrogate", "--updates", "5000",
                                "--population", "64", "--out", str(ws / "long"), "--background"],
                         capture_output=True, text=True)
    assert out.returncode == 0 and "running in the background" in out.stdout
    manager = JobManager(ws)
    assert wait_until(lambda: len(manager.history("long")) > 20, 60)
    listing = subprocess.run(cli + ["jobs", "--workspace", str(ws)], capture_output=True, text=True).stdout
    assert "long" in listing and "running" in listing
    kill = subprocess.run(cli + ["kill", "long", "--workspace", str(ws)], capture_output=True, text=True)
    assert kill.returncode == 0 and "--resume" in kill.stdout
    assert manager.wait("long", 30).status == "cancelled"
    as_json = json.loads(subprocess.run(cli + ["jobs", "--workspace", str(ws), "--json"], capture_output=True,
                                        text=True).stdout)
    assert as_json[0]["id"] == "long" and as_json[0]["status"] == "cancelled"


@pytest.mark.ray
def test_ray_backend_on_a_local_instance_retries_a_dead_actor():
    ray = pytest.importorskip("ray")
    from swimopt.optim.backends import RayBackend

    inline = dict(InlineBackend(ENV).map(TASKS))
    backend = RayBackend(ENV, workers=2)
    try:
        first = dict(backend.map(TASKS))
        assert all(first[i]["speed"] == inline[i]["speed"] for i in range(len(TASKS)))
        assert len({r["worker"] for r in first.values()}) == 2  # both actors worked
        ray.kill(backend.actors[0])  # a worker dies: its evaluation is retried on a fresh actor
        second = dict(backend.map(TASKS))
        assert [second[i]["status"] for i in range(len(TASKS))] == ["ok"] * len(TASKS)
    finally:
        backend.close()
        ray.shutdown()


def test_fluid_workers_share_the_cores():
    """A pool of fluid workers gives each its share of the threads (two workers on two cores: one thread each)
    instead of every Taichi runtime taking all cores; the surrogate and an explicit choice are left alone."""
    case = load_preset("ref3").case.to_dict()
    fluid = EnvSpec("coarse", case, {"kind": "efficiency"})
    assert fluid.with_threads(1).options["threads"] == 1
    assert fluid.with_threads(0).options["threads"] == 1
    assert EnvSpec("coarse", case, {"kind": "efficiency"}, {"threads": 2}).with_threads(1).options["threads"] == 2
    assert "threads" not in ENV.with_threads(1).options


@pytest.mark.ray
def test_ray_backend_runs_fluid_evaluations_on_a_two_node_cluster():
    """Two Ray nodes (separate raylets on this machine, one CPU each): the fluid actors land one per node, build
    their Taichi runtimes from the shipped code and return the same records as an inline evaluation."""
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    from swimopt.optim.backends import RayBackend

    spec = EnvSpec("coarse", load_preset("ref3").case.to_dict(), {"kind": "efficiency"}, {"cycles": 1})
    tasks = TASKS[:2]
    inline = dict(InlineBackend(spec).map(tasks))
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    backend = None
    try:
        backend = RayBackend(spec, workers=2, address=cluster.address)
        remote = dict(backend.map(tasks))
        assert len([n for n in ray.nodes() if n["Alive"]]) == 2
        assert len({r["ray_node"] for r in remote.values()}) == 2  # one actor per node
        for i in range(len(tasks)):
            assert remote[i]["status"] == "ok", remote[i]["reason"]
            assert remote[i]["speed"] == pytest.approx(inline[i]["speed"], rel=1e-6)
            assert remote[i]["work"] == pytest.approx(inline[i]["work"], rel=1e-6)
        # an actor that dies is replaced by one on one thread too (Ray reserved one CPU for it)
        ray.kill(backend.actors[0])
        again = dict(backend.map(tasks[:1]))
        assert again[0]["status"] == "ok"
        assert [ray.get(actor.threads.remote()) for actor in backend.actors] == [1, 1]
    finally:
        if backend is not None:
            backend.close()
        ray.shutdown()
        cluster.shutdown()


def test_a_running_job_is_never_run_twice_whatever_the_command(tmp_path, capsys):
    """While a background job runs, resuming it (in the foreground or the background) or overwriting it is
    refused with one line, and the job's history holds every event once."""
    from swimopt.app.cli import main

    manager = JobManager(tmp_path)
    job = manager.start(spec("ctl", updates=400, target_updates=400, spread_tol=0.0, alpha_c=1e-9), "busy")
    try:
        assert wait_until(lambda: len(manager.history(job)) > 20, 180)
        out = str(tmp_path / job)
        for argv in (["optimize", "--out", out, "--resume"], ["optimize", "--out", out, "--resume", "--background"],
                     ["optimize", "--preset", "ref3", "--out", out, "--overwrite"]):
            assert main(argv) == 2
            err = capsys.readouterr().err.strip()
            assert len(err.splitlines()) == 1 and "is running" in err, err
        with pytest.raises(ConfigError, match="is running"):
            run_job(None, out, resume=True)
        assert manager.get(job).status == "running"
    finally:
        manager.cancel(job)
    assert manager.wait(job, 30).status == "cancelled"
    seqs = [e["seq"] for e in read_history(tmp_path / job)]
    assert seqs == list(range(len(seqs)))  # one writer: every event once, in order


def test_a_cancelled_job_leaves_no_zombie_process(tmp_path):
    manager = JobManager(tmp_path)
    job = manager.start(spec("ctl", updates=400, target_updates=400, spread_tol=0.0, alpha_c=1e-9))
    assert wait_until(lambda: len(manager.history(job)) > 5, 60)
    pid = manager.store.job(job)["pid"]
    manager.cancel(job)
    assert manager.wait(job, 30).status == "cancelled"
    assert wait_until(lambda: not Path(f"/proc/{pid}").exists(), 10)  # reaped, not a zombie of this process


def test_a_study_without_a_feasible_gait_leaves_no_job_behind(tmp_path):
    study = load_preset("testA")
    empty = dataclasses.replace(study, constraints=(*study.constraints, "A1 <= -1"))
    with pytest.raises(ConfigError, match="contradict"):
        run_job(JobSpec(study=empty, strategy="source", updates=2), tmp_path / "job")
    assert Store(tmp_path).job("job") is None and not (tmp_path / "job").exists()
    assert run_job(JobSpec(study=study, strategy="source", updates=2), tmp_path / "job").status == "finished"


def test_an_export_names_no_path_of_the_job_directory(tmp_path):
    """A fluid evaluation's record names its frames directory (absolute, in the job directory); the exported gait
    file, meant to travel, leaves it out."""
    from swimopt.optim.jobs import gait_file

    run_job(spec("source", preset="testA", updates=2), tmp_path / "j")
    event = next(e for e in read_history(tmp_path / "j") if e["type"] == "evaluation")
    event["metrics"]["frames_file"] = str(tmp_path / "j" / "frames" / "0123")
    exported = gait_file(load_preset("testA"), event, 0, {"coarse": 1}).to_dict()
    assert "frames_file" not in exported["metrics"] and str(tmp_path) not in json.dumps(exported)


@pytest.mark.parametrize("optimizer", ["ppo", "cmaes"])
def test_a_search_started_at_a_design_samples_around_it_and_resumes_the_same(tmp_path, optimizer):
    """`start_design` (swimopt optimize --start-at): the first phase's policy (PPO) or search distribution (CMA-ES)
    is centred on the design, on a face of the set too (A2 = A1), so its first candidates lie around it rather
    than around the set's middle; the spec keeps it (JSON) and an interrupted job resumes to the same history."""
    from swimopt.optim.optimizer import start_optimizer

    study = load_preset("ref3")
    feasible = study.feasible_set()
    for design in ([0.9478, 0.8302, -1.832], [0.97, 0.97, -4.6], [1.0, 0.0, 0.0]):
        opt = start_optimizer(optimizer, feasible, 8, seed=0, centre=design)
        assert opt.mean_design() == pytest.approx(design, abs=1e-9) and opt.alpha() == 1.0
    start = (0.9478, 0.8302, -1.832)
    js = JobSpec(study=study, strategy="source" if optimizer == "ppo" else "cmaes", target_grid="surrogate",
                 updates=3, target_updates=3, start_design=start)
    assert JobSpec.from_dict(json.loads(json.dumps(js.to_dict()))) == js
    whole = run_job(js, tmp_path / "a" / "job")
    first = np.array([e["design"] for e in read_history(tmp_path / "a" / "job") if e["type"] == "evaluation"][:8])
    middle = feasible.map_numpy(np.zeros(feasible.latent_dim))
    distance = lambda x: np.abs((first.mean(0) - x) / feasible.extent).max()  # noqa: E731
    assert distance(np.array(start)) < 0.2 < distance(middle)
    with pytest.raises(KeyboardInterrupt):
        run_job(js, tmp_path / "b" / "job", reporter=CrashAfter(12))
    assert run_job(None, tmp_path / "b" / "job", resume=True).status == whole.status == "finished"
    assert comparable(read_history(tmp_path / "b" / "job")) == comparable(read_history(tmp_path / "a" / "job"))
