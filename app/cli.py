"""The `swimopt` command line.

    swimopt presets
    swimopt evaluate --preset ref3 --gait assets/examples/ref3_sample.json --fidelity surrogate --json
    swimopt optimize --preset testA --fidelity surrogate --out runs/testA --seed 0
    swimopt optimize --preset testA --strategy ctl --target-grid coarse --out runs/testA-ctl [--background]
    swimopt optimize --out runs/testA-ctl --resume
    swimopt jobs [--workspace runs]
    swimopt kill testA-ctl [--workspace runs]
    swimopt export runs/testA --out best_gait.json
    swimopt studies [--workspace studies]
    swimopt studies run ref3-efficiency [--workers 2]
    swimopt evaluate --study ref3-efficiency --fidelity default
    swimopt bench surrogate
    swimopt validate eldredge --grid eldredge-coarse --json
    swimopt validate eldredge --grid eldredge-coarse --density 12.73 --gap 0.2 --mach 0.0625
    swimopt validate settling --density 1.5 --resolution 24 --threads 1

Every input error is printed as one line naming the field and the allowed range (exit code 2).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import sqlite3
import sys
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Sequence

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")  # Taichi's import banner is noise on the command line

from swimopt.app import studies  # noqa: E402
from swimopt.app.progress import ProgressReporter  # noqa: E402
from swimopt.optim.environments import fidelities, make_environment
from swimopt.optim.gaitfile import GaitFile
from swimopt.optim.jobs import (STRATEGIES, JobManager, JobSpec, Reporters, export_gait, read_job_spec, run_job,
                        workspace_of)
from swimopt.optim.paper_studies import get_study, search_names, study_names
from swimopt.optim.study import StudyConfig, apply_values, check_parameter_name, load_preset, preset_names
from swimopt.solver.case import ENERGY_UNIT
from swimopt.solver.errors import ConfigError, check_int, check_number
from swimopt.solver.metrics import OBJECTIVES, ObjectiveConfig, last_period_change
from swimopt.solver.periodic import DEFAULT_MIN_CYCLES, DEFAULT_PERIODS, PeriodicStop

EXIT_USAGE = 2
EXIT_TERMINATED = 128 + signal.SIGTERM


class Terminated(KeyboardInterrupt):
    """SIGTERM (`kill`, `timeout`, a service manager), taken like Ctrl-C: every `finally` on the way out runs, so a
    verification's evaluation workers are killed with the command instead of computing on for nobody."""


@contextmanager
def sigterm_interrupts():
    """Within the block, SIGTERM raises `Terminated` in the main thread (elsewhere the block changes nothing: only
    the main thread may set a signal handler). A job's runner sets its own handler while it runs (the job ends
    `cancelled`) and restores this one."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _terminate(signum, frame):
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        with sigterm_interrupts():
            return args.handler(args)
    except ConfigError as err:
        print(f"swimopt: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except sqlite3.DatabaseError as err:  # damage met after the store was opened and checked
        print(f"swimopt: error: the workspace's store (swimopt.db) = {err}: it is damaged; nothing more was written; "
              "restore it from a backup, or move it away to start an empty store", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:  # a path the system refuses, wherever it was met: one line, not a traceback
        where = ConfigError("path", err.filename, err.strerror or str(err)) if err.filename else err
        print(f"swimopt: error: {where}", file=sys.stderr)
        return EXIT_USAGE
    except Terminated:
        print("swimopt: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("swimopt: interrupted", file=sys.stderr)
        return 130


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swimopt", description="Optimal swimming gaits for articulated swimmers.")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")

    p = sub.add_parser("presets", help="list the study presets")
    p.add_argument("--json", action="store_true", help="print the presets as JSON")
    p.set_defaults(handler=cmd_presets)

    p = sub.add_parser("evaluate", help="evaluate one gait and print its metrics")
    p.add_argument("--preset", help=f"study preset ({', '.join(preset_names())}) or a preset file")
    p.add_argument("--gait", help="gait JSON file (swimopt/gait@1); default: the preset's base gait")
    p.add_argument("--study", help=f"replay a shipped optimum ({', '.join(study_names())}; see swimopt studies): its "
                   "preset, objective and gait")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter, e.g. --set A1=0.8 --set phi2=-1.2 (repeatable)")
    p.add_argument("--cycles", type=int, help="fluid solver: gait periods from rest (default: the case's, 30)")
    p.add_argument("--record", metavar="FILE.rrd", help="fluid solver: write a Rerun recording of the run")
    p.add_argument("--frames-per-cycle", type=int, default=10, help="recorded frames per gait period (default 10)")
    p.add_argument("--record-last", type=int, metavar="K",
                   help="record only the last K periods of the run (e.g. 1: one period of the periodic swimmer)")
    _add_until_periodic(p)
    _add_common(p)
    p.add_argument("--json", action="store_true", help="print one JSON metric record on stdout")
    p.set_defaults(handler=cmd_evaluate)

    p = sub.add_parser("optimize", help="optimise a study's gait (single-step PPO, transfer learning, CMA-ES)")
    p.add_argument("--preset", help=f"study preset ({', '.join(preset_names())}) or a preset file")
    p.add_argument("--out", required=True, help="job directory; its parent is the workspace (holds swimopt.db)")
    p.add_argument("--strategy", choices=STRATEGIES,
                   help="source: surrogate only; target: fluid solver only; ctl: surrogate then transfer to the "
                        "fluid solver; chain: surrogate, then --middle-grid, then --target-grid; cmaes / cmaes-warm: "
                        "CMA-ES baselines (default: source)")
    p.add_argument("--target-grid", default=JobSpec.target_grid, help="fluid-solver grid preset of the target task")
    p.add_argument("--alpha-c", type=float, default=JobSpec.alpha_c, help="CTL switch: variance ratio (default 0.3)")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same run); default 0")
    p.add_argument("--updates", type=int, default=JobSpec.updates,
                   help=f"budget of policy updates on the source task (default {JobSpec.updates})")
    p.add_argument("--target-updates", type=int, default=JobSpec.target_updates,
                   help=f"budget of updates on the target task (default {JobSpec.target_updates})")
    p.add_argument("--target-patience", type=int,
                   help="end the target task once its best has not risen by more than --target-min-gain over this "
                        "many updates (default: it runs its budget)")
    p.add_argument("--target-min-gain", type=float, default=JobSpec.target_min_gain,
                   help=f"with --target-patience: the relative gain that counts as a rise "
                        f"(default {JobSpec.target_min_gain})")
    p.add_argument("--start-at", action="append", default=[], metavar="NAME=VALUE",
                   help="start the search around this design instead of the feasible set's middle, e.g. --start-at "
                        "A1=0.95 --start-at A2=0.83 --start-at phi2=-1.83 (repeatable; a parameter not named takes the "
                        "preset's base value)")
    p.add_argument("--middle-grid", default=JobSpec.middle_grid,
                   help=f"chain: the fluid grid between the surrogate and --target-grid (default {JobSpec.middle_grid})")
    p.add_argument("--middle-updates", type=int, default=JobSpec.middle_updates,
                   help=f"chain: budget of updates on the middle grid (default {JobSpec.middle_updates})")
    p.add_argument("--no-frames", action="store_true",
                   help="keep no flow frames of the fluid evaluations (metrics only; the UI then has no flow to play)")
    p.add_argument("--population", type=int, help="candidates per update (default: the preset's parallel_envs)")
    p.add_argument("--backend", default="local", choices=["local", "ray"], help="where fluid evaluations run")
    p.add_argument("--address", help="Ray cluster address (auto or HOST:PORT); default: a local Ray instance")
    p.add_argument("--workers", type=int, help="parallel evaluations (default: the number of cores)")
    p.add_argument("--timeout", type=float, help="seconds after which an evaluation is stopped and marked failed")
    p.add_argument("--resume", action="store_true", help="continue the job in --out from its last checkpoint")
    p.add_argument("--background", action="store_true", help="run the job in a background process")
    p.add_argument("--overwrite", action="store_true", help="replace a job already in --out")
    p.add_argument("--record", action="store_true", help="write a Rerun recording (recording.rrd) in the job directory")
    p.add_argument("--rerun-url", help="also stream the recording to a Rerun server, e.g. rerun+http://127.0.0.1:9876/proxy")
    _add_until_periodic(p)
    _add_common(p)
    p.add_argument("--json", action="store_true", help="print the job summary as JSON")
    p.set_defaults(handler=cmd_optimize)

    studies.add_parser(sub)

    p = sub.add_parser("jobs", help="list the jobs of a workspace with their progress")
    p.add_argument("--workspace", default="runs", help="workspace directory (default runs)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_jobs)

    p = sub.add_parser("kill", help="stop a running job (resume it later with optimize --resume)")
    p.add_argument("job", help="job id (its directory name)")
    p.add_argument("--workspace", default="runs", help="workspace directory (default runs)")
    p.set_defaults(handler=cmd_kill)

    p = sub.add_parser("export", help="write a run's best (or a chosen) gait as gait JSON")
    p.add_argument("run_dir", help="run directory written by `swimopt optimize`")
    p.add_argument("--out", required=True, help="gait JSON file to write")
    p.add_argument("--evaluation", type=int, help="evaluation id to export instead of the best")
    p.set_defaults(handler=cmd_export)

    p = sub.add_parser("validate", help="run a validation case of the fluid solver")
    p.add_argument("case", choices=["cylinder", "eldredge", "convergence", "energy", "settling"],
                   help="cylinder: flow past a fixed cylinder (IBM), Wu & Shu 2009; eldredge: the free-swimming "
                        "three-link fish of the paper's appendix B (Eldredge 2008); convergence: speed and work of "
                        "one gait on successively refined grids, with the observed order; energy: the energy budget "
                        "of one gait's last period (hinge work against kinetic energy and viscous dissipation); "
                        "settling: a disk settling under gravity in a closed channel of width 4 d, terminal Reynolds "
                        "number against Wachs 2009")
    p.add_argument("--grids", default="coarse,default,paper",
                   help="convergence: grid presets, coarse to fine (default coarse,default,paper)")
    p.add_argument("--cycles", type=int, default=5,
                   help="convergence: gait periods from rest (default 5; the metrics are the last period's)")
    p.add_argument("--preset", default="ref3", help="convergence, energy: study preset (default ref3)")
    p.add_argument("--gait", help="convergence, energy: gait JSON (default: convergence the preset's sample gait, "
                   "energy its base gait)")
    p.add_argument("--samples", type=int, default=100, help="energy: samples of the energies per period (default 100)")
    p.add_argument("--re", type=float, default=100.0, help="cylinder: Reynolds number U D / nu (default 100)")
    p.add_argument("--resolution", type=int, help="cylinder, settling: cells per diameter (default: cylinder 30, "
                   "the validated one; settling 16)")
    p.add_argument("--domain", default="40,30", help="cylinder: box LX,LY in diameters (default 40,30; the Re = 20 "
                   "validation uses 60,40)")
    p.add_argument("--xc", type=float, default=15.0, help="cylinder: centre behind the inflow, diameters (default 15)")
    p.add_argument("--grid", help="eldredge: grid preset (eldredge-coarse, eldredge-default, eldredge-paper: finest "
                        "dx 0.02, 0.01, 0.005) or a grid JSON file, default eldredge-default; energy: a study grid "
                        "preset, default default")
    p.add_argument("--time", type=float, help="eldredge: simulated time, case units (default 20); settling: the "
                   "longest run, in d / u_ref (default 150; it stops earlier 3 d above the bottom)")
    p.add_argument("--density", type=float,
                   help="eldredge: the links' density rho_s / rho_f (default 1, neutrally buoyant as appendix B); "
                        "settling: the disk's (default 1.5; Wachs 2009 also gives 3)")
    p.add_argument("--gap", type=float, default=0.4, help="eldredge: tip-to-tip gap 2e between links, in 2a "
                   "(default 0.4, appendix B)")
    p.add_argument("--mach", type=float, help="eldredge: lattice Mach number of the velocity unit, replacing the "
                   "grid's (heavier links move faster: the preset's 0.125 leaves little headroom); settling: of "
                   "u_ref = sqrt(pi d (r - 1) g / 2) (default 0.12)")
    p.add_argument("--offset", type=float, help="settling: the disk's initial distance from the channel's axis, in d "
                   "(default -1: 1 d from a wall, as Wachs 2009)")
    p.add_argument("--length", type=float, help="settling: channel length in d (default 128; the disk starts 10 d "
                   "below the top)")
    p.add_argument("--resolutions", help="settling: instead of --resolution, a grid convergence study: cells per d, "
                   "coarse to fine (e.g. 16,24,36: with a common ratio, the observed order and extrapolated Re_t)")
    p.add_argument("--threads", type=int, help="CPU threads (default all cores)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_validate)

    from swimopt.app.ui import add_serve_command

    add_serve_command(sub)

    p = sub.add_parser("bench", help="measure throughput on this machine")
    p.add_argument("target", choices=["surrogate", "lbm", "evaluate", "transfer", "job", "explorer"],
                   help="what to measure (explorer: the CPU the UI's page costs while nothing moves)")
    p.add_argument("--preset", default="testA", help="study preset (transfer, job)")
    p.add_argument("--target-grid", default="coarse", help="fluid grid of the target task (transfer)")
    p.add_argument("--seeds", type=int, default=3, help="seeds (transfer)")
    p.add_argument("--target-updates", type=int, default=30, help="updates on the target task (transfer)")
    p.add_argument("--strategies", default="target,ctl,cmaes,cmaes-warm",
                   help="strategies to compare, comma-separated (transfer; default all four)")
    p.add_argument("--workers", type=int, help="parallel fluid evaluations (transfer; default the cores)")
    p.add_argument("--out", default="runs/bench-transfer", help="workspace of the transfer benchmark's jobs")
    p.add_argument("--grid", default="coarse,default",
                   help="grid presets, comma-separated (evaluate; default coarse,default)")
    p.add_argument("--cycles", type=int, help="gait periods per fluid evaluation (evaluate: default 30, shorter runs "
                   "are projected; transfer: default the preset's 30)")
    p.add_argument("--updates", type=int, default=200, help="updates of the surrogate job (job; default 200)")
    p.add_argument("--population", type=int, default=8, help="candidates per update (job; default 8)")
    p.add_argument("--batch", type=int, default=4096, help="gaits per batch (surrogate)")
    p.add_argument("--n", type=int, default=1024, help="box size in cells (lbm)")
    p.add_argument("--steps", type=int, default=200, help="time steps (lbm)")
    p.add_argument("--threads", type=int, help="CPU threads (lbm; default all cores)")
    p.add_argument("--repeat", type=int, default=5, help="repetitions; the best is reported")
    p.add_argument("--seconds", type=float, default=30.0, help="measuring time (explorer; default 30)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_bench)
    return parser


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fidelity", choices=fidelities(), help="evaluation fidelity (optimize: the one fidelity to "
                   "optimise on, i.e. --strategy source for the surrogate, target for a grid)")
    p.add_argument("--objective", choices=OBJECTIVES, help="objective (default: the preset's)")
    p.add_argument("--w-target", type=float, help=f"W_target of the speed objective, in {ENERGY_UNIT} (default 24)")


def _add_until_periodic(p: argparse.ArgumentParser) -> None:
    p.add_argument("--until-periodic", type=float, metavar="TOL",
                   help="fluid solver: stop an evaluation once its objective changed by less than TOL (relative) over "
                        "each of the last K periods, after at least MIN periods (default: always --cycles periods)")
    p.add_argument("--periodic-periods", type=int, default=DEFAULT_PERIODS, metavar="K",
                   help=f"with --until-periodic: the periods that must each change less than TOL "
                        f"(default {DEFAULT_PERIODS})")
    p.add_argument("--periodic-min-cycles", type=int, default=DEFAULT_MIN_CYCLES, metavar="MIN",
                   help=f"with --until-periodic: never stop before this many periods (default {DEFAULT_MIN_CYCLES})")


_STOP_FLAGS = {"until_periodic.tol": "--until-periodic", "until_periodic.periods": "--periodic-periods",
               "until_periodic.min_cycles": "--periodic-min-cycles"}


def _until_periodic(args: argparse.Namespace) -> dict | None:
    """The early stop of fluid evaluations asked for on the command line (None: none)."""
    if args.until_periodic is None:
        return None
    try:
        return PeriodicStop(args.until_periodic, args.periodic_periods, args.periodic_min_cycles).to_dict()
    except ConfigError as err:
        raise ConfigError(_STOP_FLAGS.get(err.field, err.field), err.value, err.allowed) from None


def _study(args: argparse.Namespace) -> StudyConfig:
    study = load_preset(args.preset)
    if args.objective and args.objective not in study.objectives:
        raise ConfigError("--objective", args.objective, f"preset {study.name} is defined for {', '.join(study.objectives)}")
    return study.with_objective(args.objective, args.w_target)


# ---- commands -------------------------------------------------------------------------------------------------
def cmd_presets(args: argparse.Namespace) -> int:
    studies = [load_preset(name) for name in preset_names()]
    if args.json:
        print(json.dumps([s.to_dict() for s in studies], indent=2))
        return 0
    for s in studies:
        free = ", ".join(s.names)
        print(f"{s.name:8s} {s.body.n_links} links, free: {free}; objectives: {', '.join(s.objectives)}")
        print(f"         {s.description}")
    return 0


def _path(field: str, value: str) -> str:
    """A directory or file argument the system can use (not empty, not too long)."""
    if value == "":
        raise ConfigError(field, value, "must name a path")
    try:
        Path(value).exists()
    except OSError as err:
        raise ConfigError(field, value, f"is not a usable path ({err.strerror})") from None
    return value


def _count(field: str, value: int | None, lo: int = 1) -> int | None:
    return None if value is None else check_int(field, value, lo=lo)


def cmd_evaluate(args: argparse.Namespace) -> int:
    _count("--cycles", args.cycles)
    _count("--frames-per-cycle", args.frames_per_cycle)
    _count("--record-last", args.record_last)
    if args.record_last is not None and not args.record:
        raise ConfigError("--record-last", args.record_last, "needs --record FILE.rrd")
    if args.record_last is not None and args.until_periodic is not None:
        raise ConfigError("--record-last", args.record_last, "cannot be combined with --until-periodic (the run's "
                          "length is not known in advance)")
    if args.study is not None:
        _replay_study(args)
    elif args.preset is None:
        raise ConfigError("--preset", None, "is required (or --study NAME to replay a shipped optimum)")
    study = _study(args)
    body, gait = study.body, study.gait
    if args.gait is not None:
        gf = GaitFile.read(args.gait)
        body, gait = gf.body, gf.gait
        if gf.objective is not None and args.objective is None:
            study = study.with_objective(gf.objective.kind, args.w_target or gf.objective.w_target)
    if args.set:
        body, gait = _apply_sets(study, body, gait, _parse_sets(args.set, body.n_links))
    fidelity = args.fidelity or "surrogate"
    if fidelity == "surrogate":
        if args.cycles is not None or args.record or args.until_periodic is not None:
            raise ConfigError("--fidelity", fidelity, "--cycles, --until-periodic and --record apply to the fluid "
                              "solver (coarse, default, paper): the surrogate's motion repeats every cycle")
        record = make_environment(fidelity, study.case, study.objective).evaluate([(body, gait)])[0]
    else:
        record = _evaluate_fluid(args, study, fidelity, body, gait)
    record["objective"] = {"kind": study.objective.kind, "value": study.objective.value(record)}
    if args.json:
        print(json.dumps(record))
    else:
        _print_record(record, body, gait)
    return 0 if record["status"] == "ok" else 1


def _replay_study(args: argparse.Namespace) -> None:
    """--study NAME: the shipped optimum's preset, objective and gait file in place of --preset, --objective, --gait."""
    study = get_study(args.study)
    for flag, value in (("--preset", args.preset), ("--gait", args.gait), ("--objective", args.objective)):
        if value is not None:
            raise ConfigError(flag, value, "cannot be combined with --study (the study names its preset, objective "
                              "and gait)")
    if not study.shipped_path.exists():
        raise ConfigError("--study", args.study, "has no optimum shipped yet (swimopt studies lists what is shipped "
                          "and how far each search is)")
    args.preset, args.objective, args.gait = study.preset, study.objective, str(study.shipped_path)


def _evaluate_fluid(args: argparse.Namespace, study: StudyConfig, fidelity: str, body, gait) -> dict:
    options = {} if args.cycles is None else {"cycles": args.cycles}
    stop = _until_periodic(args)
    if stop is not None:
        options["until_periodic"] = stop
    env = make_environment(fidelity, study.case, study.objective, **options)
    if not args.record:
        return env.evaluate([(body, gait)])[0]
    from swimopt.app.recording import EvaluationRecorder

    recorder = EvaluationRecorder(args.record, recording_id=f"evaluate-{fidelity}", case=study.case,
                                  period=gait.period)
    on_frame = recorder
    if args.record_last is not None:  # frames from the start of the last K periods on
        start = (env.cycles - min(args.record_last, env.cycles)) * gait.period
        on_frame = lambda frame: recorder(frame) if frame["t"] >= start - 1e-9 * gait.period else None  # noqa: E731
    try:
        record = env.evaluate_one(body, gait, on_frame=on_frame, frames_per_cycle=args.frames_per_cycle)
    finally:
        recorder.close()
    size = Path(args.record).stat().st_size
    record["recording"] = {"path": args.record, "frames": recorder.frames, "bytes": size,
                           "bytes_per_cycle": size / max(args.record_last or record.get("cycles") or env.cycles, 1)}
    return record


def _apply_sets(study: StudyConfig, body, gait, sets: dict[str, float]):
    """--set values applied to (body, gait), then the preset's derived parameters recomputed from the result
    (var3: L2 = 3 - L1 - L3 follows L1 and L3); a derived parameter cannot be set itself."""
    derived = dict(study.derived)
    for name, value in sets.items():
        if name in derived:
            raise ConfigError(f"--set {name}", value, f"is derived in preset {study.name} ({name} = {derived[name]}): "
                              f"set the free parameters ({', '.join(study.names)}) instead")
    body, gait = apply_values(body, gait, sets)
    x = study.design_of(body, gait)
    if derived:
        values = study.values(x)
        body, gait = apply_values(body, gait, {name: values[name] for name in derived})
    if not study.feasible_set().contains(x):
        print(f"swimopt: note: this design lies outside preset {study.name}'s parameter ranges and constraints "
              f"({', '.join(study.constraints) or 'none'}); it is evaluated all the same", file=sys.stderr)
    return body, gait


def _parse_sets(items: list[str], n_links: int, option: str = "--set") -> dict[str, float]:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(option, item, "must be NAME=VALUE, e.g. A1=0.8")
        name = name.strip()
        check_parameter_name(option, name, n_links)
        try:
            out[name] = float(value)
        except ValueError:
            raise ConfigError(f"{option} {name}", value, "must be a number") from None
    return out


def _print_record(record: dict, body, gait) -> None:
    print(f"gait: A = {list(gait.amplitudes)}, phi = {list(gait.phases)}, f = {gait.frequency:g}; "
          f"body: 2a = {list(body.major_axes)}")
    if record["status"] != "ok":
        print(f"status: {record['status']} ({record['reason']})")
        _print_mach(record)
        return
    rows = [("speed U_t", record["speed"], "U_ref"), ("work W_tot", record["work"], ENERGY_UNIT),
            ("positive work", record["positive_work"], ENERGY_UNIT),
            ("negative work", record["negative_work"], ENERGY_UNIT),
            ("efficiency F_eta", record["efficiency"], ""), ("speed score F_U", record["speed_score"], ""),
            ("rotation per cycle", record["rotation"], "rad")]
    for label, value, unit in rows:
        print(f"  {label:20s} {value: .6g} {unit}")
    print(f"  objective ({record['objective']['kind']}) = {record['objective']['value']:.6g}"
          f"   [{record['fidelity']}, {record['wall_s'] * 1e3:.2f} ms]")
    cycles = ObjectiveConfig(record["objective"]["kind"]).per_cycle(record)
    change = last_period_change(cycles)
    if change is not None and math.isfinite(change):
        verdict = "periodic to 1 %" if change < 0.01 else "not yet periodic: run more cycles"
        print(f"  change of the objective over the last period: {100 * change:.2g} % ({verdict}; "
              f"{len(cycles)} periods from rest, per period in --json's per_cycle)")
    stop = record.get("until_periodic")
    if stop is not None:
        ended = (f"stopped when periodic, after {record['cycles']} of {record['max_cycles']} periods"
                 if record["cycles"] < record["max_cycles"] else f"not periodic within {record['max_cycles']} "
                 f"periods (changes of {stop['tol']:g} or more in the last {stop['periods']})")
        print(f"  --until-periodic {stop['tol']:g}: {ended}")
    _print_mach(record)


def _print_mach(record: dict) -> None:
    if record.get("mach_max") is not None:
        print(f"  highest lattice Mach number of the fluid: {record['mach_max']:.3g} (a run stops above the grid's "
              f"mach_limit, 0.3 in the presets)")


def cmd_optimize(args: argparse.Namespace) -> int:
    workspace, job_id = workspace_of(_path("--out", args.out))
    if args.rerun_url is not None and not re.fullmatch(r"rerun(\+https?)?://[\w.\-\[\]:]+(/\S*)?", args.rerun_url):
        raise ConfigError("--rerun-url", args.rerun_url, "must be a Rerun URL such as "
                          "rerun+http://127.0.0.1:9876/proxy")
    spec = None if args.resume else _job_spec(args)
    if args.background:
        manager = JobManager(workspace)
        if args.resume:
            manager.resume(job_id)
        else:
            manager.start(spec, job_id)
        print(f"job {job_id} running in the background; follow it with: swimopt jobs --workspace {workspace}")
        return 0
    recorder = None
    if args.record or args.rerun_url:
        from swimopt.app.recording import JobRecorder

        job = spec or read_job_spec(args.out)
        recorder = JobRecorder(job_id, job.study.names, Path(args.out) / "recording.rrd", args.rerun_url,
                               fluid=job.strategy != "source")
    try:
        with ProgressReporter(label=job_id) as progress:
            result = run_job(spec, args.out, Reporters(progress, recorder), overwrite=args.overwrite, resume=args.resume)
    finally:
        if recorder is not None:
            recorder.close()
    summary: dict[str, Any] = {"job": result.job_id, "status": result.status, "out": str(result.out_dir),
                               "updates": result.updates, "evaluations": result.evaluations, "best": None}
    if result.best is not None:
        summary["best"] = {k: result.best[k] for k in ("objective", "params", "fidelity", "metrics")}
    if args.json:
        print(json.dumps(summary))
    elif result.best is None:
        print(f"{result.status}: no successful evaluation; see {result.out_dir / 'history.jsonl'}")
    else:
        params = ", ".join(f"{k} = {v:.4f}" for k, v in result.best["params"].items())
        counts = ", ".join(f"{n} {f}" for f, n in result.evaluations.items())
        print(f"best objective = {result.best['objective']:.6g} ({result.best['fidelity']}) at {params}")
        print(f"{result.status}: {counts} evaluations in {result.updates} updates; job written to {result.out_dir}")
    return 0 if result.status == "finished" else 1


def _job_spec(args: argparse.Namespace) -> JobSpec:
    if not args.preset:
        raise ConfigError("--preset", None, "is required for a new job (or pass --resume)")
    study = _study(args)
    strategy, target = args.strategy, args.target_grid
    if args.fidelity is not None:
        if args.strategy is not None:
            raise ConfigError("--fidelity", args.fidelity, "cannot be combined with --strategy (use --target-grid)")
        strategy = "source" if args.fidelity == "surrogate" else "target"
        target = target if args.fidelity == "surrogate" else args.fidelity
    fluid = ", ".join(f for f in fidelities() if f != "surrogate")
    if (strategy or "source") != "source" and target == "surrogate":
        raise ConfigError("--target-grid", target, f"must be a fluid grid ({fluid}): the target task runs the fluid "
                          "solver")
    if strategy == "chain" and args.middle_grid == "surrogate":
        raise ConfigError("--middle-grid", args.middle_grid, f"must be a fluid grid ({fluid}): the chain's middle "
                          "task runs the fluid solver")
    return JobSpec(study=study, strategy=strategy or "source", target_grid=target, alpha_c=args.alpha_c,
                   population=args.population, seed=args.seed, updates=args.updates,
                   target_updates=args.target_updates, target_patience=args.target_patience,
                   target_min_gain=args.target_min_gain, start_design=_start_design(study, args.start_at),
                   middle_grid=args.middle_grid,
                   middle_updates=args.middle_updates, record_frames=not args.no_frames, backend=args.backend,
                   address=args.address, workers=args.workers, eval_timeout_s=args.timeout, until_periodic=_until_periodic(args))


def _start_design(study: StudyConfig, items: list[str]) -> tuple[float, ...] | None:
    """--start-at's design: the named values over the preset's base swimmer (None: not given)."""
    if not items:
        return None
    values = _parse_sets(items, study.body.n_links, "--start-at")
    unknown = sorted(set(values) - set(study.names))
    if unknown:
        raise ConfigError("--start-at", unknown, f"is not a free parameter of {study.name} ({', '.join(study.names)})")
    return tuple(float(v) for v in study.design_of(*apply_values(study.body, study.gait, values)))


def cmd_jobs(args: argparse.Namespace) -> int:
    _path("--workspace", args.workspace)
    jobs = JobManager(args.workspace, readonly=True).list() if (Path(args.workspace) / "swimopt.db").exists() else []
    if args.json:
        print(json.dumps([{k: v for k, v in vars(j).items() if k != "spec"} for j in jobs]))
        return 0
    if not jobs:
        print(f"no jobs in {args.workspace}")
        return 0
    print(f"{'job':32s} {'status':11s} {'phase':7s} {'progress':>8s} {'evaluations':24s} best")
    for j in jobs:
        counts = ", ".join(f"{n} {f}" for f, n in j.evaluations.items()) or "-"
        best = "-" if j.best_objective is None else f"{j.best_objective:.6g}"
        print(f"{j.id:32s} {j.status:11s} {j.phase:7s} {j.progress:8.0%} {counts:24s} {best}")
        if j.error:
            print(f"{'':32s} {j.error}")
    return 0


def cmd_kill(args: argparse.Namespace) -> int:
    _path("--workspace", args.workspace)
    if not (Path(args.workspace) / "swimopt.db").exists():
        raise ConfigError("--workspace", args.workspace, "holds no jobs (no swimopt.db)")
    manager = JobManager(args.workspace)
    info = manager.get(args.job)
    if info.status != "running":
        print(f"job {args.job} is not running ({info.status})")
        return 1
    manager.cancel(args.job)
    if args.job in search_names():  # a study's search: resumed by name
        again = f"swimopt studies run {args.job} --workspace {args.workspace}"
    else:
        again = f"swimopt optimize --out {info.out_dir} --resume"
    print(f"asked job {args.job} to stop; resume it with: {again}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    if args.out == "":
        raise ConfigError("--out", "", "must name a file")
    gf = export_gait(_path("run_dir", args.run_dir), args.evaluation)
    path = gf.write(_path("--out", args.out))
    value = gf.objective.value(gf.metrics) if gf.objective else None
    shown = "failed evaluation" if value is None else f"{value:.6g}"
    print(f"wrote {path} ({gf.objective.kind if gf.objective else 'objective'} = {shown})")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from swimopt.solver.lbm.runtime import init_taichi

    if args.case == "eldredge":
        return _validate_eldredge(args)
    if args.case == "convergence":
        return _validate_convergence(args)
    if args.case == "energy":
        return _validate_energy(args)
    if args.case == "settling":
        return _validate_settling(args)
    init_taichi(args.threads)
    from swimopt.solver.lbm.cylinder import run_cylinder

    try:
        domain = tuple(float(v) for v in args.domain.split(","))
    except ValueError:
        domain = ()
    if len(domain) != 2:
        raise ConfigError("cylinder.domain", args.domain, "must be two numbers LX,LY (diameters)")
    result = run_cylinder(args.re, 30 if args.resolution is None else args.resolution, domain, x_c=args.xc)
    scalars = {k: v for k, v in result.items() if not isinstance(v, (list, tuple, dict))}
    if args.json:
        print(json.dumps(scalars))
    else:
        for key in ("cd_mean", "cl_amp", "strouhal", "recirculation_length", "slip_max", "blockage", "ok", "reason"):
            if key in scalars:
                print(f"  {key:22s} {scalars[key]}")
    return 0 if result.get("ok", True) else 1


def _validate_convergence(args: argparse.Namespace) -> int:
    from swimopt.app.validation import METRICS, metric_convergence

    grids = [g.strip() for g in args.grids.split(",") if g.strip()]
    result = metric_convergence(grids, args.cycles, args.preset, args.gait, args.threads)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{args.preset} sample gait, {args.cycles} periods from rest, metrics of the last one")
        for r in result["runs"]:
            print(f"  {r['grid']:>10s} dx = {r['finest_dx']:<6g} {r['status']:>8s} "
                  + "  ".join(f"{m} {r[m]:.5g}" for m in METRICS if r[m] is not None) + f"   ({r['wall_s']:.0f} s)")
        for m, o in result["orders"].items():
            print(f"  {m}: observed order {o['order']:.2f}, extrapolated {o['extrapolated']:.5g}" if o["monotone"]
                  else f"  {m}: non-monotone convergence, no order")
    return 0 if all(r["status"] == "ok" for r in result["runs"]) else 1


def _validate_eldredge(args: argparse.Namespace) -> int:
    """The three-link fish: the middle link's x, y, rotation at integer times, beside the inviscid comparator."""
    from swimopt.solver.eldredge import EldredgeCase, load_grid, run_eldredge
    from swimopt.solver.lbm.runtime import init_taichi

    try:
        case = EldredgeCase(duration=20.0 if args.time is None else args.time,
                            density=1.0 if args.density is None else args.density, gap=args.gap)
    except ConfigError as err:  # name the option, not the case's field
        raise ConfigError("--" + err.field.split(".")[-1].replace("duration", "time"), err.value, err.allowed) from None
    grid = load_grid(args.grid or "eldredge-default")
    if args.mach is not None:
        limit = grid.mach_limit
        if not (isinstance(args.mach, float) and 0.0 < args.mach <= limit):
            raise ConfigError("--mach", args.mach, f"must lie in (0, {limit:g}] (the grid's mach_limit)")
        grid = grid.with_(mach=args.mach, dt=None, name=f"{grid.name}@mach{args.mach:g}")
    init_taichi(args.threads)
    result = run_eldredge(case, grid)
    if args.json:
        print(json.dumps(result))
    else:
        inv = result["inviscid"]
        print(f"eldredge (density {case.density:g}, gap {case.gap:g}) on {result['grid']} (finest dx = "
              f"{result['dx']:g}, Mach {result['mach']:g}): {result['status']} ({result['reason']}), {result['wall_s']:.0f} s")
        print(f"  {'t':>4s} {'x2':>9s} {'y2':>9s} {'rotation':>9s}   inviscid: {'x2':>9s} {'y2':>9s} {'rotation':>9s}")
        for k, t in enumerate(result["t"]):
            print(f"  {t:4g} {result['x'][k]:9.4f} {result['y'][k]:9.4f} {result['rotation'][k]:9.4f}             "
                  f"{inv['x'][k]:9.4f} {inv['y'][k]:9.4f} {inv['rotation'][k]:9.4f}")
    return 0 if result["status"] == "ok" else 1


_SETTLING_OPTIONS = {"settling.density": "--density", "settling.duration": "--time", "settling.offset": "--offset",
                     "settling.resolution": "--resolution", "settling.mach": "--mach", "units.mach": "--mach"}


def _validate_settling(args: argparse.Namespace) -> int:
    """The settling disk: terminal velocity, Re_t and C_D beside Wachs's (2009) values."""
    from swimopt.solver.lbm.runtime import init_taichi
    from swimopt.solver.settling import SettlingCase, run_settling

    options = {"density": args.density, "duration": args.time, "offset": args.offset}
    if args.length is not None:  # the disk starts 10 d below the top, as in Wachs's channel
        options["length"] = check_number("--length", args.length, lo=16.0, hi=4096.0)
        options["start"] = options["length"] - 10.0
    mach = 0.12 if args.mach is None else args.mach
    try:
        case = SettlingCase(**{k: v for k, v in options.items() if v is not None})
        if args.resolutions is not None:
            return _settling_convergence(args, case, mach)
        init_taichi(args.threads)
        result = run_settling(case, 16 if args.resolution is None else args.resolution, mach=mach,
                              callback=None if args.json else _settling_progress)
    except ConfigError as err:  # name the option, not the case's field
        option = _SETTLING_OPTIONS.get(err.field)
        if option is None:
            raise
        raise ConfigError(option, err.value, err.allowed) from None
    if args.json:
        print(json.dumps(result))
        return 0 if result["status"] == "ok" else 1
    c, ref = result["case"], result["reference"]
    print(f"settling disk, rho_s / rho_f = {c['density']:g}, channel {c['width']:g} d x {c['length']:g} d, "
          f"{result['resolution']} cells per d (tau {result['tau']:.4f}, Mach {result['mach']:.3g}): "
          f"{result['status']} ({result['reason']}), {result['wall_s']:.0f} s")
    print(f"  terminal velocity {result['terminal_velocity']:.4f} (over the last {c['average']:g} d/u_ref, spread "
          f"{100 * result['terminal_spread']:.1f} %), Re_t {result['re_terminal']:.1f}, C_D {result['cd_terminal']:.3f}, "
          f"offset from the axis {result['lateral_offset']:+.3f} d")
    print(f"  largest settling velocity {result['max_velocity']:.4f} (Re {result['re_max']:.1f})")
    if ref:
        print(f"  reference {ref['source']}: velocity {ref['velocity']:.4f}, Re_t {ref['re']:g}, C_D {ref['cd']:g}; "
              f"Re_t {100 * (result['re_terminal'] / ref['re'] - 1):+.1f} %")
    else:
        print("  no published reference for this case (Wachs 2009: width 4, nu 0.008088, g 10, density 1.5 or 3)")
    return 0 if result["status"] == "ok" else 1


def _settling_progress(p: dict) -> None:
    print(f"  t = {p['t']:5.1f} d/u_ref: {p['height']:6.2f} d above the bottom, Re {p['re']:.1f}", file=sys.stderr)


def _settling_convergence(args: argparse.Namespace, case, mach: float) -> int:
    from swimopt.app.validation import settling_convergence
    from swimopt.solver.lbm.runtime import init_taichi

    if args.resolution is not None:
        raise ConfigError("--resolutions", args.resolutions, "cannot be combined with --resolution")
    try:
        resolutions = [int(v) for v in args.resolutions.split(",")]
    except ValueError:
        raise ConfigError("--resolutions", args.resolutions, "must be whole numbers of cells per d, e.g. 16,24,36") from None
    for r in resolutions:  # refuse a resolution the channel cannot take before running the coarser ones
        check_int("--resolutions", r, lo=8, hi=256)
        case.grid_lu(r)
    init_taichi(args.threads)
    result = settling_convergence(case, resolutions, mach)
    if args.json:
        print(json.dumps(result))
    else:
        ref = result["reference"]
        print(f"settling disk, rho_s / rho_f = {case.density:g}, Mach {mach:g}" +
              (f"; reference {ref['source']}: Re_t {ref['re']:g}" if ref else ""))
        for r in result["runs"]:
            print(f"  {r['resolution']:4d} cells per d (tau {r['tau']:.4f}): {r['status']}, Re_t {r['re_terminal']:.1f}, "
                  f"C_D {r['cd_terminal']:.3f}, offset {r['lateral_offset']:+.3f} d ({r['wall_s']:.0f} s)")
        o = result["order"]
        if o and o["monotone"]:
            dev = f" ({100 * (o['extrapolated'] / ref['re'] - 1):+.1f} % from the reference)" if ref else ""
            print(f"  observed order {o['order']:.2f}, extrapolated Re_t {o['extrapolated']:.1f}{dev}")
        elif o:
            print("  non-monotone convergence: no order")
    return 0 if all(r["status"] == "ok" for r in result["runs"]) else 1


def _validate_energy(args: argparse.Namespace) -> int:
    """One gait's energy budget over the last of `--cycles` periods from rest (`solver.energy`)."""
    from swimopt.app.validation import energy_budget

    result = energy_budget(args.preset, args.grid or "default", args.cycles, args.gait, args.samples, args.threads)
    if args.json:
        print(json.dumps(result))
    elif result["status"] != "ok":
        print(f"energy budget on {result['grid']}: {result['status']} ({result['reason']})")
    else:
        w = result["work"]
        print(f"{args.preset} on {result['grid']}, period {args.cycles} from rest (t = {result['t0']:.4g} .. "
              f"{result['t1']:.4g}), energies as fractions of the hinge work W = {result['work_units']:.5g} "
              f"(in {result['energy_unit_name']})")
        for key in ("work_positive", "work_negative", "d_links", "d_fluid", "d_acoustic", "dissipation", "residual",
                    "links_residual", "interface_residual", "fluid_residual"):
            print(f"  {key:20s} {result[key] / w:+.4f}")
        for i, (net, pos, neg) in enumerate(zip(result["hinge_work"], result["hinge_positive"],
                                                 result["hinge_negative"])):
            print(f"  hinge {i + 1}: net {net / w:+.4f}, positive {pos / w:+.4f}, negative {neg / w:+.4f}")
    return 0 if result["status"] == "ok" else 1


def cmd_bench(args: argparse.Namespace) -> int:
    from swimopt.app.bench import bench_evaluate, bench_lbm, bench_surrogate

    for name in ("seeds", "target_updates", "batch", "n", "steps", "repeat", "cycles", "threads", "workers"):
        _count("--" + name.replace("_", "-"), getattr(args, name))

    if args.target == "transfer":
        from swimopt.app.bench import bench_transfer

        result = bench_transfer(args.preset, args.target_grid, args.seeds, args.out, args.cycles, args.target_updates,
                                args.workers, progress=lambda line: print(f"  {line}", file=sys.stderr, flush=True),
                                strategies=[name.strip() for name in args.strategies.split(",") if name.strip()])
        if args.json:
            print(json.dumps(result))
        else:
            summary = dict(result["summary"])
            periodic = summary.pop("periodic")
            for strategy, s in summary.items():
                print(f"{strategy:22s} {s}")
            for strategy, s in (periodic or {}).items():
                print(f"{strategy + ' (periodic)':22s} {s}")
        if "stopped" in result:
            print(f"swimopt: bench transfer stopped: {result['stopped']}", file=sys.stderr)
            return 1
        return 0
    if args.target == "job":
        from swimopt.app.bench import bench_job

        check_int("--updates", args.updates, lo=1, hi=100000)
        check_int("--population", args.population, lo=2, hi=1024)
        result = bench_job(args.preset, args.population, args.updates)
        if args.json:
            print(json.dumps(result))
        else:
            parts = ", ".join(f"{k} {v:.2f} s" for k, v in result["seconds"].items())
            print(f"surrogate job {result['preset']}, {result['population']} x {result['updates']} = "
                  f"{result['evaluations']} evaluations: {result['wall_s']:.2f} s ({result['evaluations_per_s']:.0f} "
                  f"evaluations/s; {parts}; target {result['target_s']:g} s; before it, the process's one-time "
                  f"start-up of the optimiser's libraries: {result['warmup_s']:.1f} s) [{result['status']}]")
        return 0
    if args.target == "explorer":
        from swimopt.app.bench import bench_explorer

        result = bench_explorer(check_number("--seconds", args.seconds, lo=1.0, hi=3600.0))
        if args.json:
            print(json.dumps(result))
        else:
            print(f"explorer idle (page open, animation paused, WebGL in software): browser "
                  f"{result['browser_cores']:.1%} of a core, server {result['server_cores']:.1%}, "
                  f"over {result['seconds']:.0f} s")
        return 0 if result["page_loaded"] else 1
    if args.target == "evaluate":
        grids = [g.strip() for g in args.grid.split(",") if g.strip()]
        result = {"cycles": args.cycles or 30, "runs": [bench_evaluate(g, args.cycles or 30, args.threads) for g in grids]}
        if args.json:
            print(json.dumps(result))
        else:
            for run in result["runs"]:
                shares = ", ".join(f"{k} {v:.0%}" for k, v in run["shares"].items())
                print(f"evaluate ref3 sample on {run['grid']}, {run['cycles']} cycles: {run['wall_s']:.1f} s "
                      f"({run['seconds_per_period']:.1f} s per period; {shares}); "
                      f"{'projected ' if run['projected'] else ''}30 cycles: {run['projected_30_cycles_s']:.0f} s "
                      f"= {run['core_minutes_30_cycles']:.1f} core-minutes [{run['status']}]")
        return 0
    if args.target == "lbm":
        result = bench_lbm(n=args.n, steps=args.steps, threads=args.threads)
        if args.json:
            print(json.dumps(result))
        else:
            print(f"lbm periodic {args.n}x{args.n}, BGK + Guo forcing, f32, {result['threads']} threads: "
                  f"{result['mlups']:.0f} MLUPS ({result['measured_bound_fraction']:.0%} of the copy bound measured now, "
                  f"{result['bandwidth']['copy_mlups']:.0f} MLUPS = {result['bandwidth']['bandwidth_gbs']:.1f} GB/s; "
                  f"{result['bandwidth_fraction']:.0%} of the machine's estimated bound; against lbmpy's kernel in "
                  "the same sitting: docs/bench_lbmpy.py)")
            print(f"  with the IBM on (3-link swimmer, {result['ibm']['markers']} markers): {result['ibm']['mlups']:.0f} MLUPS")
            lv = result["levels"]
            print(f"  default preset, {len(lv['levels'])} levels: {lv['mlups']:.0f} MLUPS over all levels' updates, "
                  f"{lv['seconds_per_coarse_step'] * 1e3:.1f} ms per coarse step")
            la = result["launch"]
            print(f"  kernel launch {la['empty_us']:.0f} us; a 300-element loop: parallel {la['parallel_us']:.0f} us, "
                  f"serial {la['serial_us']:.0f} us; with the coupled step's arguments {la['args_us']:.0f} us, "
                  f"{la['args_launcher_us']:.0f} us through the solver's launcher")
            spread = ", ".join(f"{n}: {c:.2f}" for n, c in result["loop_spread"]["cores_used"].items())
            print(f"  cores used by a loop of n iterations: {spread}")
        return 0
    result = bench_surrogate(batch=args.batch, repeat=args.repeat)
    if args.json:
        print(json.dumps(result))
    else:
        for name, r in result["results"].items():
            print(f"surrogate {name} ({r['links']} links): {r['gaits_per_s']:,.0f} gaits/s "
                  f"(batch {result['batch']}, {result['samples_per_period']} samples per period, best of {result['repeat']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
