"""The explorer's Jobs tab: the New-job form (strategy and the budgets of both fidelities), one card per job
(progress, evaluations done and to go, time left, convergence plot, cancel, export, preview), and `JobsBackend`, the
one adapter between the UI and `optim.jobs`."""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
import threading
import time
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
import viser

from swimopt.app.progress import duration
from swimopt.app.ui_widgets import error_html
from swimopt.optim.environments import fidelities
from swimopt.optim.gaitfile import GaitFile
from swimopt.optim.jobs import SOURCE_FIDELITY, STRATEGIES, JobInfo, JobManager, JobSpec
from swimopt.optim.study import StudyConfig
from swimopt.solver.errors import ConfigError, check_int, check_number

if TYPE_CHECKING:
    from swimopt.app.ui import ExplorerApp

GRIDS = ("coarse", "default", "paper")
STRATEGY_HELP = {"source": "surrogate only", "target": "LBM only", "ctl": "controlled transfer: surrogate, then LBM "
                 "once the variance ratio falls below alpha_c", "chain": "controlled transfer over three fidelities: surrogate, "
                 "then the coarse LBM, then the chosen grid, each switch once alpha < alpha_c",
                 "cmaes": "CMA-ES on the LBM",
                 "cmaes-warm": "CMA-ES on the LBM, warm-started on the surrogate"}
FLUID_STRATEGIES = ("target", "ctl", "chain", "cmaes", "cmaes-warm")
SOURCE_STRATEGIES = ("source", "ctl", "chain", "cmaes-warm")


def running(info: JobInfo) -> bool:
    return info.status == "running"


class JobsBackend:
    """Adapter around `optim.jobs.JobManager` on `workspace`: starts jobs from a study and the New-job options and
    hands the UI the engine's `JobInfo`s. `command(workspace, job_id)` is the argv of a job's process (default: the
    manager's own)."""

    def __init__(self, workspace: str | Path, command: Callable[[Path, str], list[str]] | None = None):
        self.workspace = Path(workspace)
        self.workspace.mkdir(parents=True, exist_ok=True)
        self.manager = JobManager(self.workspace, command) if command else JobManager(self.workspace)
        self.strategies: tuple[str, ...] = tuple(STRATEGIES)
        self.grids: tuple[str, ...] = tuple(f for f in fidelities() if f != SOURCE_FIDELITY) or GRIDS

    def start(self, study: StudyConfig, *, strategy: str = "source", target_grid: str = "coarse",
              alpha_c: float = 0.3, population: int | None = None, seed: int = 0, updates: int = 200,
              target_updates: int = 60, cycles: int | None = None, until_periodic: float | None = None,
              backend: str = "local", address: str | None = None, name: str | None = None) -> str:
        """Start a job; `cycles` (periods per fluid evaluation, at most when `until_periodic` is a tolerance)
        replaces the study's case.cycles."""
        if strategy not in self.strategies:
            raise ConfigError("strategy", strategy, f"must be one of {', '.join(self.strategies)}")
        if cycles is not None:
            study = replace(study, case=replace(study.case, cycles=cycles))
        spec = JobSpec(study=study, strategy=strategy, target_grid=target_grid, alpha_c=alpha_c,
                       population=population, seed=seed, updates=updates, target_updates=target_updates,
                       until_periodic=until_periodic, backend=backend, address=address, name=name)
        return str(self.manager.start(spec))

    def list(self) -> list[JobInfo]:
        return self.manager.list()

    def get(self, job_id: str) -> JobInfo:
        return self.manager.get(job_id)

    def cancel(self, job_id: str) -> None:
        self.manager.cancel(job_id)

    def history(self, job_id: str, since: int = -1) -> list[dict]:
        return list(self.manager.history(job_id, since=since))

    def export(self, job_id: str, evaluation: int | None = None) -> GaitFile:
        return self.manager.export(job_id, evaluation)


# ---- what a card shows ---------------------------------------------------------------------------------------
def _num(v: Any) -> float:
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else math.nan


def convergence_series(events: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per policy update (1, 2, ...): the best objective so far, the mean objective of that update's successful
    evaluations, and how many of its evaluations failed (their penalty rewards are kept out of the mean). An
    update's evaluations are the evaluation events since the previous update event."""
    best, mean, failed, pending = [], [], [], []
    for e in events:
        if e.get("type") == "evaluation":
            pending.append(_num(e.get("objective")))
        elif e.get("type") == "update":
            ok = [v for v in pending if math.isfinite(v)]
            best.append(_num(e.get("best_objective")))
            mean.append(float(np.mean(ok)) if ok else math.nan)
            failed.append(float(len(pending) - len(ok)))
            pending = []
    return np.arange(1, len(best) + 1, dtype=float), np.array(best), np.array(mean), np.array(failed)


def display_exponent(*series: np.ndarray) -> int:
    """The power of ten k >= 0 the convergence plot multiplies the objective by, so that the largest finite |value|
    reads with two significant digits or more: the plot's numbers keep three decimals, so a fluid F_eta near 0.01
    would label neighbouring ticks alike (0.0015 and 0.002 both as "0.002"). 0 for values of 0.1 and above."""
    finite = [np.abs(v[np.isfinite(v)]) for v in series]
    largest = max((float(v.max()) for v in finite if v.size), default=0.0)
    return -math.floor(math.log10(largest)) if 0.0 < largest < 0.1 else 0


def objective_axis_label(exponent: int) -> str:
    return "objective" if exponent == 0 else f"objective x 1e{exponent}"


@dataclass
class InFlight:
    """The newest frame of a fluid job's evaluations in flight (read from the frame files its workers write)."""
    path: Path
    t: float
    period: float
    cycles: int
    seconds_per_period: float | None      # measured on this evaluation so far
    frame: dict                           # the frame itself (fields, box, body)

    @property
    def period_index(self) -> int:
        """The period being computed, 1 to cycles."""
        return max(1, min(self.cycles or 1, int(self.t / self.period) + 1))


def in_flight(out_dir: str | Path) -> InFlight | None:
    """The most recently written frame of the job's evaluations (None when there is none)."""
    from swimopt.app.recording import frame_files, load_frame

    root = Path(out_dir) / "frames"
    newest: tuple[float, Path, Path] | None = None
    try:
        for directory in (d for d in root.iterdir() if d.is_dir()):
            files = frame_files(directory)
            if files:
                mtime = files[-1].stat().st_mtime
                if newest is None or mtime > newest[0]:
                    newest = (mtime, directory, files[-1])
        if newest is None:
            return None
        mtime, directory, path = newest
        frame = load_frame(path)
        files = frame_files(directory)
        first = load_frame(files[0]) if len(files) > 1 else None
        first_mtime = files[0].stat().st_mtime
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):          # a directory removed meanwhile (not the update's best)
        return None
    if not (frame["period"] > 0):
        return None
    rate = None                                       # wall seconds per simulated period, between two frames
    if first is not None:
        periods, seconds = (frame["t"] - first["t"]) / frame["period"], mtime - first_mtime
        rate = seconds / periods if periods > 0 and seconds > 0 else None
    return InFlight(path, frame["t"], frame["period"], frame["cycles"], rate, frame)


@dataclass
class Budget:
    """A fluid job's fluid budget and where it stands."""
    evaluations_done: int
    evaluations_total: int         # updates x population (a phase may end earlier when the policy converges)
    cycles: int                    # periods per evaluation
    seconds_per_period: float | None
    workers: int
    current: InFlight | None = None

    @property
    def seconds_left(self) -> float | None:
        rate = self.seconds_per_period or (self.current.seconds_per_period if self.current else None)
        if rate is None:
            return None
        left = max(0, self.evaluations_total - self.evaluations_done) * self.cycles
        if self.current is not None:
            left -= self.current.t / self.current.period
        return max(0.0, left) * rate / max(1, self.workers)


def fluid_budget(info: JobInfo, events: list[dict], workers: int, current: InFlight | None = None) -> Budget | None:
    spec = info.spec or {}
    if spec.get("strategy") not in FLUID_STRATEGIES:
        return None
    grid = spec.get("target_grid")
    population = spec.get("population") or (spec.get("study") or {}).get("parallel_envs", 8)
    cycles = int(((spec.get("study") or {}).get("case") or {}).get("cycles", 30))
    done = [e for e in events if e.get("type") == "evaluation" and e.get("fidelity") == grid]
    timed = [e["metrics"] for e in done if not (e.get("metrics") or {}).get("cached")
             and _num((e.get("metrics") or {}).get("wall_s")) > 0 and (e.get("metrics") or {}).get("cycles")]
    per_period = (sum(m["wall_s"] for m in timed) / sum(m["cycles"] for m in timed)) if timed else None
    return Budget(int(info.evaluations.get(grid, 0)), int(spec.get("target_updates", 60)) * int(population), cycles,
                  per_period, workers, current)


def job_markdown(info: JobInfo, budget: Budget | None = None) -> str:
    evals = ", ".join(f"{k}: {v}" for k, v in info.evaluations.items()) or "0"
    best = "—" if info.best_objective is None else f"{info.best_objective:.5g}"
    spec = info.spec or {}
    text = (f"**{info.status}** · phase {info.phase or '—'} · {100 * (info.progress or 0.0):.0f} %  \n"
            f"evaluations: {evals} · best objective: **{best}**")
    if budget is not None:
        left = budget.seconds_left
        text += (f"  \nfluid ({spec.get('target_grid')}, {budget.cycles} periods each): {budget.evaluations_done} "
                 f"of {budget.evaluations_total} evaluations done, {budget.evaluations_total - budget.evaluations_done} "
                 "to go")
        rate = budget.seconds_per_period or (budget.current.seconds_per_period if budget.current else None)
        if budget.current is not None and running(info):
            text += f"  \nevaluation in flight: period {budget.current.period_index} of {budget.cycles}"
        if rate:
            text += f" · {rate:.3g} s per period"
        if left is not None and running(info):
            text += f" · about {duration(left)} left"
    text += f"  \nstrategy {spec.get('strategy', '?')}, seed {spec.get('seed', '?')} · id `{info.id}`"
    if info.error:
        text += f"  \n✗ {info.error}"
    return text


# ---- widgets -------------------------------------------------------------------------------------------------
@dataclass
class NewJobHandles:
    strategy: viser.GuiDropdownHandle
    strategy_md: viser.GuiMarkdownHandle
    alpha_c: viser.GuiNumberHandle
    updates: viser.GuiNumberHandle
    grid: viser.GuiDropdownHandle
    target_updates: viser.GuiNumberHandle
    cycles: viser.GuiNumberHandle
    until_periodic: viser.GuiNumberHandle
    population: viser.GuiNumberHandle
    budget_md: viser.GuiMarkdownHandle
    backend: viser.GuiDropdownHandle
    address: viser.GuiTextHandle
    seed: viser.GuiNumberHandle
    name: viser.GuiTextHandle
    start: viser.GuiButtonHandle
    start_md: viser.GuiMarkdownHandle


@dataclass
class JobCard:
    """One job's folder in the Jobs list."""
    folder: viser.GuiFolderHandle
    progress: viser.GuiProgressBarHandle
    summary: viser.GuiMarkdownHandle
    plot: viser.GuiUplotHandle
    cancel: viser.GuiButtonHandle
    evaluation: viser.GuiTextHandle
    export: viser.GuiButtonHandle
    load: viser.GuiButtonHandle
    status: viser.GuiMarkdownHandle
    seq: int = -1          # last history sequence number seen (-1: none yet)
    shown: tuple = ()
    exponent: int = 0      # the plot shows the objective x 10^exponent (`display_exponent`)


CONVERGENCE_SERIES = ({"label": "policy update"},
                      {"label": "best so far", "stroke": "#d9480f", "width": 2, "scale": "objective"},
                      {"label": "mean of successful", "stroke": "#1c7ed6", "width": 1, "scale": "objective"},
                      {"label": "failed evaluations", "stroke": "#868e96", "width": 1, "dash": (4, 4),
                       "scale": "failed", "points": {"show": True, "size": 5}})
CONVERGENCE_AXES = ({"label": "policy update", "incrs": (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000)},
                    {"label": "objective", "scale": "objective"},
                    {"label": "failed", "scale": "failed", "side": 1, "grid": {"show": False},
                     "incrs": (1, 2, 5, 10, 20, 50, 100, 200, 500)})
CONVERGENCE_SCALES = {"x": {"time": False, "auto": True}, "objective": {"auto": True},
                      "failed": {"auto": True, "range": (0, None)}}


class JobsPanel:
    def __init__(self, app: "ExplorerApp"):
        self.app, self.backend = app, app.backend
        w, b = app.widgets, app.backend
        gui = w.gui
        with gui.add_folder("New job"):
            strategy = gui.add_dropdown("Strategy", list(b.strategies), initial_value=b.strategies[0])
            strategy_md = gui.add_markdown("")
            alpha_c = gui.add_number("alpha_c", 0.3, min=0.0, max=1.0, step=0.05,
                                     hint="CTL switch: variance ratio below which source training stops")
            updates = gui.add_number("Updates", 200, min=1, max=100000, step=1,
                                     hint="policy updates on the surrogate (at most)")
            grid = gui.add_dropdown("LBM grid", list(b.grids), initial_value=b.grids[0])
            target_updates = gui.add_number("Fluid updates", 60, min=1, max=100000, step=1,
                                            hint="policy updates on the fluid solver (at most)")
            cycles = gui.add_number("Periods per evaluation", int(app.state.form.case.get("cycles", 30)), min=1,
                                    max=1000, step=1, hint="gait periods each fluid evaluation runs from rest "
                                    "(the metrics are those of the last one)")
            until_periodic = gui.add_number("Stop when periodic", 0.0, min=0.0, max=0.5, step=0.005,
                                            hint="stop a fluid evaluation once its objective changes by less than "
                                            "this (relative) over each of its last 3 periods, after at least 5 "
                                            "(docs/optimisation.md); 0 = run every period")
            population = gui.add_number("Population", 0, min=0, max=1024, step=1,
                                        hint="candidates per update; 0 = the preset's parallel_envs")
            budget_md = gui.add_markdown("")
            backend = gui.add_dropdown("Backend", ["local", "ray"], initial_value="local")
            address = gui.add_text("Ray address", "", hint="auto, HOST:PORT, or blank for a local ray.init()",
                                   visible=False)
            seed = gui.add_number("Seed", 0, min=0, step=1)
            name = gui.add_text("Name", "", hint="optional")
            start = gui.add_button("Start", icon=None)
            start_md = gui.add_markdown("")
        self.h = h = NewJobHandles(strategy, strategy_md, alpha_c, updates, grid, target_updates, cycles,
                                   until_periodic, population, budget_md, backend, address, seed, name, start,
                                   start_md)
        for handle in (h.strategy, h.grid, h.target_updates, h.cycles, h.until_periodic, h.population):
            handle.on_update(lambda e: self._on_options())
        h.backend.on_update(lambda e: setattr(h.address, "visible", h.backend.value == "ray"))
        h.start.on_click(lambda e: self.start_job())
        self._on_options()
        if app.rerun_url:
            self.rerun_md = gui.add_markdown(f"Live recordings: [Rerun viewer]({app.rerun_url}) — each job also "
                                             "saves `recording.rrd` in its directory (`rerun FILE.rrd`)")
        self.jobs_folder = gui.add_folder("Jobs")
        with self.jobs_folder:
            self.jobs_md = gui.add_markdown("*no jobs yet*")
        self.cards: dict[str, JobCard] = {}
        self._lock = threading.RLock()       # the poll thread and callers (tests, scripts) share the cards

    # ---- the New-job form -----------------------------------------------------------------------------------
    def _on_options(self) -> None:
        h = self.h
        s = h.strategy.value
        h.strategy_md.content = f"*{STRATEGY_HELP.get(s, '')}*"
        h.alpha_c.visible = s in ("ctl", "chain")
        h.updates.visible = s in SOURCE_STRATEGIES
        fluid = s in FLUID_STRATEGIES
        for handle in (h.grid, h.target_updates, h.cycles, h.until_periodic):
            handle.visible = fluid
        h.budget_md.content = self.budget_text() if fluid else ""

    def budget_text(self) -> str:
        h = self.h
        try:
            population = int(h.population.value) or self.app.state.form.parallel_envs
            n = int(h.target_updates.value) * population
            tol = float(h.until_periodic.value)
            return (f"fluid budget: at most {int(h.target_updates.value)} updates × {population} candidates = "
                    f"{n} evaluations of {int(h.cycles.value)} periods on `{h.grid.value}`"
                    + (f" (fewer once periodic to {tol:g})" if tol > 0 else ""))
        except (TypeError, ValueError):
            return ""

    def job_options(self) -> dict[str, Any]:
        """The New-job widgets as `JobsBackend.start` keyword arguments (validated; ConfigError names the field)."""
        h = self.h
        population = check_int("population", h.population.value, lo=0, hi=1024)
        backend = str(h.backend.value)
        address = str(h.address.value).strip() or None
        return {"strategy": str(h.strategy.value), "target_grid": str(h.grid.value),
                "alpha_c": check_number("alpha_c", h.alpha_c.value, lo=0.0, hi=1.0, lo_open=True),
                "population": population or None, "seed": check_int("seed", h.seed.value, lo=0),
                "updates": check_int("updates", h.updates.value, lo=1),
                "target_updates": check_int("target_updates", h.target_updates.value, lo=1),
                "cycles": check_int("cycles", h.cycles.value, lo=1, hi=1000),
                "until_periodic": check_number("until_periodic", h.until_periodic.value, lo=0.0, hi=0.5) or None,
                "backend": backend, "address": address if backend == "ray" else None,
                "name": str(h.name.value).strip() or None}

    def start_job(self) -> str | None:
        """Start a job on the current study; its id (None and a message under the button on any problem)."""
        h, app = self.h, self.app
        with app.widgets.lock:
            v = app.state.validation
            check = None if app.state.checking else app.state.check     # the check of this very form
        problem = None
        if v is None or not v.ok:
            problem = next(iter(v.errors.values()), "the study is not valid") if v else "the study is not valid"
        elif check is not None and check.info is not None and check.info["empty"]:
            problem = "the feasible set is empty (see Constraints)"
        if problem:
            h.start_md.content = error_html(f"fix the study first: {problem}")
            return None
        try:
            job_id = self.backend.start(v.study, **self.job_options())
        except ConfigError as err:
            h.start_md.content = error_html(str(err))
            return None
        except Exception as err:  # noqa: BLE001 - the engine's error is shown, not raised
            h.start_md.content = error_html(f"could not start: {type(err).__name__}: {err}")
            return None
        h.start_md.content = f"started job `{job_id}`"
        app.poll_soon()
        return job_id

    # ---- the job cards ----------------------------------------------------------------------------------------
    def poll(self) -> None:
        """One poll of the job manager: create or update a card per job."""
        with self._lock:
            self._poll()

    def _poll(self) -> None:
        try:
            infos = self.backend.list()
        except Exception as err:  # noqa: BLE001
            self.jobs_md.content = error_html(f"job manager: {type(err).__name__}: {err}")
            return
        st = self.app.state
        self.jobs_md.content = "" if infos else "*no jobs yet*"
        self.jobs_md.visible = not infos
        for info in infos:
            st.jobs[info.id] = info
            card = self.cards.get(info.id) or self._add_card(info)
            if running(info) or not card.shown or card.shown[0] == "running":
                self._fetch(info, card)
            current = in_flight(info.out_dir) if running(info) and (info.spec or {}).get("strategy") in \
                FLUID_STRATEGIES else None
            if current is not None:
                self.app.show_flow(current)
            budget = fluid_budget(info, st.histories.get(info.id, []), self._workers(info), current)
            shown = (info.status, info.phase, round(info.progress or 0.0, 4),
                     tuple(sorted(info.evaluations.items())), info.best_objective, info.error,
                     None if budget is None else (budget.evaluations_done, budget.seconds_per_period),
                     None if current is None else (str(current.path), current.period_index))
            if shown != card.shown:
                card.progress.value = max(0.0, min(100.0, 100.0 * (info.progress or 0.0)))
                card.progress.animated = running(info)
                card.summary.content = job_markdown(info, budget)
                card.cancel.disabled = not running(info)
                card.folder.label = f"{info.name} — {info.status}"
                card.shown = shown

    @staticmethod
    def _workers(info: JobInfo) -> int:
        return int((info.spec or {}).get("workers") or os.cpu_count() or 1)

    def _fetch(self, info: JobInfo, card: JobCard) -> None:
        try:
            events = self.backend.history(info.id, since=card.seq)
        except Exception as err:  # noqa: BLE001
            self.app.widgets.note(f"history of {info.id}: {err}")
            return
        if not events:
            return
        hist = self.app.state.histories.setdefault(info.id, [])
        hist.extend(events)
        card.seq = max([card.seq] + [int(e["seq"]) for e in events if "seq" in e])
        x, best, mean, failed = convergence_series(hist)
        if len(x):
            exponent = display_exponent(best, mean)
            if exponent != card.exponent:
                card.exponent = exponent
                card.plot.axes = tuple({**a, "label": objective_axis_label(exponent)} if a.get("scale") == "objective"
                                       else a for a in CONVERGENCE_AXES)
            card.plot.data = (x, best * 10.0 ** exponent, mean * 10.0 ** exponent, failed)

    def _add_card(self, info: JobInfo) -> JobCard:
        gui = self.app.widgets.gui
        try:
            order = -_dt.datetime.fromisoformat(info.created).timestamp()
        except (TypeError, ValueError):
            order = -time.time()
        with self.jobs_folder:
            folder = gui.add_folder(f"{info.name} — {info.status}", order=order)
        with folder:
            progress = gui.add_progress_bar(100.0 * (info.progress or 0.0), animated=running(info))
            summary = gui.add_markdown(job_markdown(info))
            plot = gui.add_uplot((np.zeros(1), np.full(1, np.nan), np.full(1, np.nan), np.zeros(1)),
                                 CONVERGENCE_SERIES, title="convergence", aspect=1.5, axes=CONVERGENCE_AXES,
                                 scales=CONVERGENCE_SCALES)
            cancel = gui.add_button("Cancel", color="red", disabled=not running(info))
            evaluation = gui.add_text("Evaluation id", "", hint="blank = the best evaluation")
            export = gui.add_button("Export gait JSON")
            load = gui.add_button("Preview this gait")
            status = gui.add_markdown("")
        card = JobCard(folder, progress, summary, plot, cancel, evaluation, export, load, status)
        cancel.on_click(lambda e, jid=info.id: self.cancel_job(jid))
        export.on_click(lambda e, jid=info.id: self.export_job(jid, client=e.client))
        load.on_click(lambda e, jid=info.id: self.preview_job(jid))
        self.cards[info.id] = card
        return card

    def cancel_job(self, job_id: str) -> None:
        try:
            self.backend.cancel(job_id)
        except Exception as err:  # noqa: BLE001
            self._status(job_id, error_html(f"cancel failed: {err}"))
        self.app.poll_soon()

    def _status(self, job_id: str, text: str) -> None:
        if job_id in self.cards:
            self.cards[job_id].status.content = text

    def _evaluation_id(self, job_id: str) -> int | None:
        card = self.cards.get(job_id)
        text = str(card.evaluation.value).strip() if card is not None else ""
        if not text:
            return None
        try:
            return check_int("evaluation id", int(text), lo=0)
        except ValueError:
            raise ConfigError("evaluation id", text, "must be a whole number (blank = the best)") from None

    def _export(self, job_id: str) -> tuple[GaitFile, int | None] | None:
        try:
            evaluation = self._evaluation_id(job_id)
            return self.backend.export(job_id, evaluation), evaluation
        except ConfigError as err:
            self._status(job_id, error_html(str(err)))
        except Exception as err:  # noqa: BLE001
            self._status(job_id, error_html(f"export failed: {type(err).__name__}: {err}"))
        return None

    def export_job(self, job_id: str, client: Any = None) -> tuple[str, bytes] | None:
        """Export the best (or the chosen) evaluation as gait JSON: sent to the browser that clicked (or to every
        connected browser) and kept in <workspace>/exports/."""
        out = self._export(job_id)
        if out is None:
            return None
        gf, evaluation = out
        info = self.app.state.jobs.get(job_id)
        stem = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in (info.name if info else job_id))
        filename = f"{stem}_{'best' if evaluation is None else f'eval{evaluation}'}.json"
        content = (json.dumps(gf.to_dict(), indent=2) + "\n").encode()
        path = gf.write(self.app.workspace / "exports" / filename)
        (client or self.app.server).send_file_download(filename, content, save_immediately=True)   # no extra click
        self.app.state.last_download = (filename, content)
        self._status(job_id, f"exported `{filename}` (also saved to `{path}`)")
        return filename, content

    def preview_job(self, job_id: str) -> None:
        out = self._export(job_id)
        if out is not None:
            self.app.load_gait(out[0])
            self._status(job_id, "shown in the Gait tab")
