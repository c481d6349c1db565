"""The persistent store of a workspace: one SQLite database, `<workspace>/swimopt.db`.

Tables (schema version `SCHEMA_VERSION`, kept in `PRAGMA user_version`)
- `jobs`: one row per job (spec, status, phase, progress, best objective, evaluation counts, directory; while it
  runs, its process: `pid` and `process`, which tells that process from a later one given the same pid);
- `results`: every evaluation ever computed, keyed by what determines it (body, gait, fidelity, the fidelity's
  options, cycles and the solver's source, `solver_fingerprint()`): metrics, status, wall time, worker. An
  identical evaluation is served from here instead of recomputed; a changed solver computes it again;
- `events`: each job's history (evaluations and updates, the same dicts as `history.jsonl`), numbered by `seq`;
- `checkpoints`: each job's optimiser state after every update, as JSON.

Writes are committed as soon as they exist (grouped into one transaction where they belong together, e.g. an
update's events and its checkpoint); several job processes may share a workspace (WAL journal, busy timeout).
Nothing here is pickled: all payloads are JSON.

Opening checks the file before trusting it: an empty (0-byte) or damaged file (`PRAGMA quick_check`), a store of an
unknown schema or one that is not swimopt's is refused with a message naming the file and what to do, never
replaced. A store of the first, unversioned layout is migrated. A store the process may not write (a read-only
workspace) is opened read-only: listing and reading work, writing is refused with a clear message.
"""
from __future__ import annotations

import datetime as _dt
import functools
import hashlib
import json
import os
import sqlite3
import uuid
from pathlib import Path
from typing import Any, Iterable, Mapping

from swimopt.solver.errors import ConfigError

DB_NAME = "swimopt.db"
SCHEMA_VERSION = 2
_SQLITE_HEADER = b"SQLite format 3\x00"
_TABLES = ("jobs", "results", "events", "checkpoints")
_SCHEMA = """
CREATE TABLE jobs (
    id TEXT PRIMARY KEY, name TEXT, spec TEXT, status TEXT, phase TEXT, pid INTEGER, progress REAL,
    best_objective REAL, evaluations TEXT, out_dir TEXT, created TEXT, updated TEXT, error TEXT, process TEXT);
CREATE TABLE results (
    key TEXT PRIMARY KEY, fidelity TEXT, fidelity_options TEXT, cycles INTEGER, body TEXT, gait TEXT, metrics TEXT,
    status TEXT, wall_s REAL, worker TEXT, created TEXT, solver TEXT);
CREATE TABLE events (
    job_id TEXT, seq INTEGER, type TEXT, payload TEXT, PRIMARY KEY (job_id, seq));
CREATE TABLE checkpoints (
    job_id TEXT, seq INTEGER, payload TEXT, created TEXT, PRIMARY KEY (job_id, seq));
"""
# from each version to the next: 0, the first, unversioned layout, whose results' `grid` column held the fidelity's
# options; 1, whose jobs named their process by its pid alone
_MIGRATIONS = {0: ("ALTER TABLE results RENAME COLUMN grid TO fidelity_options",
                   "ALTER TABLE results ADD COLUMN solver TEXT"),
               1: ("ALTER TABLE jobs ADD COLUMN process TEXT",)}
_JOB_COLUMNS = ("id", "name", "spec", "status", "phase", "pid", "progress", "best_objective", "evaluations",
                "out_dir", "created", "updated", "error", "process")
_JOB_FIELDS = frozenset(_JOB_COLUMNS) - {"id", "created"}
CACHEABLE = ("ok", "diverged", "invalid")  # deterministic outcomes; timeouts and crashes are not cached
_WHAT_TO_DO = ("nothing was changed; restore it from a backup, or move it away (e.g. to swimopt.db.broken) to "
               "start an empty store (its jobs and cached evaluations are then no longer listed)")


def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


@functools.lru_cache(maxsize=1)
def solver_fingerprint() -> str:
    """A hash of what determines an evaluation's result besides its inputs: the solver package's source and the
    grid presets. Any change to either gives new evaluation keys, so a workspace never serves a result computed by
    another version of the solver."""
    import swimopt.assets
    import swimopt.solver

    return source_fingerprint([(Path(swimopt.solver.__file__).parent, "*.py"),
                               (Path(swimopt.assets.__file__).parent / "grids", "*.json")])


def source_fingerprint(trees: Iterable[tuple[Path, str]]) -> str:
    """A hash of the names and contents of the files matching each (folder, pattern), recursively."""
    digest = hashlib.sha256()
    for root, pattern in trees:
        for path in sorted(Path(root).rglob(pattern)):
            if "__pycache__" not in path.parts:
                digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def evaluation_key(fidelity: str, fidelity_options: str | None, cycles: int | None, body: Mapping, gait: Mapping,
                   solver: str | None = None) -> str:
    """What determines an evaluation, hashed: identical inputs to the same solver give the same key."""
    text = json.dumps({"fidelity": fidelity, "options": fidelity_options, "cycles": cycles, "body": body, "gait": gait,
                       "solver": solver or solver_fingerprint()}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


class CheckpointError(ConfigError):
    """A job's checkpoint damaged inside an intact store file: the job cannot resume (and nothing was run)."""


def checkpoint_error(job_id: str, path: Path, problem: str) -> CheckpointError:
    return CheckpointError("checkpoint", f"job {job_id} in {path}", f"{problem} (damaged); nothing was changed: start the "
                       "job again with --overwrite (its finished evaluations are served from the store)")


def store_error(path: Path, problem: str) -> ConfigError:
    return ConfigError("store", str(path), f"{problem}; {_WHAT_TO_DO}")


class Store:
    """The store of `workspace`, created when it does not exist yet (unless `readonly`). `readonly=None`: read-only
    when the process may not write the workspace or the file."""

    def __init__(self, workspace: str | Path, readonly: bool | None = None):
        self.workspace = Path(workspace)
        self.path = self.workspace / DB_NAME
        if self.workspace.exists() and not self.workspace.is_dir():
            raise ConfigError("workspace", str(self.workspace), "must be a directory (it holds swimopt.db)")
        if readonly is None:
            readonly = self.path.exists() and not self._may_write()
        self.readonly = readonly
        if not self.path.exists():
            if readonly:
                raise ConfigError("store", str(self.path), "does not exist (no job has run in this workspace)")
            self._create()
        self.db = self._open()
        try:
            self._check()
        except BaseException:
            self.db.close()
            raise

    # ---- opening ---------------------------------------------------------------------------------------------
    def _create(self) -> None:
        """A new store, built beside its final name and linked into place at once: another process never sees a
        half-made (or 0-byte) swimopt.db, and two processes creating one race harmlessly."""
        try:
            self.workspace.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise ConfigError("workspace", str(self.workspace), f"cannot be created ({err.strerror})") from None
        tmp = self.workspace / f".{DB_NAME}.{os.getpid()}.{uuid.uuid4().hex[:8]}.new"
        try:
            db = sqlite3.connect(tmp, isolation_level=None)
            db.execute("PRAGMA journal_mode=WAL")
            db.executescript(_SCHEMA)
            db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            db.close()
            try:
                os.link(tmp, self.path)
            except FileExistsError:
                pass  # another process created it first: use theirs
        except OSError as err:
            raise ConfigError("workspace", str(self.workspace), f"cannot hold a new store ({err.strerror})") from None
        finally:
            for suffix in ("", "-wal", "-shm"):
                Path(f"{tmp}{suffix}").unlink(missing_ok=True)

    def _open(self) -> sqlite3.Connection:
        path = self.path
        if path.is_dir():
            raise ConfigError("store", str(path), "is a directory, not a swimopt store; move it away")
        size = path.stat().st_size
        if size == 0:
            raise store_error(path, "is empty (0 bytes), not a swimopt store (a truncated file?)")
        try:
            with path.open("rb") as handle:
                header = handle.read(len(_SQLITE_HEADER))
        except OSError as err:
            raise ConfigError("store", str(path), f"cannot be read ({err.strerror})") from None
        if header != _SQLITE_HEADER:
            raise store_error(path, "is not a SQLite database (damaged or another file)")
        modes = ["ro", "ro&immutable=1"] if self.readonly else ["rw"]
        for k, mode in enumerate(modes):  # read-only WAL needs its -shm file: immutable when it cannot be made
            try:
                db = sqlite3.connect(f"{path.absolute().as_uri()}?mode={mode}", uri=True, timeout=30.0,
                                     isolation_level=None, check_same_thread=False)
                db.execute("PRAGMA busy_timeout=30000")
                if not self.readonly:  # WAL: a commit survives a crash or kill -9 without an fsync of its own
                    db.execute("PRAGMA synchronous=NORMAL")
                db.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()
                return db
            except sqlite3.OperationalError as err:
                if k + 1 == len(modes):
                    raise ConfigError("store", str(path), f"cannot be opened ({err})") from None
            except sqlite3.DatabaseError as err:
                raise store_error(path, f"is damaged ({err})") from None
        raise AssertionError("unreachable")

    def _check(self) -> None:
        path = self.path
        try:
            version = self.db.execute("PRAGMA user_version").fetchone()[0]
            problems = [r[0] for r in self.db.execute("PRAGMA quick_check(5)")]
            tables = {r[0] for r in self.db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        except sqlite3.DatabaseError as err:
            raise store_error(path, f"is damaged ({err})") from None
        if problems != ["ok"]:
            raise store_error(path, f"is damaged (quick_check: {'; '.join(problems)[:300]})")
        if version > SCHEMA_VERSION:
            raise ConfigError("store", str(path), f"has schema version {version}, newer than this swimopt's "
                              f"{SCHEMA_VERSION}: open it with the swimopt that wrote it, or upgrade")
        if not set(_TABLES) <= tables:
            raise store_error(path, "is a SQLite database but not a swimopt store (it lacks the tables "
                              f"{', '.join(t for t in _TABLES if t not in tables)})")
        if version < SCHEMA_VERSION:
            if not self.readonly:
                _migrate(self.db)
            elif self._may_write():
                # read-only by request (a listing) on a store this process may write: migrated through a
                # connection of its own, so that every command works on a store of an older swimopt
                db = sqlite3.connect(path, timeout=30.0, isolation_level=None)
                try:
                    _migrate(db)
                finally:
                    db.close()
            else:
                raise ConfigError("store", str(path), f"has schema version {version}, older than {SCHEMA_VERSION}, "
                                  "and cannot be migrated here (the workspace or the file is not writable): open it "
                                  "once with any swimopt command where it can be written")

    def _may_write(self) -> bool:
        """Whether this process may write the store: its file, and the workspace (for the journal's files)."""
        return os.access(self.path, os.W_OK) and os.access(self.workspace, os.W_OK)

    def _writing(self) -> None:
        if self.readonly:
            raise ConfigError("store", str(self.path), "is read-only here (the workspace or the file is not "
                              "writable): this command needs write access")

    def close(self) -> None:
        self.db.close()

    # ---- jobs ------------------------------------------------------------------------------------------------
    def create_job(self, job_id: str, name: str, spec: Mapping[str, Any], out_dir: str) -> None:
        """A job's row. A job directory inside the workspace is stored relative to it, so that the workspace can be
        moved or copied (to another machine, into a repository) with its jobs resumable there."""
        self._writing()
        stamp = now()
        try:
            out_dir = Path(out_dir).resolve().relative_to(self.workspace.resolve()).as_posix()
        except ValueError:  # outside the workspace: kept as given
            pass
        self.db.execute("INSERT INTO jobs (id, name, spec, status, phase, pid, progress, best_objective, evaluations, "
                        "out_dir, created, updated, error) VALUES (?, ?, ?, 'running', 'source', NULL, 0.0, NULL, "
                        "'{}', ?, ?, ?, NULL)", (job_id, name, json.dumps(spec), out_dir, stamp, stamp))

    def delete_job(self, job_id: str) -> None:
        """The job's row, history and checkpoints (its evaluations stay: they serve any job)."""
        self._writing()
        with self.transaction():
            for table, col in (("jobs", "id"), ("events", "job_id"), ("checkpoints", "job_id")):
                self.db.execute(f"DELETE FROM {table} WHERE {col} = ?", (job_id,))

    def update_job(self, job_id: str, **fields: Any) -> None:
        self._writing()
        unknown = set(fields) - _JOB_FIELDS
        if unknown:
            raise ValueError(f"update_job(): no job column {sorted(unknown)}")
        if "evaluations" in fields:
            fields["evaluations"] = json.dumps(fields["evaluations"])
        fields["updated"] = now()
        cols = ", ".join(f"{k} = ?" for k in fields)
        self.db.execute(f"UPDATE jobs SET {cols} WHERE id = ?", (*fields.values(), job_id))

    def claim_job(self, job_id: str, pid: int) -> None:
        """Mark the job running in process `pid`, atomically: refused while another live process runs it, so a job
        is never run twice at once (whatever the commands that started it)."""
        self._writing()
        with self.transaction():
            row = self.job(job_id)
            if row is None:
                raise ConfigError("job", job_id, f"no such job in {self.workspace}")
            other = row["pid"]
            if other != pid and job_runs(row):
                raise ConfigError("job", job_id, f"is running (process {other}); stop it first (swimopt kill "
                                  f"{job_id}) or wait for it to finish")
            self.update_job(job_id, status="running", pid=pid, process=process_identity(pid), error=None)

    def job(self, job_id: str) -> dict[str, Any] | None:
        row = self.db.execute(f"SELECT {', '.join(_JOB_COLUMNS)} FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return None if row is None else self._job_row(row)

    def jobs(self) -> list[dict[str, Any]]:
        rows = self.db.execute(f"SELECT {', '.join(_JOB_COLUMNS)} FROM jobs ORDER BY created, id")
        return [self._job_row(r) for r in rows]

    def _job_row(self, row: tuple) -> dict[str, Any]:
        out = dict(zip(_JOB_COLUMNS, row))
        out["spec"] = json.loads(out["spec"])
        out["evaluations"] = json.loads(out["evaluations"] or "{}")
        if out["out_dir"] is not None and not Path(out["out_dir"]).is_absolute():
            out["out_dir"] = str(self.workspace / out["out_dir"])
        return out

    # ---- results (the evaluation cache) ----------------------------------------------------------------------
    def results(self, keys: Iterable[str]) -> dict[str, dict[str, Any]]:
        """The stored records of those of `keys` that are in the store (one query per 500 keys)."""
        keys, out = list(dict.fromkeys(keys)), {}
        for start in range(0, len(keys), 500):
            chunk = keys[start:start + 500]
            rows = self.db.execute(f"SELECT key, metrics FROM results WHERE key IN ({', '.join('?' * len(chunk))})",
                                   chunk)
            out.update({k: json.loads(m) for k, m in rows})
        return out

    def put_results(self, rows: Iterable[tuple[str, str, str | None, int | None, Mapping, Mapping, Mapping]]) -> None:
        """Store several evaluations `(key, fidelity, fidelity_options, cycles, body, gait, record)` in one
        transaction (the uncacheable ones, timeouts and crashes, are skipped)."""
        self._writing()
        stamp, solver = now(), solver_fingerprint()
        values = [(key, fidelity, options, cycles, json.dumps(body), json.dumps(gait), json.dumps(record),
                   record.get("status"), record.get("wall_s"), str(record.get("worker", "")), stamp, solver)
                  for key, fidelity, options, cycles, body, gait, record in rows if record.get("status") in CACHEABLE]
        if values:
            with self.transaction():
                self.db.executemany("INSERT OR REPLACE INTO results (key, fidelity, fidelity_options, cycles, body, "
                                    "gait, metrics, status, wall_s, worker, created, solver) VALUES "
                                    "(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", values)

    def results_on(self, fidelity: str, fidelity_options: str | None, cycles: int | None,
                   solver: str | None = None) -> list[tuple[dict, dict, dict]]:
        """(body, gait, record) of every evaluation stored on `fidelity` with these options and cycles by `solver`
        (default the current one), whatever swimmer and whichever job."""
        rows = self.db.execute("SELECT body, gait, metrics FROM results WHERE fidelity = ? AND fidelity_options IS ? "
                               "AND cycles IS ? AND solver = ?",
                               (fidelity, fidelity_options, cycles, solver or solver_fingerprint()))
        return [(json.loads(b), json.loads(g), json.loads(m)) for b, g, m in rows]

    def earlier_solvers(self, fidelity: str, fidelity_options: str | None, cycles: int | None) -> list[str]:
        """The fingerprints of the other solvers that stored evaluations on `fidelity` with these options and
        cycles, oldest first."""
        rows = self.db.execute("SELECT solver FROM results WHERE fidelity = ? AND fidelity_options IS ? AND "
                               "cycles IS ? AND solver != ? GROUP BY solver ORDER BY MIN(created)",
                               (fidelity, fidelity_options, cycles, solver_fingerprint()))
        return [r[0] for r in rows]

    def count_results(self) -> int:
        return self.db.execute("SELECT COUNT(*) FROM results").fetchone()[0]

    # ---- events and checkpoints ------------------------------------------------------------------------------
    def add_events(self, job_id: str, events: Iterable[Mapping[str, Any]]) -> None:
        """Store events (each with its `seq`) in one transaction."""
        self._writing()
        with self.transaction():
            self.db.executemany("INSERT OR REPLACE INTO events (job_id, seq, type, payload) VALUES (?, ?, ?, ?)",
                                [(job_id, e["seq"], e["type"], json.dumps(e)) for e in events])

    def events(self, job_id: str, since: int = -1) -> list[dict[str, Any]]:
        rows = self.db.execute("SELECT payload FROM events WHERE job_id = ? AND seq > ? ORDER BY seq", (job_id, since))
        return [json.loads(r[0]) for r in rows]

    def drop_events_after(self, job_id: str, seq: int) -> None:
        self._writing()
        self.db.execute("DELETE FROM events WHERE job_id = ? AND seq > ?", (job_id, seq))

    def save_checkpoint(self, job_id: str, seq: int, payload: Mapping[str, Any]) -> None:
        self._writing()
        with self.transaction():
            self.db.execute("INSERT OR REPLACE INTO checkpoints (job_id, seq, payload, created) VALUES (?, ?, ?, ?)",
                            (job_id, seq, json.dumps(payload), now()))
            self.db.execute("DELETE FROM checkpoints WHERE job_id = ? AND seq < ?", (job_id, seq))

    def last_checkpoint(self, job_id: str) -> dict[str, Any] | None:
        row = self.db.execute("SELECT payload FROM checkpoints WHERE job_id = ? ORDER BY seq DESC LIMIT 1",
                              (job_id,)).fetchone()
        if row is None:
            return None
        try:
            payload = json.loads(row[0])
        except (TypeError, ValueError):
            payload = None
        if not isinstance(payload, dict):
            raise checkpoint_error(job_id, self.path, "is not a JSON object")
        return payload

    def transaction(self) -> "_Transaction":
        """`with store.transaction():` groups writes into one atomic commit (nested uses join the outer one)."""
        return _Transaction(self.db)

    def abandon_transaction(self) -> None:
        """Roll back a transaction that an exception left open: one raised by a signal handler (a job's SIGTERM)
        between a transaction's BEGIN and the end of its `__enter__`, or inside its `__exit__` before the COMMIT,
        escapes the `with` block's rollback. Its writes were one atomic group that did not complete, so none of
        them stays, and the writes after it are not swallowed by a transaction that never commits."""
        if self.db.in_transaction:
            self.db.execute("ROLLBACK")


class _Transaction:
    def __init__(self, db: sqlite3.Connection):
        self.db = db
        self.outer = False

    def __enter__(self) -> "_Transaction":
        if not self.db.in_transaction:
            self.db.execute("BEGIN IMMEDIATE")
            self.outer = True
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self.outer:
            self.db.execute("ROLLBACK" if exc_type else "COMMIT")
        return False


def _migrate(db: sqlite3.Connection) -> None:
    """The store of connection `db` brought to `SCHEMA_VERSION` in one transaction (`_MIGRATIONS`)."""
    with _Transaction(db):
        version = db.execute("PRAGMA user_version").fetchone()[0]  # another process may have done it
        while version < SCHEMA_VERSION:
            for statement in _MIGRATIONS[version]:
                db.execute(statement)
            version += 1
        db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")


def job_runs(row: Mapping[str, Any]) -> bool:
    """Whether the job of a `jobs` row runs: its status says so and the process it names is alive and is the one
    that claimed it. A pid alone can mislead: after a reboot, or in a workspace copied from another machine while
    its job ran, the pid may belong to an unrelated process, which must neither block a resume nor receive the
    job's SIGTERM. A row without a process identity (written by swimopt before the store's schema 2, or where
    `/proc` is missing) is judged by its pid alone."""
    if row["status"] != "running" or not pid_alive(row["pid"]):
        return False
    claimed, now_running = row.get("process"), process_identity(row["pid"])
    return claimed is None or now_running is None or claimed == now_running


def job_status(row: Mapping[str, Any]) -> str:
    """A job row's status as it stands: `interrupted` for one whose row says running but whose process is gone
    (kill -9, a crash, a reboot, a workspace copied while it ran), so that it can be resumed."""
    return "interrupted" if row["status"] == "running" and not job_runs(row) else row["status"]


def process_identity(pid: int | None) -> str | None:
    """What tells process `pid` from any later one given the same pid: the machine's boot (Linux's boot id) and the
    process's start time since that boot (`/proc/<pid>/stat`, field 22, in clock ticks). None where `/proc` is
    missing or the process is gone."""
    if not pid:
        return None
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
        stat = Path(f"/proc/{pid}/stat").read_text()
        return f"{boot}/{stat.rsplit(')', 1)[1].split()[19]}"
    except (OSError, IndexError):
        return None


def pid_alive(pid: int | None) -> bool:
    """Whether process `pid` runs (a zombie, a finished child not yet reaped, counts as dead)."""
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return handle.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:  # reaped between the signal and the read (where /proc exists at all)
        return not os.path.isdir("/proc/self")
    except (OSError, IndexError):
        return True

