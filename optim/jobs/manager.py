"""Background jobs: each job of a workspace runs in its own process (so the caller, e.g. the UI, never blocks).

The process runs `python -m swimopt.optim.jobs --workspace W --job-id ID` (or the command the caller gives); its
state is in the workspace's store, so a reloaded page or a restarted server sees the same jobs.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from swimopt.optim.gaitfile import GaitFile
from swimopt.optim.jobs.directory import create_job, export_gait
from swimopt.optim.jobs.spec import JobSpec
from swimopt.optim.store import Store, job_runs, job_status
from swimopt.solver.errors import ConfigError


@dataclass
class JobInfo:
    id: str
    name: str
    status: str
    phase: str
    progress: float
    evaluations: dict[str, int]
    best_objective: float | None
    out_dir: str
    created: str
    updated: str
    error: str | None
    spec: dict = field(repr=False)


def default_command(workspace: Path, job_id: str) -> list[str]:
    return [sys.executable, "-m", "swimopt.optim.jobs", "--workspace", str(workspace), "--job-id", job_id]


class JobManager:
    """Jobs of a workspace, each run by its own background process.

    `command(workspace, job_id)` gives the process's argv (default: `python -m swimopt.optim.jobs ...`; the app passes
    one that also records to Rerun)."""

    def __init__(self, workspace: str | Path, command: Callable[[Path, str], list[str]] = default_command,
                 readonly: bool | None = None):
        self.store = Store(workspace, readonly)
        self.workspace = self.store.workspace
        self.command = command

    def start(self, spec: JobSpec, job_id: str | None = None, overwrite: bool = False) -> str:
        job_id = job_id or _new_job_id(self.store, spec)
        out = create_job(self.store, spec, job_id, overwrite)
        self._spawn(job_id, out, "w")
        return job_id

    def resume(self, job_id: str) -> None:
        info = self.get(job_id)
        if info.status == "running":
            raise ConfigError("job", job_id, "is running already")
        self._spawn(job_id, Path(info.out_dir), "a")

    def _spawn(self, job_id: str, out: Path, mode: str) -> None:
        with (out / "log.txt").open(mode) as log:
            proc = subprocess.Popen(self.command(self.workspace, job_id), stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True, cwd=os.getcwd())
        # reaped as soon as it ends (a cancelled job must not linger as a zombie while this process lives)
        threading.Thread(target=proc.wait, name=f"reap-{job_id}", daemon=True).start()
        try:
            self.store.claim_job(job_id, proc.pid)
        except ConfigError:  # another process took the job meanwhile: it runs once, there
            proc.kill()
            raise

    def list(self) -> list[JobInfo]:
        return [self._info(row) for row in self.store.jobs()]

    def get(self, job_id: str) -> JobInfo:
        row = self.store.job(job_id)
        if row is None:
            raise ConfigError("job", job_id, f"no such job in {self.workspace}")
        return self._info(row)

    def cancel(self, job_id: str) -> None:
        """SIGTERM to the job's process, if it runs (a pid that now belongs to another process gets nothing)."""
        self.get(job_id)  # names an unknown job
        row = self.store.job(job_id)
        if not job_runs(row):
            return
        try:
            os.kill(row["pid"], signal.SIGTERM)
        except ProcessLookupError:
            self.store.update_job(job_id, status="interrupted", pid=None, process=None)

    def wait(self, job_id: str, timeout_s: float = 600.0) -> JobInfo:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            info = self.get(job_id)
            if info.status != "running":
                return info
            time.sleep(0.2)
        raise TimeoutError(f"job {job_id} still running after {timeout_s:g} s")

    def history(self, job_id: str, since: int = -1) -> list[dict]:
        return self.store.events(job_id, since)

    def export(self, job_id: str, evaluation: int | None = None) -> GaitFile:
        return export_gait(self.get(job_id).out_dir, evaluation)

    def recording_path(self, job_id: str) -> Path:
        return Path(self.get(job_id).out_dir) / "recording.rrd"

    def _info(self, row: dict) -> JobInfo:
        return JobInfo(id=row["id"], name=row["name"], status=job_status(row), phase=row["phase"] or "",
                       progress=row["progress"] or 0.0, evaluations=row["evaluations"],
                       best_objective=row["best_objective"], out_dir=row["out_dir"], created=row["created"],
                       updated=row["updated"], error=row["error"], spec=row["spec"])


def _new_job_id(store: Store, spec: JobSpec) -> str:
    base = f"{spec.study.name}-{spec.study.objective.kind}-{spec.strategy}-s{spec.seed}"
    job_id, k = base, 1
    while store.job(job_id) is not None or (store.workspace / job_id).exists():
        k += 1
        job_id = f"{base}-{k}"
    return job_id
