"""Evaluation backends: submit a batch of (body, gait), get metric records back as they finish.

- `inline`: the environment in this process (the surrogate: a batch costs milliseconds, a pool would cost more);
- `local` (default for the fluid solver): a pool of worker processes on this machine, one environment (one
  Taichi runtime) each, sized to the cores;
- `ray`: the same on a Ray cluster (`address="auto"` or `"HOST:PORT"`, or a local `ray.init()` when None), with
  swimopt's packages shipped to the workers (`runtime_env.py_modules`), since Taichi reads kernel sources at run
  time and remote nodes need the code.

Fault rule (the same for `local` and `ray`): an evaluation whose worker dies is retried once on a fresh worker; if
that worker dies too it is recorded as failed (`status` "error"). An evaluation running longer than `timeout_s`
is stopped (its worker is replaced) and recorded as failed (`status` "timeout"), not retried: a deterministic
solver would time out again. A failure is a record, never an exception into the job. A job that is cancelled
(`swimopt kill`) or crashes closes its backend with `abort=True`: the workers are stopped at once and the
evaluations in flight are dropped (a resumed job computes them again; every finished one is in the store).
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterator, Protocol, Sequence

from swimopt.optim.environments import make_environment
from swimopt.solver.case import CaseConfig
from swimopt.solver.errors import ConfigError
from swimopt.solver.metrics import ObjectiveConfig, failed_record

BACKENDS = ("local", "ray")
MAX_ATTEMPTS = 2


MAX_FRAME_PIXELS = 400     # frames keep the finest level's own resolution up to this many cells per side


@dataclass(frozen=True)
class EnvSpec:
    """Everything a worker needs to build its environment (plain data, sent to other processes).

    `frames_dir`: for fluid fidelities, save every evaluation's flow frames there as they come (`FrameWriter`, one
    directory per evaluation) and name that directory in the record's `frames_file` (the job keeps the best of each
    update for its recording). `frames_per_cycle` also sets how finely the recording samples the joint powers;
    `frames_last` keeps only the frames of the evaluation's last K periods, `frames_max_pixels` the frames'
    resolution (cells per side; None: the finest level's own)."""

    fidelity: str
    case: dict
    objective: dict
    options: dict = field(default_factory=dict)
    frames_dir: str | None = None
    frames_per_cycle: int = 20
    frames_last: int | None = None
    frames_max_pixels: int | None = MAX_FRAME_PIXELS

    def build(self):
        return make_environment(self.fidelity, CaseConfig.from_dict(self.case),
                                ObjectiveConfig.from_dict(self.objective), **self.options)

    def with_threads(self, threads: int) -> "EnvSpec":
        """The spec for a worker that may use `threads` CPU threads (fluid fidelities; the caller's own choice in
        `options` wins): a pool of workers shares the cores instead of each taking all of them."""
        if self.fidelity == "surrogate" or "threads" in self.options:
            return self
        return replace(self, options={**self.options, "threads": max(1, int(threads))})


Task = tuple[Any, Any]  # (BodyConfig, GaitConfig)


class FrameWriter:
    """Writes an evaluation's frames (`solver.fsi.SwimmerRun.frame`) as they come, one compressed .npz per frame in
    its own directory (plain arrays: read back without pickle), so a recorder can follow an evaluation while it runs.

    Every frame keeps the box of the finest level it was sampled from (the window moves with the swimmer), the gait
    period and the evaluation's length in periods; the fields are stored as float16 at the finest level's own
    resolution, decimated by the smallest integer stride that keeps them within `max_pixels` per side (None: not
    decimated). Frames before `start_t` (simulation time) are not written."""

    def __init__(self, directory: str | Path, period: float | None = None, cycles: int | None = None,
                 start_t: float | None = None, max_pixels: int | None = MAX_FRAME_PIXELS):
        import uuid

        self.directory = Path(directory) / uuid.uuid4().hex
        self.period, self.cycles, self.start_t, self.max_pixels = period, cycles, start_t, max_pixels
        self.frames = 0

    def __call__(self, frame: dict) -> None:
        import numpy as np

        if self.start_t is not None and frame["t"] < self.start_t - 1e-9 * (self.period or 1.0):
            return
        vorticity, pressure = np.asarray(frame["vorticity"]), np.asarray(frame["pressure"])
        stride = 1 if self.max_pixels is None else max(1, -(-max(vorticity.shape) // self.max_pixels))
        b = frame["box"]
        self.directory.mkdir(parents=True, exist_ok=True)
        tmp = self.directory / f".{self.frames:06d}.npz"
        np.savez_compressed(tmp, t=float(frame["t"]), vorticity=vorticity[::stride, ::stride].astype(np.float16),
                            pressure=pressure[::stride, ::stride].astype(np.float16), outlines=frame["outlines"],
                            midline=frame["midline"], centroid=frame["centroid"], joint_power=frame["joint_power"],
                            box=np.array([b["x"][0], b["x"][1], b["y"][0], b["y"][1]]),
                            period=np.nan if self.period is None else self.period,
                            cycles=0 if self.cycles is None else self.cycles)
        tmp.replace(self.directory / f"{self.frames:06d}.npz")      # a reader never sees half a frame
        self.frames += 1

    def save(self) -> str | None:
        """The frames directory (None when no frame was written)."""
        return str(self.directory) if self.frames else None


def evaluate_task(env, spec: EnvSpec, task: Task) -> dict:
    """One evaluation, saving its frames when the spec asks for them and the environment produces them."""
    if spec.frames_dir is None or not hasattr(env, "evaluate_one"):
        return env.evaluate([task])[0]
    cycles, period = getattr(env, "cycles", None), task[1].period
    start = None if spec.frames_last is None or cycles is None else (cycles - min(spec.frames_last, cycles)) * period
    writer = FrameWriter(spec.frames_dir, period=period, cycles=cycles, start_t=start,
                         max_pixels=spec.frames_max_pixels)
    record = env.evaluate_one(*task, on_frame=writer, frames_per_cycle=spec.frames_per_cycle)
    record["frames_file"] = writer.save()
    return record


class InlineBackend:
    name = "inline"

    def __init__(self, spec: EnvSpec):
        self.spec, self.env = spec, spec.build()
        self.fidelity = spec.fidelity

    def map(self, tasks: Sequence[Task]) -> Iterator[tuple[int, dict]]:
        if self.spec.frames_dir is None:
            for i, record in enumerate(self.env.evaluate(list(tasks))):
                yield i, record
            return
        for i, task in enumerate(tasks):
            yield i, evaluate_task(self.env, self.spec, task)

    def close(self, abort: bool = False) -> None:
        pass


# ---- the retry/timeout loop of the pooled backends -----------------------------------------------------------------
class WorkerDied(Exception):
    """The worker (process or actor) running an evaluation is gone."""


class _Workers(Protocol):
    """What `run_tasks` needs of a pool of `size` workers, each addressed by a slot number."""

    size: int

    def submit(self, slot: int, task: Task) -> Any: ...  # a handle of the evaluation in flight

    def wait(self, handles: list, timeout: float | None) -> list: ...  # the finished handles (at least one, or none after timeout)

    def collect(self, handle: Any) -> dict: ...  # its record; raises WorkerDied

    def replace(self, slots: list[int]) -> bool: ...  # fresh workers for these slots; True: every other slot's work was lost too


def run_tasks(workers: _Workers, tasks: Sequence[Task], fidelity: str, timeout_s: float | None
              ) -> Iterator[tuple[int, dict]]:
    """Evaluate `tasks` on `workers`, yielding (index, record) as they finish, under the fault rule of this module:
    an evaluation whose worker dies is retried once on a fresh worker, then recorded as "error"; one running longer
    than `timeout_s` is recorded as "timeout" and its worker replaced; an exception inside an evaluation is an
    "error" record."""
    queue = list(range(len(tasks)))
    attempts = [0] * len(tasks)
    idle = list(range(workers.size))
    running: dict[Any, tuple[int, int, float]] = {}  # handle -> (task, slot, start)
    while queue or running:
        while queue and idle:
            i, slot = queue.pop(0), idle.pop(0)
            attempts[i] += 1
            running[workers.submit(slot, tasks[i])] = (i, slot, time.monotonic())
        lost: list[int] = []
        for handle in workers.wait(list(running), _poll(timeout_s)):
            i, slot, _ = running.pop(handle)
            try:
                record = workers.collect(handle)
            except WorkerDied:
                lost.append(slot)
                if attempts[i] < MAX_ATTEMPTS:
                    queue.append(i)
                else:
                    yield i, failed_record(fidelity, "error", f"worker died {attempts[i]} times")
                continue
            idle.append(slot)
            yield i, record
        if timeout_s is not None:
            for handle, (i, slot, t0) in list(running.items()):
                if time.monotonic() - t0 > timeout_s:
                    running.pop(handle)
                    lost.append(slot)
                    yield i, failed_record(fidelity, "timeout", f"no result within {timeout_s:g} s")
        if lost and workers.replace(lost):  # every evaluation in flight is gone with them: back to the queue
            for i, slot, _ in running.values():
                attempts[i] -= 1
                queue.insert(0, i)
                lost.append(slot)
            running.clear()
        idle.extend(lost)


def _error_record(fidelity: str, err: BaseException) -> dict:
    return failed_record(fidelity, "error", f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}")


# ---- local process pool -----------------------------------------------------------------------------------------
_WORKER: dict = {}


def _init_worker(spec: EnvSpec) -> None:
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")
    _WORKER["spec"], _WORKER["env"] = spec, spec.build()


def _evaluate_one(task: Task) -> dict:
    record = evaluate_task(_WORKER["env"], _WORKER["spec"], task)
    record["worker"] = f"{os.uname().nodename}:{os.getpid()}"
    return record


class LocalBackend:
    """A pool of `workers` processes (spawned, so each owns a fresh Taichi runtime)."""

    name = "local"

    def __init__(self, spec: EnvSpec, workers: int | None = None, timeout_s: float | None = None):
        self.workers = self.size = workers or os.cpu_count() or 1
        self.spec = spec.with_threads((os.cpu_count() or 1) // self.workers)
        self.fidelity = spec.fidelity
        self.timeout_s = timeout_s
        self.pool = self._new_pool()

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                                      initargs=(self.spec,))

    def _kill_workers(self) -> None:
        for proc in list(getattr(self.pool, "_processes", {}).values()):
            proc.kill()
        self.pool.shutdown(wait=False, cancel_futures=True)

    # the pool as `_Workers`: a dead worker breaks the whole pool, so a replacement is a fresh pool
    def submit(self, slot: int, task: Task) -> cf.Future:
        return self.pool.submit(_evaluate_one, task)

    def wait(self, handles: list, timeout: float | None) -> list:
        return list(cf.wait(handles, timeout=timeout, return_when=cf.FIRST_COMPLETED)[0])

    def collect(self, handle: cf.Future) -> dict:
        try:
            return handle.result()
        except cf.process.BrokenProcessPool:
            raise WorkerDied() from None
        except Exception as err:  # an environment bug: a failure record, not a crashed job
            return _error_record(self.fidelity, err)

    def replace(self, slots: list[int]) -> bool:
        self._kill_workers()
        self.pool = self._new_pool()
        return True

    def map(self, tasks: Sequence[Task]) -> Iterator[tuple[int, dict]]:
        return run_tasks(self, tasks, self.fidelity, self.timeout_s)

    def close(self, abort: bool = False) -> None:
        """Shut the pool down; `abort`: kill the workers, evaluations in flight included (their results would be
        discarded), instead of waiting for them."""
        if abort:
            self._kill_workers()
        else:
            self.pool.shutdown(wait=True, cancel_futures=True)


def _poll(timeout_s: float | None) -> float | None:
    return None if timeout_s is None else min(1.0, timeout_s / 4)


# ---- Ray ----------------------------------------------------------------------------------------------------------
def _stage_packages(stage: Path) -> str:
    """Copy the packages a worker needs (swimopt.solver, swimopt.optim, swimopt.assets) into `stage/swimopt` and
    return that folder: Ray's `py_modules` ships a folder under its own name, and the repository's folders are
    installed under the `swimopt` namespace, so they travel as one `swimopt` folder."""
    import swimopt.assets
    import swimopt.optim
    import swimopt.solver

    root = stage / "swimopt"
    for pkg in (swimopt.solver, swimopt.optim, swimopt.assets):
        shutil.copytree(Path(pkg.__file__).parent, root / pkg.__name__.rsplit(".", 1)[1],
                        ignore=shutil.ignore_patterns("__pycache__"))
    return str(root)


class RayBackend:
    """The same on Ray: `workers` actors, each owning one environment on one CPU (`spec.with_threads(1)`, for a
    replacement actor too)."""

    name = "ray"

    def __init__(self, spec: EnvSpec, workers: int | None = None, timeout_s: float | None = None,
                 address: str | None = None):
        import ray

        self.ray = ray
        self.spec = spec.with_threads(1)  # Ray reserves one CPU per actor: its Taichi runtime takes one thread
        self.fidelity = spec.fidelity
        self.timeout_s = timeout_s
        if not ray.is_initialized():
            with tempfile.TemporaryDirectory(prefix="swimopt-ray-") as stage:
                runtime_env = {"py_modules": [_stage_packages(Path(stage))],
                               "env_vars": {"ENABLE_TAICHI_HEADER_PRINT": "False"}}
                kwargs: dict[str, Any] = {"runtime_env": runtime_env, "include_dashboard": False,
                                          "log_to_driver": False, "configure_logging": False}
                if address is None:  # a local cluster, on loopback only
                    kwargs.update(num_cpus=workers or os.cpu_count(), _node_ip_address="127.0.0.1")
                ray.init(address=address, **kwargs)  # uploads the staged package
        self.workers = self.size = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._actor_cls = ray.remote(num_cpus=1)(_RayEnvActor)
        self.actors = [self._new_actor() for _ in range(self.workers)]

    def _new_actor(self):
        return self._actor_cls.remote(self.spec)

    # the actors as `_Workers`: one actor per slot, replaced alone
    def submit(self, slot: int, task: Task) -> Any:
        ref = self.actors[slot].evaluate.remote(task)
        return ref

    def wait(self, handles: list, timeout: float | None) -> list:
        return self.ray.wait(handles, num_returns=1, timeout=timeout)[0]

    def collect(self, handle: Any) -> dict:
        try:
            return self.ray.get(handle)
        except self.ray.exceptions.RayActorError:
            raise WorkerDied() from None
        except self.ray.exceptions.RayTaskError as err:
            return failed_record(self.fidelity, "error", str(err).splitlines()[0])

    def replace(self, slots: list[int]) -> bool:
        for slot in slots:
            self.ray.kill(self.actors[slot])  # a timed-out actor is still busy; a dead one is gone already
            self.actors[slot] = self._new_actor()
        return False

    def map(self, tasks: Sequence[Task]) -> Iterator[tuple[int, dict]]:
        return run_tasks(self, tasks, self.fidelity, self.timeout_s)

    def close(self, abort: bool = False) -> None:
        for actor in self.actors:  # at once, in flight or not
            self.ray.kill(actor)


class _RayEnvActor:
    def __init__(self, spec: EnvSpec):
        self.spec, self.env = spec, spec.build()

    def evaluate(self, task: Task) -> dict:
        import ray

        record = evaluate_task(self.env, self.spec, task)
        record["worker"] = f"{os.uname().nodename}:{os.getpid()}"
        record["ray_node"] = ray.get_runtime_context().get_node_id()
        return record

    def pid(self) -> int:
        return os.getpid()

    def threads(self) -> int | None:
        """The CPU threads this actor's environment was built with (None: the solver's default, all cores)."""
        return self.spec.options.get("threads")


def make_backend(kind: str, spec: EnvSpec, workers: int | None = None, timeout_s: float | None = None,
                 address: str | None = None):
    """The backend for a fidelity: the surrogate always runs inline; the fluid solver on `kind`."""
    if spec.fidelity == "surrogate":
        return InlineBackend(spec)
    if kind == "local":
        return LocalBackend(spec, workers, timeout_s)
    if kind == "ray":
        return RayBackend(spec, workers, timeout_s, address)
    raise ConfigError("backend", kind, f"must be one of {', '.join(BACKENDS)}")
