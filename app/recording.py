"""Rerun recordings of jobs and evaluations, saved as `.rrd` files and optionally streamed to a viewer.

- `JobRecorder` (a job reporter, `optim.jobs.Reporter`): the convergence (reward mean and spread, best, alpha, the
  policy's mean per parameter, the sampled designs) on the `update` timeline; for fluid phases, the flow of every
  evaluation while it runs (`live/candidate{j}`, followed from the frame files the workers write) and of each
  update's best evaluation (`best/`). One recording per job: recording id and name = the job id.
- `EvaluationRecorder`: one fluid evaluation (`swimopt evaluate --record FILE.rrd`).

Flow entities (`FrameLogger`), under a prefix: `flow` is a 2D space in world (case) coordinates with y up
(`flow/world` flips Rerun's y-down image convention); `flow/world/vorticity` and `flow/world/pressure` are images
of the finest level, each logged with the transform of the level's box at that frame (the window follows the
swimmer), so `flow/world/body/outline`, `midline` and `centroid_path` (world coordinates) lie on them at every
frame. Colours: matplotlib's `coolwarm` (a diverging map of even lightness steps) over a fixed symmetric range,
with a colour bar beside each image that names the range and the unit. Joint powers `power/joint{i}` and their sum
`power/total` are logged at every frame (20 per period in jobs). Time: the `t_over_T` timeline is the time in gait
periods, shown by Rerun as seconds (1 s = one period); `frame` counts the frames.
"""
from __future__ import annotations

import sys
import threading
import zipfile
from pathlib import Path
from typing import Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from swimopt.solver.case import ENERGY_UNIT, CaseConfig
from swimopt.solver.errors import ConfigError

# Rerun keeps one default blueprint per application id: surrogate jobs, fluid jobs and single evaluations have their
# own, so a fluid job's layout never hides a surrogate job's convergence.
APP_IDS = {"job": "swimopt-job", "fluid-job": "swimopt-fluid-job", "evaluation": "swimopt-evaluation"}
COLORMAP = "coolwarm"
TIMELINE = "t_over_T"
FLUSH_TIMEOUT_S = 30.0  # at the close of a recording: a live viewer that has not taken it by then is warned about
# Colour ranges, in the units the colour bars state: vorticity in U_ref / 2a, pressure (gauge) in rho U_ref^2.
VORTICITY_RANGE = 10.0
PRESSURE_RANGE = 0.5
POWER_LABEL = f"joint powers and total, P T in {ENERGY_UNIT} (mean over a period = W)"
_FRAME_KEYS = ("t", "vorticity", "pressure", "outlines", "midline", "centroid", "joint_power")


def load_frame(path: str | Path) -> dict:
    """One frame file written by `optim.backends.FrameWriter`, as a dict like `SwimmerRun.frame`."""
    with np.load(path, allow_pickle=False) as data:
        box = data["box"].tolist()
        frame = {k: data[k] for k in _FRAME_KEYS}
        frame["t"] = float(frame["t"])
        frame["box"] = {"x": box[:2], "y": box[2:]}
        frame["period"] = float(data["period"]) if "period" in data else float("nan")
        frame["cycles"] = int(data["cycles"]) if "cycles" in data else 0
    return frame


def frame_files(directory: str | Path) -> list[Path]:
    return sorted(Path(directory).glob("[0-9]*.npz"))


def load_frames(directory: str | Path) -> list[dict]:
    """Every frame of one evaluation (its frames directory), in order."""
    return [load_frame(p) for p in frame_files(directory)]


def _colour_scale():
    from matplotlib import colormaps

    return colormaps[COLORMAP]


def colour_image(field: np.ndarray, scale: float) -> np.ndarray:
    """A (nx, ny) field as an RGB image with rows = y ascending (row 0 at the box's y0), `COLORMAP` over
    [-scale, scale], NaN (no fluid level there) grey."""
    values = np.asarray(field, dtype=np.float32).T
    rgb = (_colour_scale()(np.clip(0.5 + 0.5 * np.nan_to_num(values) / scale, 0.0, 1.0))[..., :3] * 255)
    rgb = rgb.astype(np.uint8)
    rgb[np.isnan(values)] = 128
    return rgb


def colour_bar(label: str, scale: float, height: int) -> np.ndarray:
    """A vertical colour bar with its ticks and label (matplotlib), as RGB rows top to bottom, `height` px tall."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dpi = 100
    fig = plt.figure(figsize=(1.3, max(height, 60) / dpi), dpi=dpi)
    ax = fig.add_axes((0.08, 0.05, 0.2, 0.9))
    norm = matplotlib.colors.Normalize(-scale, scale)
    fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=COLORMAP), cax=ax, label=label)
    ax.tick_params(labelsize=7)
    ax.yaxis.label.set_size(7)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return rgb


def fluid_blueprint(prefix: str = "", name: str = "") -> rrb.Container:
    """Flow (vorticity, pressure), body and joint powers side by side."""
    flow = f"{prefix}flow"
    return rrb.Horizontal(
        rrb.Spatial2DView(origin=flow, contents=[f"+ /{flow}/**", f"- /{flow}/world/pressure/**"],
                          name=f"{name}vorticity (U_ref/2a)"),
        rrb.Spatial2DView(origin=flow, contents=[f"+ /{flow}/**", f"- /{flow}/world/vorticity/**"],
                          name=f"{name}pressure (rho U_ref²)"),
        rrb.Vertical(
            rrb.Spatial2DView(origin=flow, contents=[f"+ /{flow}/**", f"- /{flow}/world/vorticity/**",
                                                     f"- /{flow}/world/pressure/**"],
                              name=f"{name}body, midline, centroid path (2a)"),
            rrb.TimeSeriesView(origin=f"{prefix}power", name=f"{name}{POWER_LABEL}")),
        name=name.strip(" :") or "flow")


def job_blueprint(names: Sequence[str], fluid: bool) -> rrb.Blueprint:
    plots = [rrb.TimeSeriesView(origin="convergence/reward", name="reward (mean, best, +- spread) per update"),
             rrb.TimeSeriesView(origin="convergence/policy", name="policy spread and variance ratio alpha"),
             rrb.TimeSeriesView(origin="convergence/mean", name="policy mean per parameter")]
    views: list = [rrb.Vertical(*plots)]
    if len(names) >= 2:
        views.append(rrb.Spatial2DView(origin="design", name=f"sampled designs ({names[0]}, {names[1]})"))
    tabs = [rrb.Horizontal(*views, name="convergence")]
    if fluid:
        tabs = [fluid_blueprint("live/candidate0/", "evaluation in flight: "),
                fluid_blueprint("best/", "best of the update: ")] + tabs
    return rrb.Blueprint(rrb.Tabs(*tabs), rrb.TimePanel(timeline=TIMELINE if fluid else "update"),
                         collapse_panels=True)


class FrameLogger:
    """Logs the frames of one fluid evaluation (`solver.fsi.SwimmerRun.frame`, or frame files) under `prefix`;
    `update` also puts them on the job's update timeline."""

    def __init__(self, rec: rr.RecordingStream, prefix: str = "", case: CaseConfig | None = None,
                 update: int | None = None, period: float | None = None):
        self.rec, self.prefix, self.update, self.period = rec, prefix, update, period
        self.case = case or CaseConfig()
        self._path: list[list[float]] = []
        self._bars: set[tuple[str, int]] = set()
        self.frames = 0
        flow = f"{prefix}flow"
        rec.log(f"{flow}/world", rr.Transform3D(mat3x3=[[1, 0, 0], [0, -1, 0], [0, 0, 1]]), static=True)

    def __call__(self, frame: dict) -> None:
        rec, flow = self.rec, f"{self.prefix}flow/world"
        period = frame.get("period", self.period)
        t = float(frame["t"])
        rec.set_time(TIMELINE, duration=t / period if period and np.isfinite(period) else t)
        rec.set_time("frame", sequence=self.frames)
        if self.update is not None:
            rec.set_time("update", sequence=self.update)
        u_ref = self.case.u_ref
        (x0, x1), (y0, y1) = frame["box"]["x"], frame["box"]["y"]
        for name, scale, factor, label in (("vorticity", VORTICITY_RANGE, 1.0 / u_ref, "vorticity ω (U_ref/2a)"),
                                           ("pressure", PRESSURE_RANGE, 1.0 / u_ref**2, "pressure p (ρ U_ref²)")):
            values = np.asarray(frame[name], dtype=np.float32) * factor
            nx, ny = values.shape
            rec.log(f"{flow}/{name}", rr.Transform3D(translation=[x0, y0, 0.0],
                                                     scale=[(x1 - x0) / nx, (y1 - y0) / ny, 1.0]))
            rec.log(f"{flow}/{name}", rr.Image(colour_image(values, scale)).compress(jpeg_quality=85))
            if (name, ny) not in self._bars:      # the colour bar, beside the image (in its pixel coordinates)
                bar = colour_bar(label, scale, ny)[::-1]          # rows bottom-up, like the image
                rec.log(f"{flow}/{name}/colour_bar", rr.Transform3D(translation=[nx + 4, 0, 0],
                                                                   scale=ny / bar.shape[0]), static=True)
                rec.log(f"{flow}/{name}/colour_bar", rr.Image(bar), static=True)
                self._bars.add((name, ny))
        outlines = np.asarray(frame["outlines"], dtype=float)
        rec.log(f"{flow}/body/outline", rr.LineStrips2D([np.vstack([o, o[:1]]) for o in outlines],
                                                        colors=[20, 20, 20]))
        rec.log(f"{flow}/body/midline", rr.LineStrips2D([np.asarray(frame["midline"])], colors=[200, 60, 30]))
        self._path.append([float(v) for v in frame["centroid"]])
        rec.log(f"{flow}/body/centroid_path", rr.LineStrips2D([self._path], colors=[30, 90, 200]))
        power = np.asarray(frame["joint_power"], dtype=float) * (period if period and np.isfinite(period) else 1.0) \
            / self.case.energy_unit
        for i, p in enumerate(power):
            rec.log(f"{self.prefix}power/joint{i + 1}", rr.Scalars(float(p)))
        rec.log(f"{self.prefix}power/total", rr.Scalars(float(power.sum())))
        self.frames += 1


class LiveFrames:
    """Follows the frame files of the evaluations in flight (`<job>/frames/<evaluation>/`) from a thread and logs
    each new frame as it appears, under `live/candidate{j}` (j in the order the update's evaluations started) and on
    the update timeline of the update being computed. Frames directories older than the recorder are left alone."""

    def __init__(self, rec: rr.RecordingStream, frames_dir: Path, poll_s: float = 0.5):
        import time

        self.rec, self.frames_dir, self.poll_s = rec, Path(frames_dir), poll_s
        self.started = time.time() - 1.0
        self.update = 1                                   # the update being computed
        self._slot = 0
        self._seen: dict[str, tuple[FrameLogger | None, int]] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="live-frames", daemon=True)
        self._thread.start()

    def next_update(self, update: int) -> None:
        with self._lock:
            self.update, self._slot = update, 0

    def _loop(self) -> None:
        while not self._stop.wait(self.poll_s):
            self.poll()

    def poll(self) -> None:
        with self._lock:
            if not self.frames_dir.is_dir():
                return
            for evaluation in sorted((p for p in self.frames_dir.iterdir() if p.is_dir()),
                                     key=lambda p: p.stat().st_mtime):
                logger, done = self._seen.get(evaluation.name, (None, 0))
                if evaluation.name not in self._seen:
                    if evaluation.stat().st_mtime < self.started:     # e.g. a resumed job's earlier frames
                        self._seen[evaluation.name] = (None, -1)
                        continue
                    logger = FrameLogger(self.rec, f"live/candidate{self._slot}/", update=self.update)
                    self._slot += 1
                if logger is None:
                    continue
                files = frame_files(evaluation)
                for path in files[done:]:
                    try:
                        logger(load_frame(path))
                    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):     # removed meanwhile (not the update's best)
                        break
                    done += 1
                self._seen[evaluation.name] = (logger, done)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.poll()


class JobRecorder:
    def __init__(self, job_id: str, names: Sequence[str], path: str | Path, stream_url: str | None = None,
                 fluid: bool = True):
        self.names = list(names)
        self.rec = rr.RecordingStream(APP_IDS["fluid-job" if fluid else "job"], recording_id=job_id)
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        sinks = [rr.FileSink(str(path))]
        if stream_url:
            sinks.append(rr.GrpcSink(stream_url))
        self.rec.set_sinks(*sinks)
        self._where = (Path(path), stream_url)
        self.rec.send_recording_name(job_id)
        self.rec.send_blueprint(job_blueprint(self.names, fluid))
        self._samples: list[tuple[list[float], float | None]] = []  # every sample so far, coloured by objective
        # Rerun keeps the time cursor per thread: the live thread's frames and the job's updates do not mix.
        self.live = LiveFrames(self.rec, Path(path).parent / "frames") if fluid else None

    def on_evaluation(self, event: dict) -> None:
        self._samples.append((event["design"], event["objective"]))
        if self.live is not None:    # the update's evaluations are done: catch up before their frames are removed
            self.live.poll()

    def on_update(self, event: dict) -> None:
        rec, stats = self.rec, event["stats"]
        rec.set_time("update", sequence=event["job_update"])
        rec.log("convergence/phase", rr.TextLog(f"{event['phase']} ({event['fidelity']}) update {event['update']}"))
        mean, std = stats.get("reward/mean"), stats.get("reward/std")
        for path, value in (("convergence/reward/mean", mean), ("convergence/reward/best", event["best_objective"]),
                            ("convergence/reward/mean_plus_spread", None if mean is None else mean + std),
                            ("convergence/reward/mean_minus_spread", None if mean is None else mean - std),
                            ("convergence/policy/spread", stats.get("policy/spread")),
                            ("convergence/policy/alpha", stats.get("policy/alpha"))):
            if value is not None:
                rec.log(path, rr.Scalars(value))
        for name, value in zip(self.names, stats.get("policy/mean", [])):
            rec.log(f"convergence/mean/{name}", rr.Scalars(value))
        if len(self.names) >= 2 and self._samples:
            pts = np.array([s[0][:2] for s in self._samples])
            values = np.array([np.nan if s[1] is None else s[1] for s in self._samples])
            rec.log("design/samples", rr.Points2D(pts, colors=_colours(values), radii=0.01))
        frames = event.get("best_frames")
        if frames and Path(frames).is_dir():  # the fluid run of the update's best evaluation, on both timelines
            logger = FrameLogger(rec, "best/", update=event["job_update"])
            for frame in load_frames(frames):
                logger(frame)
        rec.reset_time()
        if self.live is not None:
            self.live.next_update(event["job_update"] + 1)

    def close(self) -> None:
        if self.live is not None:
            self.live.close()
        finish(self.rec, *self._where)


def _colours(values: np.ndarray) -> np.ndarray:
    """Objective values to colours (matplotlib's viridis), failed samples grey."""
    from matplotlib import colormaps

    out = np.full((len(values), 3), 128, dtype=np.uint8)
    ok = np.isfinite(values)
    if ok.any():
        lo, hi = values[ok].min(), values[ok].max()
        t = (values[ok] - lo) / (hi - lo) if hi > lo else np.full(ok.sum(), 0.5)
        out[ok] = (colormaps["viridis"](t)[:, :3] * 255).astype(np.uint8)
    return out


class EvaluationRecorder(FrameLogger):
    """A recording of one fluid evaluation (`swimopt evaluate --record FILE.rrd`)."""

    def __init__(self, path: str | Path, recording_id: str, stream_url: str | None = None,
                 case: CaseConfig | None = None, period: float | None = None):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        rec = rr.RecordingStream(APP_IDS["evaluation"], recording_id=recording_id)
        rec.set_sinks(*([rr.FileSink(str(path))] + ([rr.GrpcSink(stream_url)] if stream_url else [])))
        rec.send_recording_name(recording_id)
        rec.send_blueprint(rrb.Blueprint(fluid_blueprint(), rrb.TimePanel(timeline=TIMELINE), collapse_panels=True))
        super().__init__(rec, case=case, period=period)
        self._where = (Path(path), stream_url)

    def close(self) -> None:
        finish(self.rec, *self._where)


def record_frames(frames_dir: str | Path, path: str | Path, recording_id: str,
                  case: CaseConfig | None = None) -> Path:
    """The recording at `path` of one evaluation's frame files (`optim.backends.FrameWriter`), as `swimopt evaluate
    --record` makes it while the evaluation runs (`swimopt studies verify`: the optimum's last period at the
    verification grid)."""
    recorder = EvaluationRecorder(path, recording_id=recording_id, case=case)
    try:
        for frame in load_frames(frames_dir):
            recorder(frame)
    finally:
        recorder.close()
    return Path(path)


def replay_recording(path: str | Path, recording_id: str, stream_url: str | None = None,
                     save_to: str | Path | None = None) -> int:
    """Send a stored evaluation recording (an .rrd file, e.g. a shipped optimum's) as the recording `recording_id`,
    with the fluid layout, to the Rerun viewer at `stream_url` and/or into the file `save_to`; returns the number of
    chunks sent. A file that is not a readable recording is a ConfigError naming it."""
    from rerun.chunk import RrdReader

    try:
        chunks = list(RrdReader(str(path)).stream().collect().stream())  # its (first) recording, not the layout
    except Exception as err:  # the reader's own errors: missing, truncated, not an .rrd, no recording in it
        raise ConfigError("recording", str(path), f"is not a readable Rerun recording ({err})") from None
    rec = rr.RecordingStream(APP_IDS["evaluation"], recording_id=recording_id)
    rec.set_sinks(*([rr.GrpcSink(stream_url)] if stream_url else []) + ([rr.FileSink(str(save_to))] if save_to else []))
    rec.send_recording_name(recording_id)
    rec.send_blueprint(rrb.Blueprint(fluid_blueprint(), rrb.TimePanel(timeline=TIMELINE), collapse_panels=True))
    rr.send_chunks(chunks, recording=rec)
    finish(rec, Path(path), stream_url)
    return len(chunks)


def finish(rec: rr.RecordingStream, path: Path, stream_url: str | None) -> None:
    """Flush and close a recording. A live viewer (`stream_url`) that cannot be reached is a warning, not a failure:
    the file sink holds the whole recording."""
    try:
        rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
    except RuntimeError as err:
        print(f"swimopt: warning: the Rerun viewer at {stream_url} could not be reached ({err}); "
              f"the recording is in {path}", file=sys.stderr)
    rec.disconnect()


def recording_entities(path: str | Path) -> set[str]:
    """Entity paths logged in an .rrd file (for checks and the UI)."""
    from rerun.chunk import RrdReader

    schema = RrdReader(str(path)).store().schema()
    return {col.entity_path for col in schema.component_columns()}


def entity_rows(path: str | Path, entity: str, index: str = "frame") -> dict[int, dict]:
    """What an .rrd file holds for one entity, as {index value: {component column: value}} (for checks and tools;
    every chunk of the entity merged on the `index` timeline; a duration timeline's values in ns)."""
    from rerun.chunk import RrdReader

    rows: dict[int, dict] = {}
    for chunk in RrdReader(str(path)).store().stream().collect().stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if index not in batch.schema.names:
            continue
        keys = batch.column(index).cast("int64").to_pylist()     # durations in ns
        for name in batch.schema.names:
            if ":" in name:
                for key, value in zip(keys, batch.column(name).to_pylist()):
                    rows.setdefault(key, {})[name] = value
    return rows


class RerunViewer:
    """A Rerun web viewer with its gRPC server, as a child process bound to `host` (loopback by default).

    The `rerun` CLI turns usage analytics on at its first run; this viewer runs with its own configuration
    directory (`config_dir`) in which analytics are disabled, leaving the user's own Rerun settings alone."""

    def __init__(self, config_dir: str | Path, host: str = "127.0.0.1", grpc_port: int | None = None,
                 web_port: int | None = None, public_host: str | None = None):
        self.host = host
        wildcard = host in ("0.0.0.0", "::", "")
        self.probe_host = "127.0.0.1" if wildcard else host          # where this machine reaches the viewer
        self.public_host = public_host or self.probe_host            # the address in the URLs a browser opens
        self.config_dir = Path(config_dir)
        self.grpc_port = grpc_port or free_port(self.probe_host if wildcard else host)
        self.web_port = web_port or free_port(self.probe_host if wildcard else host)
        self.proc = None

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://{self.public_host}:{self.grpc_port}/proxy"

    @property
    def web_url(self) -> str:
        from urllib.parse import quote

        return f"http://{self.public_host}:{self.web_port}/?url={quote(self.grpc_url, safe='')}"

    def start(self, timeout_s: float = 20.0) -> "RerunViewer":
        import os
        import subprocess
        import time

        exe = _rerun_binary()
        self.config_dir.mkdir(parents=True, exist_ok=True)
        env = {**os.environ, "XDG_CONFIG_HOME": str(self.config_dir), "XDG_DATA_HOME": str(self.config_dir)}
        subprocess.run([exe, "analytics", "disable"], env=env, capture_output=True, timeout=60)
        log = (self.config_dir / "viewer.log").open("w")
        self.proc = subprocess.Popen([exe, "--serve-web", "--bind", self.host, "--port", str(self.grpc_port),
                                      "--web-viewer-port", str(self.web_port), "--hide-welcome-screen"],
                                     env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     start_new_session=True)  # its own process group: stop() ends the binary too
        deadline = time.monotonic() + timeout_s
        while not (_listening(self.probe_host, self.grpc_port) and _listening(self.probe_host, self.web_port)):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"the Rerun viewer did not start (see {self.config_dir / 'viewer.log'})")
            time.sleep(0.1)
        return self

    def stop(self) -> None:
        """End the viewer (the binary itself, and anything in its process group) and wait for its ports to close."""
        import os
        import signal
        import subprocess
        import time

        if self.proc is not None:
            for sig in (signal.SIGTERM, signal.SIGKILL):
                try:
                    os.killpg(self.proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    self.proc.wait(timeout=10)
                    break
                except subprocess.TimeoutExpired:
                    continue
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and (_listening(self.probe_host, self.web_port)
                                                   or _listening(self.probe_host, self.grpc_port)):
                time.sleep(0.1)
        self.proc = None


def _rerun_binary() -> str:
    """The viewer binary shipped in rerun-sdk (the `rerun` console script is a Python wrapper that spawns it)."""
    import shutil

    import rerun_cli

    exe = Path(rerun_cli.__file__).parent / "rerun"
    if exe.exists():
        return str(exe)
    found = shutil.which("rerun")
    if found is None:
        raise RuntimeError("the rerun viewer binary (from rerun-sdk) was not found")
    return found


def free_port(host: str) -> int:
    import socket

    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def _listening(host: str, port: int) -> bool:
    import socket

    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0
