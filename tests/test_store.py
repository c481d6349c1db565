"""The workspace store under faults: a damaged, empty, foreign, older or newer swimopt.db is refused with one line
naming the file and what to do (never replaced, never a traceback), an older layout is migrated, a read-only store
can be listed, and the evaluation cache never serves a result of another solver."""
import json
import os
import shutil
import sqlite3
from pathlib import Path

import pytest

from swimopt.app.cli import main
from swimopt.optim import store as store_module
from swimopt.optim.jobs import JobSpec, run_job
from swimopt.optim.store import (DB_NAME, SCHEMA_VERSION, Store, evaluation_key, pid_alive, solver_fingerprint,
                                 source_fingerprint)
from swimopt.optim.study import load_preset
from swimopt.solver.errors import ConfigError

SPEC = JobSpec(study=load_preset("testA"), strategy="source", updates=2)


@pytest.fixture(scope="module")
def good_store(tmp_path_factory):
    """A workspace with one finished surrogate job (its store closed cleanly)."""
    ws = tmp_path_factory.mktemp("ws")
    assert run_job(SPEC, ws / "job").status == "finished"
    return ws


def _fault(kind: str, path: Path) -> None:
    data = path.read_bytes()
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "half":
        path.write_bytes(data[: len(data) // 2])
    elif kind == "garbage header":
        path.write_bytes(b"\x13\x37" * 50 + data[100:])
    elif kind == "text file":
        path.write_text("these are my notes\n")
    elif kind == "zeroed page":  # the second page (the first table's root) is zeroed: the header still looks right
        page = int.from_bytes(data[16:18], "big")
        path.write_bytes(data[:page] + bytes(page) + data[2 * page:])


FAULTS = ["empty", "half", "garbage header", "text file", "zeroed page"]


@pytest.mark.parametrize("kind", FAULTS)
@pytest.mark.parametrize("command", [["jobs", "--workspace", "{ws}"], ["kill", "job", "--workspace", "{ws}"],
                                     ["optimize", "--out", "{ws}/job", "--resume"],
                                     ["optimize", "--preset", "testA", "--updates", "1", "--out", "{ws}/other"]])
def test_a_damaged_store_is_refused_with_one_line_and_left_as_it_was(good_store, tmp_path, capsys, kind, command):
    ws = tmp_path / "ws"
    shutil.copytree(good_store, ws)
    db = ws / DB_NAME
    _fault(kind, db)
    before = db.read_bytes()
    assert main([a.format(ws=ws) for a in command]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(db) in err and "backup" in err, err
    assert db.read_bytes() == before  # never replaced, never "repaired"
    assert not (ws / "other").exists()


def test_creating_a_store_never_leaves_an_empty_file_and_reopens(tmp_path):
    store = Store(tmp_path / "new")
    assert (tmp_path / "new" / DB_NAME).stat().st_size > 0
    assert store.db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert sorted(p.name for p in (tmp_path / "new").iterdir()) == [DB_NAME, f"{DB_NAME}-shm", f"{DB_NAME}-wal"]
    store.close()
    assert Store(tmp_path / "new").jobs() == []


def _old_layout_store(ws: Path) -> None:
    """A store as the first, unversioned swimopt wrote it (user_version 0, the options in a column `grid`)."""
    ws.mkdir()
    db = sqlite3.connect(ws / DB_NAME)
    db.executescript("""
        CREATE TABLE jobs (id TEXT PRIMARY KEY, name TEXT, spec TEXT, status TEXT, phase TEXT, pid INTEGER,
            progress REAL, best_objective REAL, evaluations TEXT, out_dir TEXT, created TEXT, updated TEXT, error TEXT);
        CREATE TABLE results (key TEXT PRIMARY KEY, fidelity TEXT, grid TEXT, cycles INTEGER, body TEXT, gait TEXT,
            metrics TEXT, status TEXT, wall_s REAL, worker TEXT, created TEXT);
        CREATE TABLE events (job_id TEXT, seq INTEGER, type TEXT, payload TEXT, PRIMARY KEY (job_id, seq));
        CREATE TABLE checkpoints (job_id TEXT, seq INTEGER, payload TEXT, created TEXT, PRIMARY KEY (job_id, seq));""")
    db.execute("INSERT INTO jobs VALUES ('old', 'old', ?, 'finished', 'done', NULL, 1.0, 0.5, '{\"surrogate\": 8}', "
               "?, '2026-01-01', '2026-01-01', NULL)", (json.dumps(SPEC.to_dict()), str(ws / "old")))
    db.execute("INSERT INTO results VALUES ('k', 'surrogate', '{}', 30, '{}', '{}', '{\"status\": \"ok\"}', 'ok', "
               "0.1, 'w', '2026-01-01')")
    db.commit()
    db.close()


def test_an_unversioned_store_is_migrated_and_keeps_its_jobs(tmp_path, capsys):
    """Migrated by the first command that opens it, a listing too (it opens the store read-only, and migrates it
    through a connection of its own: so does `swimopt studies run`, which looks before it runs)."""
    _old_layout_store(tmp_path / "ws")
    assert main(["jobs", "--workspace", str(tmp_path / "ws"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)[0]["id"] == "old"
    store = Store(tmp_path / "ws")
    assert store.db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    columns = [r[1] for r in store.db.execute("PRAGMA table_info(results)")]
    assert "fidelity_options" in columns and "grid" not in columns and "solver" in columns
    assert "process" in [r[1] for r in store.db.execute("PRAGMA table_info(jobs)")]
    assert [j["id"] for j in store.jobs()] == ["old"] and store.count_results() == 1
    store.close()
    assert main(["jobs", "--workspace", str(tmp_path / "ws"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)[0]["id"] == "old"


def test_an_older_store_that_cannot_be_written_here_is_refused_with_one_line_and_left_as_it_was(
        tmp_path, capsys, monkeypatch):
    _old_layout_store(tmp_path / "ws")
    before = (tmp_path / "ws" / DB_NAME).read_bytes()
    monkeypatch.setattr(store_module.os, "access", lambda path, mode: False)  # as for a user without write access
    assert main(["jobs", "--workspace", str(tmp_path / "ws")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "schema version 0" in err and "cannot be migrated here" in err, err
    assert (tmp_path / "ws" / DB_NAME).read_bytes() == before


def test_a_store_of_a_newer_schema_is_refused(tmp_path):
    Store(tmp_path).close()
    db = sqlite3.connect(tmp_path / DB_NAME)
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    db.close()
    with pytest.raises(ConfigError, match="newer than this swimopt"):
        Store(tmp_path)


def test_a_sqlite_file_that_is_not_a_swimopt_store_is_refused(tmp_path):
    db = sqlite3.connect(tmp_path / DB_NAME)
    db.execute("CREATE TABLE photos (name TEXT)")
    db.close()
    with pytest.raises(ConfigError, match="not a swimopt store"):
        Store(tmp_path)


def test_a_read_only_store_lists_its_jobs_and_refuses_writes(good_store, tmp_path, capsys):
    ws = tmp_path / "ro"
    shutil.copytree(good_store, ws)
    for path in [*ws.rglob("*"), ws]:
        path.chmod(0o555 if path.is_dir() else 0o444)
    try:
        store = Store(ws, readonly=True)
        assert [j["id"] for j in store.jobs()] == ["job"] and store.events("job")
        with pytest.raises(ConfigError, match="read-only"):
            store.update_job("job", status="running")
        with pytest.raises(sqlite3.OperationalError, match="readonly"):  # read-only down to SQLite itself
            store.db.execute("DELETE FROM jobs")
        store.close()
        assert main(["jobs", "--workspace", str(ws)]) == 0
        assert "finished" in capsys.readouterr().out
    finally:
        for path in [ws, *ws.rglob("*")]:
            path.chmod(0o755 if path.is_dir() else 0o644)


def test_the_evaluation_key_holds_the_solver_and_the_solver_hash_follows_its_source(tmp_path):
    args = ("surrogate", "{}", 30, {"major_axes": [1, 1, 1]}, {"amplitudes": [0.5, 0.5]})
    assert evaluation_key(*args) == evaluation_key(*args, solver=solver_fingerprint())
    assert evaluation_key(*args, solver="another") != evaluation_key(*args)
    tree = tmp_path / "solver"
    shutil.copytree(Path(__import__("swimopt.solver").solver.__file__).parent, tree,
                    ignore=shutil.ignore_patterns("__pycache__"))
    before = source_fingerprint([(tree, "*.py")])
    assert before == source_fingerprint([(Path(__import__("swimopt.solver").solver.__file__).parent, "*.py")])
    metrics = tree / "metrics.py"
    metrics.write_text(metrics.read_text() + "\n# a changed solver\n")
    assert source_fingerprint([(tree, "*.py")]) != before


def test_the_runner_keys_every_result_by_this_solver(good_store):
    store = Store(good_store, readonly=True)
    rows = store.db.execute("SELECT key, fidelity, fidelity_options, cycles, body, gait, solver FROM results").fetchall()
    assert rows
    for key, fidelity, options, cycles, body, gait, solver in rows:
        assert solver == solver_fingerprint()
        assert key == evaluation_key(fidelity, options, cycles, json.loads(body), json.loads(gait), solver=solver)
    store.close()


def test_a_stored_result_is_served_with_the_asking_studys_speed_score(good_store, tmp_path):
    """W_target and the penalty are no part of an evaluation's key: a speed study with another W_target that asks
    for designs already in the store is served them (nothing computed again) with its own F_U = U_t - 10 (W_tot -
    W_target)^2 (Eq. 22), and a study with the stored W_target gets the stored value back exactly."""
    import numpy as np

    from swimopt.optim.backends import EnvSpec, make_backend
    from swimopt.optim.jobs.runner import evaluate_designs

    shutil.copytree(good_store, tmp_path / "ws")
    store = Store(tmp_path / "ws")
    stored = [(json.loads(g), json.loads(m)) for g, m in store.db.execute("SELECT gait, metrics FROM results")]
    for w_target in (0.5, 24.0):
        study = SPEC.study.with_objective("speed", w_target=w_target)
        designs = [[g["amplitudes"][0], g["amplitudes"][1]] for g, _ in stored]
        options = SPEC.evaluation_options("surrogate")
        backend = make_backend("local", EnvSpec("surrogate", study.case.to_dict(), study.objective.to_dict(), options))
        n = store.count_results()
        served = evaluate_designs(store, backend, study, "surrogate", options, designs)
        assert store.count_results() == n and all(r["cached"] for r in served)
        for (_, before), record in zip(stored, served):
            excess = max(before["work"] - w_target, 0.0)
            assert record["speed_score"] == pytest.approx(before["speed"] - 10.0 * excess**2, rel=1e-12)
            if w_target == 24.0:
                assert record["speed_score"] == before["speed_score"]
        assert w_target == 24.0 or any(np.greater(r["work"], w_target) for r in served)
    store.close()


@pytest.mark.parametrize("payload", ["{garbage", "[]", '{"a": 1}',
                                     '{"seq": 1, "counts": {}, "best": null, "total_updates": 1, "phase_index": 0, '
                                     '"phase_complete": false, "optimizer": {"bad": 1}}'])
def test_a_damaged_checkpoint_is_refused_with_one_line_and_overwrite_starts_again(tmp_path, capsys, payload):
    """Garbage inside an intact store file (a job's checkpoint): resume names it and changes nothing; --overwrite
    runs the job again from its cached evaluations."""
    ws = tmp_path / "ws"
    assert run_job(SPEC, ws / "job").status == "finished"
    db = sqlite3.connect(ws / DB_NAME)
    with db:
        db.execute("UPDATE checkpoints SET payload = ?", (payload,))
        db.execute("UPDATE jobs SET status = 'interrupted'")
    db.close()
    history = (ws / "job" / "history.jsonl").read_text()
    assert main(["optimize", "--out", f"{ws}/job", "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("swimopt: error: checkpoint") and "--overwrite" in err, err
    assert (ws / "job" / "history.jsonl").read_text() == history
    assert main(["optimize", "--preset", "testA", "--updates", "2", "--out", f"{ws}/job", "--overwrite"]) == 0
    def evaluations(text):
        return [(e["params"], e["objective"]) for e in map(json.loads, text.splitlines()) if e["type"] == "evaluation"]

    assert evaluations((ws / "job" / "history.jsonl").read_text()) == evaluations(history)  # the same job again


def test_a_process_reaped_between_the_signal_and_the_proc_read_is_dead(monkeypatch):
    """`pid_alive` signals the pid, then reads /proc/<pid>/stat to tell a zombie from a live process; a parent that
    reaps the zombie in between (a job manager's reaper thread, right after kill -9) removes the file. The process is
    gone: dead, not alive (an "alive" here showed a killed job as running and refused its resume)."""
    def reaped(path, *args, **kwargs):
        raise FileNotFoundError(path)

    assert pid_alive(os.getpid())
    monkeypatch.setattr(store_module, "open", reaped, raising=False)
    assert not pid_alive(os.getpid())
