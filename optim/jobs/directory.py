"""Job directories: creating a job's directory and store row, and reading a job back (spec, history, export).

A job directory `<workspace>/<job id>/` mirrors the store for people and tools: `job.json` (the spec),
`history.jsonl` (every event), `best_gait.json`, `policy.json` (the optimiser's final state); its parent, the
workspace, holds the store `swimopt.db`.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping

from swimopt.optim.gaitfile import GaitFile, provenance
from swimopt.optim.jsonfile import read_json_file
from swimopt.optim.jobs.spec import SOURCE_FIDELITY, JobSpec
from swimopt.optim.store import Store, job_runs
from swimopt.optim.study import StudyConfig
from swimopt.solver.errors import ConfigError
from swimopt.solver.metrics import STATUS_OK

JOB_SCHEMA = "swimopt/job@1"


def workspace_of(job_dir: str | Path) -> tuple[Path, str]:
    """A job directory's workspace (its parent, which holds swimopt.db) and job id (its name)."""
    path = Path(job_dir).resolve()
    return path.parent, path.name


def create_job(store: Store, spec: JobSpec, job_id: str, overwrite: bool = False) -> Path:
    """The job's directory and store row, after every check that can refuse the job (nothing is left behind by a
    refused one: e.g. a study whose constraints have no solution)."""
    spec.study.feasible_set()  # raises InfeasibleError naming the rows
    out = store.workspace / job_id
    existing = store.job(job_id)
    if existing is not None and job_runs(existing):
        raise ConfigError("--out", str(out), f"holds a job that is running (process {existing['pid']}); stop it "
                          f"first (swimopt kill {job_id}) or choose another directory")
    if existing is not None or (out / "history.jsonl").exists():
        if not overwrite:
            raise ConfigError("--out", str(out), "already holds a job; resume it (--resume), choose another "
                              "directory, or overwrite it (--overwrite)")
        store.delete_job(job_id)
    out.mkdir(parents=True, exist_ok=True)
    for name in ("history.jsonl", "best_gait.json", "policy.json"):
        (out / name).unlink(missing_ok=True)
    (out / "job.json").write_text(json.dumps({"schema": JOB_SCHEMA, "id": job_id, **spec.to_dict()}, indent=2) + "\n")
    store.create_job(job_id, spec.name or job_id, spec.to_dict(), str(out))
    return out


def gait_file(study: StudyConfig, event: dict, seed: int | None, counts: Mapping[str, int]) -> GaitFile:
    body, gait = study.configs(event["design"])
    metrics = {k: v for k, v in event["metrics"].items() if k != "frames_file"}  # a path of this job directory
    return GaitFile(body=body, gait=gait, objective=study.objective, metrics=metrics,
                    provenance=provenance(event["fidelity"], grid=None if event["fidelity"] == SOURCE_FIDELITY
                                          else event["fidelity"], cycles=event["metrics"].get("cycles"), seed=seed,
                                          preset=study.name, evaluations=counts))


def read_history(job_dir: str | Path) -> list[dict]:
    path = Path(job_dir) / "history.jsonl"
    if not path.exists():
        raise ConfigError("job directory", str(job_dir), "holds no history.jsonl (not a swimopt job)")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError("history.jsonl", str(path), f"is not UTF-8 text (byte {err.start}): not a swimopt history") from None
    events = []
    lines = text.splitlines()
    for n, line in enumerate(lines, 1):
        try:
            event = json.loads(line)
        except json.JSONDecodeError:
            if n == len(lines):
                break  # the last line cut short by a kill: everything before it is intact
            raise ConfigError(f"history.jsonl line {n}", line, "is not valid JSON") from None
        except (RecursionError, ValueError):
            raise ConfigError(f"history.jsonl line {n}", line, "is not a swimopt history event") from None
        if not isinstance(event, dict) or not isinstance(event.get("type"), str):
            raise ConfigError(f"history.jsonl line {n}", line, "must be a JSON object with a \"type\"")
        events.append(event)
    return events


def read_job_spec(job_dir: str | Path) -> JobSpec:
    """The JobSpec stored in a job directory's job.json."""
    meta_path = Path(job_dir) / "job.json"
    if not meta_path.exists():
        raise ConfigError("job directory", str(job_dir), "holds no job.json (not a swimopt job)")
    meta = read_json_file("job.json", meta_path)
    return JobSpec.from_dict({k: v for k, v in meta.items() if k not in ("schema", "id")})


def export_gait(job_dir: str | Path, evaluation: int | None = None) -> GaitFile:
    """The gait file of evaluation `evaluation` (id), or of the best successful evaluation of the job.

    When the job has a target (fluid) phase, "best" means best on the target task."""
    spec = read_job_spec(job_dir)
    events = [e for e in read_history(job_dir) if e["type"] == "evaluation"]
    try:
        return _export(spec, events, job_dir, evaluation)
    except (KeyError, TypeError, AttributeError, IndexError) as err:
        raise ConfigError("history.jsonl", str(Path(job_dir) / "history.jsonl"),
                          f"holds a malformed evaluation event ({type(err).__name__}: {err})") from None


def _export(spec: JobSpec, events: list[dict], job_dir: str | Path, evaluation: int | None) -> GaitFile:
    if evaluation is not None:
        chosen = [e for e in events if e["id"] == evaluation]
        if not chosen:
            raise ConfigError("--evaluation", evaluation, f"must be an evaluation id of this job (0 to {len(events) - 1})")
        pick = chosen[0]
    else:
        pick = best_evaluation(events, job_dir)
    return gait_file(spec.study, pick, spec.seed, evaluation_counts(events))


def evaluation_counts(events: list[dict]) -> dict[str, int]:
    """Evaluations per fidelity among a job's evaluation events."""
    counts: dict[str, int] = {}
    for e in events:
        counts[e["fidelity"]] = counts.get(e["fidelity"], 0) + 1
    return counts


def best_by(events: list[dict], key: str) -> dict[str, dict]:
    """The best evaluation event (largest objective; the first of equals) for each value of the events' `key`
    ("phase": per task of the job, "fidelity": per grid), in the order the job reached them."""
    best: dict[str, dict] = {}
    for event in events:
        if event.get("type") == "evaluation" and event.get("objective") is not None:
            k = event[key]
            if k not in best or event["objective"] > best[k]["objective"]:
                best[k] = event
    return best


def best_evaluation(events: list[dict], job_dir: str | Path) -> dict:
    """The job's best successful evaluation event: on the target (last) task when the job has one, since objectives
    of different fidelities are not comparable."""
    ok = [e for e in events if e["metrics"].get("status") == STATUS_OK and e["objective"] is not None]
    if any(e["phase"] == "target" for e in ok):
        ok = [e for e in ok if e["phase"] == "target"]
    if not ok:
        raise ConfigError("job directory", str(job_dir), "has no successful evaluation to export")
    return max(ok, key=lambda e: e["objective"])
