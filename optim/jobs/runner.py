"""Running a job in this process: phases, optimiser ask/tell, evaluations through the store, checkpoints, resume.

Persistence: every evaluation goes into the workspace store as it finishes, every history event and the
optimiser's state after every update too (`optim.store`). A resumed job continues from the last checkpoint; the
evaluations of the interrupted update are served from the store, so it is the same as an uninterrupted one with the
same seed.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol, Sequence

import numpy as np

from swimopt.optim.backends import EnvSpec, make_backend
from swimopt.optim.jobs.directory import best_by, create_job, gait_file, workspace_of
from swimopt.optim.jobs.spec import SOURCE_FIDELITY, JobSpec, Phase
from swimopt.optim.optimizer import Optimizer, restore_optimizer, start_optimizer
from swimopt.optim.store import CheckpointError, Store, checkpoint_error, evaluation_key
from swimopt.optim.study import StudyConfig
from swimopt.solver.errors import ConfigError
from swimopt.solver.metrics import STATUS_OK, ObjectiveConfig, failed_record, speed_score


class Reporter(Protocol):
    def on_evaluation(self, event: dict) -> None: ...

    def on_update(self, event: dict) -> None: ...


class _NoReporter:
    def on_evaluation(self, event: dict) -> None:
        pass

    def on_update(self, event: dict) -> None:
        pass


class Reporters:
    """Several reporters as one."""

    def __init__(self, *reporters: Reporter):
        self.reporters = [r for r in reporters if r is not None]

    def on_evaluation(self, event: dict) -> None:
        for r in self.reporters:
            r.on_evaluation(event)

    def on_update(self, event: dict) -> None:
        for r in self.reporters:
            r.on_update(event)


class Cancelled(Exception):
    """SIGTERM (swimopt kill, the UI's cancel button) asked the job to stop."""


@dataclass
class JobResult:
    job_id: str
    status: str
    best: dict | None
    evaluations: dict[str, int]
    updates: int
    out_dir: Path
    seconds: dict[str, float]  # wall time in this run: "optimizer" (ask/tell), "evaluation" (store lookups included), "bookkeeping"


class JobRunner:
    """Runs (or resumes) one job in this process, writing the store and the job directory as it goes."""

    def __init__(self, store: Store, job_id: str, reporter: Reporter | None = None):
        row = store.job(job_id)
        if row is None:
            raise ConfigError("job", job_id, f"no such job in {store.workspace}")
        self.store, self.job_id = store, job_id
        self.spec = JobSpec.from_dict(row["spec"])
        self.study = self.spec.study
        self.out = Path(row["out_dir"])
        self.reporter = reporter or _NoReporter()
        self.feasible = self.study.feasible_set()
        self.phases = self.spec.phases()
        self.seq = -1
        self._last_spreads: list[float] = []
        self.counts: dict[str, int] = {}
        self.best: dict | None = None
        self.total_updates = 0
        self.seconds = {"optimizer": 0.0, "evaluation": 0.0, "bookkeeping": 0.0}
        self._kept_frames: set[str] = set()  # names of the frames directories kept: each update's best
        self._phase_bests: list[float | None] = []  # the current phase's best after each of its updates

    # -- lifecycle
    def run(self) -> JobResult:
        self.store.claim_job(self.job_id, os.getpid())  # refused while another process runs this job
        main_thread = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGTERM, _raise_cancelled) if main_thread else None
        status, error = "interrupted", None  # e.g. Ctrl-C: resumable
        try:
            self._run()
            status = "finished"
        except Cancelled:
            status, error = "cancelled", "cancelled by the user"
        except CheckpointError as err:  # nothing ran: the job stays interrupted, the caller names the checkpoint
            error = str(err)
            raise
        except ConfigError as err:
            status, error = "failed", str(err)
        except Exception as err:  # recorded, so the job list says why; evaluations already stored stay
            status, error = "failed", f"{type(err).__name__}: {err}"
            raise
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
            self.store.abandon_transaction()  # a SIGTERM inside a transaction's BEGIN or COMMIT left it open
            self.store.update_job(self.job_id, status=status, error=error, pid=None, process=None,
                                  **({"phase": "done"} if status == "finished" else {}))
        return JobResult(self.job_id, status, self.best, dict(self.counts), self.total_updates, self.out,
                         dict(self.seconds))

    def _run(self) -> None:
        start_phase, opt, complete = self._restore()
        for index in range(start_phase, len(self.phases)):
            phase = self.phases[index]
            if opt is None or complete:
                opt = self._new_optimizer(index, phase, opt)
                self.best = None  # the job's best is its current phase's: objectives of two fidelities do not compare
                self._phase_bests = []
                self._event({"type": "phase", "phase": phase.task, "fidelity": phase.fidelity,
                             "optimizer": phase.optimizer, "start": phase.start,
                             "previous_spreads": self._last_spreads})
            self.store.update_job(self.job_id, phase=phase.task)
            backend = make_backend(self.spec.backend, self._env_spec(phase.fidelity), self.spec.workers,
                                   self.spec.eval_timeout_s, self.spec.address)
            aborted = True
            try:
                complete = self._run_phase(index, phase, opt, backend)
                aborted = False
            finally:  # a cancelled or crashed job would discard the evaluations in flight: stop them at once
                backend.close(abort=aborted)
            self._last_spreads = opt.spread_history
        (self.out / "policy.json").write_text(json.dumps(opt.state_dict()) + "\n")

    def _run_phase(self, index: int, phase: Phase, opt: Optimizer, backend) -> bool:
        """One update per loop: the batch is evaluated (results stored as they come), then the update's events,
        the checkpoint and the job's progress are written in one transaction."""
        clock = time.perf_counter
        while opt.iteration < phase.budget:
            t0 = clock()
            designs = opt.ask()
            t1 = clock()
            records = self._evaluate(designs, phase, backend)
            t2 = clock()
            rewards = [self.study.objective.value(r) for r in records]
            events, best_before = [], self.best
            for x, record, value in zip(designs, records, rewards):
                self.counts[phase.fidelity] = self.counts.get(phase.fidelity, 0) + 1
                event = self._numbered({"type": "evaluation", "id": sum(self.counts.values()) - 1,
                                        "update": opt.iteration + 1, "phase": phase.task, "fidelity": phase.fidelity,
                                        "design": [float(v) for v in x], "params": self.study.values(x),
                                        "objective": value, "metrics": record})
                events.append(event)
                self.reporter.on_evaluation(event)
                if value is not None and (self.best is None or value > self.best["objective"]):
                    self.best = event
            best_frames = self._keep_best_frames(records, rewards)
            t3 = clock()
            stats = opt.tell(designs, rewards)
            t4 = clock()
            self.total_updates += 1
            self._phase_bests.append(self._best_value())
            done = (opt.spread() < self.spec.spread_tol or phase.plateaued(self._phase_bests)
                    or (phase.stop_alpha is not None and opt.alpha() < phase.stop_alpha))
            update = self._numbered({"type": "update", "update": opt.iteration, "job_update": self.total_updates,
                                     "phase": phase.task, "fidelity": phase.fidelity,
                                     "evaluations": dict(self.counts), "best_objective": self._best_value(),
                                     "stats": stats, "best_frames": best_frames})
            with self.store.transaction():
                self._write_events([*events, update])
                self._checkpoint(index, opt, complete=done or opt.iteration >= phase.budget)
            if self.best is not best_before:
                self._best_gait_file(self.best).write(self.out / "best_gait.json")
            self.seconds["optimizer"] += (t1 - t0) + (t4 - t3)
            self.seconds["evaluation"] += t2 - t1
            self.seconds["bookkeeping"] += (t3 - t2) + (clock() - t4)
            self.reporter.on_update(update)
            if done:
                break
        return True

    # -- optimisers
    def _new_optimizer(self, index: int, phase: Phase, previous: Optimizer | None) -> Optimizer:
        seed = int(np.random.SeedSequence([self.spec.seed, index]).generate_state(1, dtype=np.uint64)[0] % 2**62)
        return start_optimizer(phase.optimizer, self.feasible, self.spec.population_size,
                               self.spec.seed if index == 0 else seed, phase.start, previous,
                               self.spec.start_design if index == 0 else None)

    def _optimizer_from_state(self, index: int, state: dict) -> Optimizer:
        return restore_optimizer(self.phases[index].optimizer, self.feasible, self.spec.population_size, state)

    # -- evaluation through the store
    def _env_spec(self, fidelity: str) -> EnvSpec:
        frames = str(self.out / "frames") if self.spec.record_frames and fidelity != SOURCE_FIDELITY else None
        return EnvSpec(fidelity, self.study.case.to_dict(), self.study.objective.to_dict(),
                       self.spec.evaluation_options(fidelity), frames_dir=frames)

    def _keep_best_frames(self, records: list[dict], rewards: list) -> str | None:
        """The frames directory of the update's best evaluation. Every other frames directory of the job but the
        earlier updates' bests is removed: this update's other evaluations, and what evaluations that never
        returned a record left behind (timed out, their worker killed, cut off by a cancel or a crash). Frames are
        for viewing only; metrics and histories stay in the store. No evaluation of the job is in flight here."""
        scored = [(r, v) for r, v in zip(records, rewards) if r.get("frames_file") and v is not None
                  and Path(r["frames_file"]).exists()]
        best = max(scored, key=lambda rv: rv[1])[0]["frames_file"] if scored else None
        if best is not None:
            self._kept_frames.add(Path(best).name)
        root = self.out / "frames"
        for directory in root.iterdir() if root.is_dir() else ():
            if directory.is_dir() and directory.name not in self._kept_frames:
                shutil.rmtree(directory, ignore_errors=True)
        return best

    def _evaluate(self, designs: np.ndarray, phase: Phase, backend) -> list[dict]:
        return evaluate_designs(self.store, backend, self.study, phase.fidelity,
                                self.spec.evaluation_options(phase.fidelity), designs)

    # -- bookkeeping
    def _numbered(self, event: dict) -> dict:
        self.seq += 1
        event["seq"] = self.seq
        return event

    def _event(self, event: dict) -> None:
        self._write_events([self._numbered(event)])

    def _write_events(self, events: list[dict]) -> None:
        self.store.add_events(self.job_id, events)
        with (self.out / "history.jsonl").open("a") as handle:
            handle.write("".join(json.dumps(e) + "\n" for e in events))

    def _checkpoint(self, index: int, opt: Optimizer, complete: bool) -> None:
        payload = {"phase_index": index, "phase_complete": complete, "optimizer": opt.state_dict(),
                   "seq": self.seq, "counts": self.counts, "total_updates": self.total_updates}
        self.store.save_checkpoint(self.job_id, self.seq, payload)
        n_phases = len(self.phases)
        progress = (index + (1.0 if complete else opt.iteration / self.phases[index].budget)) / n_phases
        self.store.update_job(self.job_id, progress=min(progress, 1.0), evaluations=self.counts,
                              best_objective=self._best_value())

    def _restore(self) -> tuple[int, Optimizer | None, bool]:
        """(phase index to run, optimiser or None, whether that optimiser's phase is complete)."""
        ckpt = self.store.last_checkpoint(self.job_id)
        self.out.mkdir(parents=True, exist_ok=True)
        if ckpt is None:
            self.store.drop_events_after(self.job_id, -1)
            (self.out / "history.jsonl").write_text("")
            return 0, None, False
        try:  # a checkpoint damaged inside an intact store file: one line, nothing changed
            seq, counts, total = ckpt["seq"], dict(ckpt["counts"]), int(ckpt["total_updates"])
            index = int(ckpt["phase_index"])
            opt = self._optimizer_from_state(index, ckpt["optimizer"])
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as err:
            raise checkpoint_error(self.job_id, self.store.path, f"has an unreadable state ({type(err).__name__}: {err})") from None
        self.seq, self.counts, self.total_updates = seq, counts, total
        self.store.drop_events_after(self.job_id, self.seq)  # the unfinished update is redone (from the store)
        events = self.store.events(self.job_id)
        # the best is the phase's, from its evaluations (the events are the record; a checkpoint of an older
        # swimopt may hold the best over all phases)
        self.best = best_by(events, "phase").get(self.phases[index].task)
        self._phase_bests = phase_bests(events, self.phases[index].task)
        self.store.update_job(self.job_id, best_objective=self._best_value())
        if self.best is not None:
            self._best_gait_file(self.best).write(self.out / "best_gait.json")
        (self.out / "history.jsonl").write_text("".join(json.dumps(e) + "\n" for e in events))
        self._kept_frames = {Path(e["best_frames"]).name for e in events if e["type"] == "update" and e.get("best_frames")}
        if ckpt["phase_complete"]:
            self._last_spreads = opt.spread_history
            return index + 1, opt, True
        return index, opt, False

    def _best_value(self) -> float | None:
        return None if self.best is None else self.best["objective"]

    def _best_gait_file(self, event: dict):
        return gait_file(self.study, event, self.spec.seed, self.counts)


def phase_bests(events: Sequence[dict], task: str) -> list[float | None]:
    """The best objective of phase `task` after each of its updates, from a job's events (the evaluations of the
    updates that completed)."""
    per_update: dict[int, list[float]] = {}
    for e in events:
        if e["type"] == "evaluation" and e["phase"] == task:
            per_update.setdefault(e["update"], []).extend([] if e["objective"] is None else [e["objective"]])
    bests, best = [], None
    for update in sorted(per_update):
        for value in per_update[update]:
            best = value if best is None or value > best else best
        bests.append(best)
    return bests


def evaluate_designs(store: Store, backend, study: StudyConfig, fidelity: str, options: dict,
                     designs: Sequence[Sequence[float]],
                     on_record: Callable[[int, dict], None] | None = None) -> list[dict]:
    """The records of a batch of designs of `study` on `fidelity` (with the fidelity's `options`): from the store
    where it holds them, else from the backend. A fluid result is stored the moment it arrives (it took minutes);
    an inline (surrogate) batch is stored in one transaction. A design outside the study's valid range gives an
    "invalid" record. `on_record(i, record)`, when given, is called with each design's record as it is known: of an
    inline batch, in order once it is stored; else the stored and invalid ones first, then each computed one as it
    arrives, once stored."""
    options_key = json.dumps(options, sort_keys=True)
    cycles = study.case.cycles
    records: list[dict | None] = [None] * len(designs)
    rows: list[tuple | None] = [None] * len(designs)
    for i, x in enumerate(designs):
        try:
            body, gait = study.configs(x)
        except ConfigError as err:
            records[i] = failed_record(fidelity, "invalid", str(err))
            continue
        b, g = body.to_dict(), gait.to_dict()
        rows[i] = (evaluation_key(fidelity, options_key, cycles, b, g), fidelity, options_key, cycles, b, g,
                   (body, gait))
    stored = store.results(row[0] for row in rows if row is not None)
    misses = []
    for i, row in enumerate(rows):
        if row is not None and row[0] in stored:
            records[i] = {**rescored(stored[row[0]], study.objective), "cached": True}
        elif row is not None:
            misses.append(i)
    batched, fresh = backend.name == "inline", []
    live = on_record is not None and not batched  # told as they come, not once the batch is stored
    if live:
        for i, record in enumerate(records):
            if record is not None:
                on_record(i, record)
    for j, record in backend.map([rows[i][-1] for i in misses]):
        i = misses[j]
        fresh.append((*rows[i][:-1], {k: v for k, v in record.items() if k != "frames_file"}))  # a temporary path
        if not batched:
            store.put_results(fresh[-1:])
        records[i] = {**record, "cached": False}
        if live:
            on_record(i, records[i])
    if batched:
        store.put_results(fresh)
        if on_record is not None:
            for i, record in enumerate(records):
                on_record(i, record)
    return records  # type: ignore[return-value]


def rescored(record: dict, objective: ObjectiveConfig) -> dict:
    """A stored record with its speed score (Eq. 22, and every period's) computed for `objective`: W_target and the
    penalty are no part of an evaluation's key, so a record stored by a study with another W_target is served with
    this study's score (`work` and the periods' `net_work` are the W_tot the solver scored)."""
    if record.get("status") != STATUS_OK:
        return record
    out = {**record, "speed_score": float(speed_score(record["speed"], record["work"], objective))}
    if "per_cycle" in record:
        cycles = record["per_cycle"]
        out["per_cycle"] = {**cycles, "speed_score": [
            None if u is None or w is None else float(speed_score(u, w, objective))
            for u, w in zip(cycles["speed"], cycles["net_work"])]}
    return out


def _raise_cancelled(signum, frame):
    raise Cancelled()


def run_job(spec: JobSpec | None, out_dir: str | Path, reporter: Reporter | None = None, overwrite: bool = False,
            resume: bool = False) -> JobResult:
    """Run a job in this process in `out_dir` (its workspace is the parent directory); `resume` continues the job
    already there (its stored spec is used and `spec` may be None)."""
    workspace, job_id = workspace_of(out_dir)
    store = Store(workspace)
    try:
        if resume:
            if store.job(job_id) is None:
                raise ConfigError("--out", str(out_dir), f"holds no job to resume (workspace {workspace})")
        else:
            create_job(store, spec, job_id, overwrite)
        return JobRunner(store, job_id, reporter).run()
    finally:
        store.close()
