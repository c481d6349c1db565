"""The self-propelled swimmer in the fluid: LBM (nested grid) + direct-forcing IBM + Pinocchio multibody dynamics.

One fluid step of the finest level (dt) couples explicitly (paper Sec. II, Fig. 1; Suzuki & Inamuro 2011):

1. the fluid is at t_k, the body at state S_k (base x, y, theta and rates; hinges prescribed in closed form);
2. the hydrodynamic wrench of the last step on each link is the reaction of the IBM force plus the rate of change
   of the momentum of the fluid enclosed by the link (the internal-mass term, which keeps explicit coupling of
   neutrally buoyant links stable):  W_i = -sum_b f_b dS_b + d/dt integral_{link i} rho u dV;
3. the base accelerations (forward dynamics) and hinge torques (inverse dynamics) follow from the partitioned
   Eq. 9 with those wrenches (`solver.dynamics`), stabilised by a lagged added mass: (M + M_A) a_{k+1} =
   tau + J^T W_k + M_A a_k, M_A the fluid a link drags along in one step (`stabilising_mass`; without it the
   explicit coupling of these neutrally buoyant links oscillates with growing amplitude); the base is advanced
   t_k -> t_{k+1} by classical Runge-Kutta with the wrenches held over the step;
4. the markers are placed on the links at S_{k+1}, the IBM force for the next fluid step is computed and spread
   (multi-direct forcing), and the fluid steps.

A run starts from rest: the fluid at rest and zero total momentum (linear and angular) of fluid plus links. The
hinges are prescribed and generally move at t = 0, so the base starts at the velocity that gives the links zero
momentum (`Multibody.base_velocity_at_zero_momentum`); a base at rest would hand the chain the momentum
M_bs dq_s/dt(0), proportional to the links' density, that the coupled system then keeps (a heavy chain drifts).

The window follows the body's centroid between coarse steps. A run from rest lasts `cycles` gait periods, or stops
earlier once its objective is periodic when the environment has an early stop (`solver.periodic.PeriodicStop`, the
record's `until_periodic`, `cycles` run of `max_cycles`, `last_change`); the metrics (`solver.metrics`) come from
the last period run: U_t from the centroid displacement over the period, W_tot the integral of
P_tot = sum tau_i dq_i/dt. The record's `per_cycle` holds the same metrics for every period from rest
(so a run of N cycles also gives the objective of every shorter run, and shows how close it is to periodic). A run
that diverges (non-finite fields, Mach or tau limits, the body leaving the finest level) stops and returns a failed
record with the reason; it never raises into the caller.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from swimopt.solver.body import BodyConfig
from swimopt.solver.case import CaseConfig
from swimopt.solver.coupling import enclosed_about_origin, hydrodynamic_wrench, stabilising_inertia
from swimopt.solver.dynamics import N_BASE, Multibody, rk4_base_step
from swimopt.solver.errors import ConfigError, check_number
from swimopt.solver.gait import GaitConfig
from swimopt.solver.metrics import (ObjectiveConfig, efficiency, failed_record, last_period_change, ok_record,
                                    speed_score)
from swimopt.solver.periodic import PeriodicStop

CHECKS_PER_CYCLE = 20  # fluid health checks per gait period
SAMPLES_PER_CYCLE = 200  # stored time-series samples per period (metrics use every finest step)


def initial_pose(body: BodyConfig, gait: GaitConfig, anchor: Sequence[float] = (0.0, 0.0),
                 heading: float = math.pi / 2) -> np.ndarray:
    """Head pose (x, y, theta) at t = 0: the chain in its initial shape, its tail-to-head axis along `heading`
    (default +y, the long direction of the paper's domain) and its centroid at `anchor`."""
    poses = body.link_poses(gait.angles(0.0))
    axis = poses[0, :2] - poses[-1, :2]
    theta0 = heading - math.atan2(axis[1], axis[0])
    rot = np.array([[math.cos(theta0), -math.sin(theta0)], [math.sin(theta0), math.cos(theta0)]])
    centroid = (body.masses[:, None] * poses[:, :2]).sum(0) / body.mass
    head = np.asarray(anchor, dtype=float) - rot @ centroid
    return np.array([head[0], head[1], theta0])


def wake_heading(body: BodyConfig, gait: GaitConfig, grid_config) -> float:
    """The heading for `initial_pose` (+y or -y) that sends the swimmer towards the short side of the finest level
    in y (from the window's anchor), so that its wake trails into the long side.

    The paper's boxes are not symmetric about the swimmer's start (finest [-2, 6] in y around 0, then [-4, 12] and
    [-12, 36]): a swimmer heading into -y keeps 6 chords of its wake on the finest level, one heading into +y only
    the 2 chords below the anchor, about a chord behind its tail. The metrics of a swimmer in a fluid at rest do
    not depend on which way it swims, but the solver's did: on `coarse`, ref3's fastest design swims 4 % faster
    turned round (docs/validation.md, "Swimming direction"). Which way a gait swims is the potential-flow
    surrogate's answer (`solver.surrogate`: its centroid displacement over a period, in the head link's axes at
    t = 0; milliseconds); a gait it sees barely move, or a grid symmetric in y, keeps +y."""
    from swimopt.solver.surrogate import SurrogateEnvironment

    box = grid_config.levels[-1]
    anchor = grid_config.window_anchor or box.centre
    below, above = anchor[1] - box.y0, box.y1 - anchor[1]
    if math.isclose(below, above, rel_tol=1e-9):
        return math.pi / 2
    along = SurrogateEnvironment().evaluate_arrays([body], [gait])["displacement"][0]  # head axes at t = 0
    theta0 = initial_pose(body, gait, anchor)[2]  # the head link's angle when heading +y
    up = math.sin(theta0) * along[0] + math.cos(theta0) * along[1]  # y of that displacement, heading +y
    towards_short = up < 0 if below < above else up > 0
    return math.pi / 2 if towards_short or abs(up) < 1e-9 * body.length else -math.pi / 2


def stabilising_mass(body: BodyConfig, dx: float) -> np.ndarray:
    """Per link (m_1, m_2, I): an upper estimate of the fluid mass the direct-forcing IBM drags along with a link
    in one step — the potential-flow added mass (Eq. 13) plus the fluid in the link and in a band of
    STABILISING_BAND cells around its outline (`solver.coupling.stabilising_inertia`) — used to stabilise the
    explicit coupling of neutrally buoyant links.

    With the lagged term (M + M_A) a_{k+1} = W_k + M_A a_k, a fluid response W_k ~ -K dt (a_k) stays stable
    while 4 M_A + 2 M > K dt (the root of the step-to-step amplification at -1), and an over-estimate of M_A
    costs only an O(dt da/dt) lag; the band mass at 2.5 cells sat at that margin for forcing along a link."""
    return np.array([stabilising_inertia(a, body.b, body.fluid_density, added, dx)
                     for a, added in zip(body.a, body.added_inertias)])


@dataclass
class RunSeries:
    """Time series of a coupled run, sampled SAMPLES_PER_CYCLE times per period, case units."""

    t: list = field(default_factory=list)
    centroid: list = field(default_factory=list)
    joint_power: list = field(default_factory=list)  # tau_i dq_i/dt


class SwimmerRun:
    """One coupled simulation of `body` driven by `gait` from rest, on a `solver.lbm.grid.NestedGrid`, the head
    starting at `initial_base` (x, y, theta; default `initial_pose` at the grid's window anchor)."""

    def __init__(self, body: BodyConfig, gait: GaitConfig, grid, *, ibm_iterations: int | None = None,
                 on_frame: Callable[[dict], None] | None = None, frames_per_cycle: int = 0,
                 initial_base: Sequence[float] | None = None):
        from swimopt.solver.lbm.ibm import DEFAULT_ITERATIONS, DEFAULT_RETRACTION, ImmersedBoundary

        gait.check_body(body)
        self.body, self.gait, self.grid = body, gait, grid
        self.mb = Multibody(body)
        self.dt = grid.units(grid.n_levels - 1).dt  # finest step, case units
        axes = [(a, body.b) for a in body.a]
        fine = grid.units(grid.n_levels - 1)
        b_lu = body.b / fine.dx
        if b_lu <= 1.1:
            raise ConfigError("grid.finest_dx", fine.dx, f"must resolve the links' half thickness b = {body.b:g} "
                              f"with at least one cell (b / dx = {b_lu:.2f})")
        # thin links: retract the markers less, so that at least one cell remains between the two faces
        retraction = min(DEFAULT_RETRACTION, b_lu - 1.1)
        self.ibm = ImmersedBoundary(grid.finest, fine, axes, iterations=ibm_iterations or DEFAULT_ITERATIONS,
                                    origin=grid.level_origin(grid.n_levels - 1), measure_slip=False,
                                    retraction_lu=retraction)
        self.t = 0.0
        self.q_base = (initial_pose(body, gait, grid.window_anchor) if initial_base is None
                       else np.array(initial_base, dtype=float))
        q0 = np.concatenate([self.q_base, gait.angles(0.0)])
        # from rest: fluid and chain start with zero total momentum. The hinges move at t = 0 (dq/dt != 0 in
        # general), so the base starts with the velocity that makes the links' momentum zero (their impulsive
        # reaction to the hinges' start), not at rest, which would give the chain the momentum M_bs dq_s/dt
        self.v_base = self.mb.base_velocity_at_zero_momentum(q0, gait.rates(0.0))
        self.tau = np.zeros(body.n_joints)
        self.series = RunSeries()
        self.on_frame, self.frames_per_cycle = on_frame, frames_per_cycle
        self._wrench = np.zeros((body.n_links, 3))
        self._enclosed = None
        self._ibm_force = None
        self._energy: dict[int, np.ndarray] = {}  # per cycle: net, positive, negative work (sum over joints)
        self._hinge_work = np.zeros((3, body.n_joints))  # since the start, per hinge: net, positive, negative
        self._total_work_parts = np.zeros(2)  # since the start: positive, negative parts of P_tot dt
        self.work_on_fluid = 0.0  # since the start: -integral sum_i W_i . V_i dt, the links' work on the fluid
        self.forcing_work = 0.0  # since the start: the IBM force's work on the lattice's fluid at the markers' velocity
        self._failure: tuple[str, str] | None = None
        self.mach_max = 0.0  # the highest lattice Mach number of the fluid at the checks so far (`NestedGrid.status`)
        self._timers = {"lbm": 0.0, "ibm": 0.0, "dynamics": 0.0}
        self._power = np.zeros(body.n_joints)
        self._a_prev = np.concatenate([np.zeros(N_BASE), gait.accelerations(0.0)])
        self._stabilising_mass = stabilising_mass(body, fine.dx)
        self.states = self._link_states(q0, np.concatenate([self.v_base, gait.rates(0.0)]))
        self.ibm.set_states(self.states)  # the enclosed-fluid integral needs the bodies placed

    # ---- one finest step ---------------------------------------------------------------------------------------
    def _link_states(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        poses, vels = self.mb.link_states(q, v)
        return np.concatenate([poses, vels], axis=1)

    def _place(self, q: np.ndarray, v: np.ndarray) -> None:
        """Markers at the links of state (q, v); IBM force of the coming fluid step."""
        t0 = time.perf_counter()
        self.states = self._link_states(q, v)
        self.ibm.rebase(self.grid.level_origin(self.grid.n_levels - 1))
        self._ibm_force = self.ibm.apply(self.states)
        self._timers["ibm"] += time.perf_counter() - t0

    def _internal(self) -> tuple[np.ndarray, np.ndarray]:
        """Momentum (n, 2) and angular momentum about the world origin (n,) of the fluid inside each link. The
        window may have moved since the links were placed: the integral follows it (`ImmersedBoundary.rebase`)."""
        self.ibm.rebase(self.grid.level_origin(self.grid.n_levels - 1))
        return enclosed_about_origin(self.ibm.enclosed_momentum(), self.states[:, :2])

    def before_finest(self, grid) -> None:
        """Hook of `NestedGrid.step`: couple the body to the fluid at the current finest time t_k.

        The previous fluid step ran with the markers of S_{k-1}; its IBM force and the change of the enclosed
        fluid's momentum give the wrenches that advance the body to S_k, whose markers force the next step."""
        if self._failure is not None:
            return
        t0 = time.perf_counter()
        p_in, l_in = self._internal()
        self._timers["ibm"] += time.perf_counter() - t0
        if self._enclosed is not None:
            f = self._ibm_force
            # the markers that forced the last step moved with self.states: sum_b f_b . u^d_b dS on the fluid
            self.forcing_work -= float(np.sum(f.force * self.states[:, 3:5]) + np.sum(f.torque * self.states[:, 5])) * self.dt
            wrench = hydrodynamic_wrench(f, self.states[:, :2], self._enclosed, (p_in, l_in), self.dt)
            if not self._advance(wrench):
                return
        self._enclosed = (p_in, l_in)
        angles, rates, _ = self.gait.kinematics(self.t)
        self._place(np.concatenate([self.q_base, angles]), np.concatenate([self.v_base, rates]))

    def _advance(self, wrench: np.ndarray) -> bool:
        """Advance the body over one finest step under `wrench` (n, 3): hinge torques, work, RK4 of the base."""
        if not np.all(np.isfinite(wrench)):
            self._failure = ("diverged", f"non-finite hydrodynamic force at t = {self.t:.4g}")
            return False
        self._wrench = wrench
        t0 = time.perf_counter()
        g, t, dt = self.gait, self.t, self.dt
        angles, rates, accelerations = g.kinematics(t)
        q = np.concatenate([self.q_base, angles])
        v = np.concatenate([self.v_base, rates])
        # added-mass stabilisation: (M + M_A) a = ... + M_A a_prev, consistent to O(dt da/dt) (see module doc)
        jac = self.mb.link_jacobians(q)
        m_a = self.mb.link_mass_matrix(q, self._stabilising_mass, jac)
        f_a = m_a @ self._a_prev
        a_base, self.tau = self.mb.swimmer_step(q, v, accelerations, wrench, m_a, f_a, jacobians=jac)
        self._a_prev = np.concatenate([a_base, accelerations])
        self._power = self.tau * rates
        self._accumulate(self._power)
        self.work_on_fluid -= float(np.sum(wrench * self.states[:, 3:])) * dt  # states: the links at t_k
        self.q_base, self.v_base = rk4_base_step(self.mb, g, t, dt, self.q_base, self.v_base, wrench, m_a, f_a, a_base)
        self.t = t + dt
        self._timers["dynamics"] += time.perf_counter() - t0
        return True

    def _accumulate(self, power: np.ndarray) -> None:
        """Work of the step about to be done (P at its start times dt, rectangle rule), per cycle."""
        cycle = int(math.floor((self.t + 0.5 * self.dt) * self.gait.frequency))
        total = float(power.sum()) * self.dt
        acc = self._energy.setdefault(cycle, np.zeros(3))
        acc += (total, max(total, 0.0), min(total, 0.0))
        step = power * self.dt
        self._hinge_work += (step, np.maximum(step, 0.0), np.minimum(step, 0.0))
        self._total_work_parts += (max(total, 0.0), min(total, 0.0))

    @property
    def hinge_work(self) -> dict[str, np.ndarray | float]:
        """Work done by the hinges since the start (case units): per hinge the net work and the integrals of the
        positive and negative parts of tau_i dq_i/dt (net, positive, negative), and the positive and negative parts
        of P_tot = sum_i tau_i dq_i/dt integrated (positive_total, negative_total)."""
        net, pos, neg = self._hinge_work.copy()
        return {"net": net, "positive": pos, "negative": neg, "positive_total": float(self._total_work_parts[0]),
                "negative_total": float(self._total_work_parts[1])}

    # ---- the run ---------------------------------------------------------------------------------------------
    def centroid(self) -> np.ndarray:
        return (self.body.masses[:, None] * self.states[:, :2]).sum(0) / self.body.mass

    def run(self, cycles: int, until: Callable[[np.ndarray, np.ndarray], bool] | None = None) -> dict[str, Any]:
        """Simulate `cycles` periods; returns the raw metrics of every period from rest or a failure (kind, reason).

        `until(displacement, work)`, if given, is asked after every completed period n < cycles with the raw
        metrics of periods 1..n (as returned below); when it says True the run stops there, as a run of n cycles
        (the result's `cycles`)."""
        grid, period = self.grid, self.gait.period
        coarse_dt = grid.dt
        steps_per_check = max(1, int(round(period / coarse_dt / CHECKS_PER_CYCLE)))
        steps_per_sample = max(1, int(round(period / coarse_dt / SAMPLES_PER_CYCLE)))
        steps_per_frame = max(1, int(round(period / coarse_dt / self.frames_per_cycle))) if self.frames_per_cycle else 0
        n_steps = int(math.ceil(cycles * period / coarse_dt - 1e-9)) + 1  # the body lags the fluid by one finest step
        boundaries = {}  # cycle index -> (centroid, head angle) at t = k T (interpolated)
        prev_t, prev_c = 0.0, np.append(self.centroid(), self.q_base[2])
        boundaries[0] = prev_c

        def periods(n: int) -> tuple[np.ndarray, np.ndarray]:  # per period 1..n: (x, y, heading) change, work
            return (np.array([boundaries[k + 1] - boundaries[k] for k in range(n)]),
                    np.array([self._energy.get(k, np.zeros(3)) for k in range(n)]))  # net, positive, negative

        wall0 = time.perf_counter()
        for step in range(1, n_steps + 1):
            t0 = time.perf_counter()
            grid.step(1, before_finest=self.before_finest)
            self._timers["lbm"] += time.perf_counter() - t0
            if self._failure is not None:
                break
            c = np.append(self.centroid(), self.q_base[2])
            k = int(math.floor(self.t / period + 1e-12))
            stop = False
            if k not in boundaries and k >= 1:
                w = (k * period - prev_t) / (self.t - prev_t)
                boundaries[k] = prev_c + w * (c - prev_c)
                if until is not None and k < cycles:  # every step of periods < k is done (work per period)
                    change, energy = periods(k)
                    stop = bool(until(change[:, :2], energy))
            prev_t, prev_c = self.t, c
            grid.track(c[:2])
            if step % steps_per_sample == 0:
                self._sample(c[:2])
            if steps_per_frame and step % steps_per_frame == 0 and self.on_frame is not None:
                self.on_frame(self.frame())
            if step % steps_per_check == 0 or step == n_steps or stop:
                failure = self._check()
                if failure is not None:
                    self._failure = failure
                    break
            if stop:
                cycles = k
                break
        wall = time.perf_counter() - wall0
        timers = dict(self._timers, total=wall)
        timers["lbm"] -= timers["ibm"] + timers["dynamics"]  # the grid step's time includes the hook
        if self._failure is not None:
            return {"failure": self._failure, "timers": timers, "t": self.t, "mach_max": self.mach_max}
        change, energy = periods(cycles)
        return {"displacement": change[:, :2], "rotation": change[-1, 2], "work": energy, "cycles": cycles,
                "timers": timers, "t": self.t, "series": self.series, "mach_max": self.mach_max}

    def _sample(self, centroid: np.ndarray) -> None:
        s = self.series
        s.t.append(self.t)
        s.centroid.append(centroid.tolist())
        s.joint_power.append(self._power.tolist())

    def _check(self) -> tuple[str, str] | None:
        status = self.grid.status()
        self.mach_max = max(self.mach_max, status.mach_max)
        if not status.ok:
            return "diverged", status.reason
        box = self.grid.level_box(self.grid.n_levels - 1)
        margin = 4 * self.grid.config.finest_dx
        pts = self.states[:, :2]
        reach = self.body.a + margin  # each link lies within its semi-major axis of its centre
        if (pts[:, 0] - reach < box.x0).any() or (pts[:, 0] + reach > box.x1).any() or \
                (pts[:, 1] - reach < box.y0).any() or (pts[:, 1] + reach > box.y1).any():
            return "diverged", (f"the body left the finest level at t = {self.t:.4g} (centroid "
                                f"{self.centroid().round(3).tolist()}, level {box.as_dict()})")
        return None

    def frame(self, shape: tuple[int, int] | None = None) -> dict:
        """Fields on the finest level's box (at its own resolution unless `shape` says otherwise) and the body
        itself, for recordings (case units)."""
        box = self.grid.level_box(self.grid.n_levels - 1)
        if shape is None:
            dx = self.grid.config.finest_dx
            shape = (max(1, round(box.width / dx)), max(1, round(box.height / dx)))
        outlines = self.body.outline(self.states[:, :3], 48)
        return {"t": self.t, "box": box.as_dict(), "vorticity": self.grid.resample("vorticity", box, shape),
                "pressure": self.grid.resample("pressure", box, shape), "outlines": outlines,
                "midline": self.states[:, :2], "centroid": self.centroid(), "joint_power": self._power.copy()}


class LBMEnvironment:
    """The high-fidelity environment: a batch of (body, gait) in, a batch of metric records out (sequentially in
    this process; parallelism comes from the evaluation backends). `fidelity` is the grid preset's name."""

    def __init__(self, case: CaseConfig, objective: ObjectiveConfig, grid: str | dict = "coarse",
                 cycles: int | None = None, threads: int | None = None, ibm_iterations: int | None = None,
                 until_periodic: PeriodicStop | float | dict | None = None, heading: float | None = None):
        """`heading`: the direction (rad) of the swimmer's tail-to-head axis at the start; default `wake_heading`,
        towards the short side of the grid's finest level."""
        from swimopt.solver.lbm.gridconfig import GridConfig, load_grid_config
        from swimopt.solver.lbm.runtime import init_taichi

        self.case, self.objective = case, objective
        self.grid_config = load_grid_config(grid) if isinstance(grid, str) else GridConfig.from_dict(grid)
        if abs(self.grid_config.nu - case.nu) > 1e-12 * case.nu or abs(self.grid_config.u_ref - case.u_ref) > 1e-12:
            raise ConfigError("grid.nu", self.grid_config.nu, f"must match the case's nu = {case.nu:g} and "
                              f"U_ref = {case.u_ref:g}")
        self.fidelity = self.grid_config.name
        self.cycles = cycles or case.cycles
        self.until_periodic = PeriodicStop.parse(until_periodic)  # None: always `cycles` periods
        self.ibm_iterations = ibm_iterations
        self.heading = None if heading is None else check_number("heading", heading, lo=-math.pi, hi=math.pi)
        init_taichi(threads)
        self._grid = None  # built by the first evaluation, `reset` for every next one

    def _fresh_grid(self):
        from swimopt.solver.lbm.grid import NestedGrid

        if self._grid is None:
            self._grid = NestedGrid(self.grid_config)
        else:
            self._grid.reset()
        return self._grid

    def evaluate(self, batch: Sequence[tuple[BodyConfig, GaitConfig]]) -> list[dict]:
        return [self.evaluate_one(body, gait) for body, gait in batch]

    def evaluate_one(self, body: BodyConfig, gait: GaitConfig, on_frame=None, frames_per_cycle: int = 0) -> dict:
        start = time.perf_counter()
        stop = self.until_periodic
        extra = {"cycles": self.cycles, "grid": self.fidelity, "max_cycles": self.cycles,
                 "until_periodic": None if stop is None else stop.to_dict()}
        try:
            heading = wake_heading(body, gait, self.grid_config) if self.heading is None else self.heading
            extra["heading"] = heading
            grid = self._fresh_grid()
            run = SwimmerRun(body, gait, grid, ibm_iterations=self.ibm_iterations, on_frame=on_frame,
                             frames_per_cycle=frames_per_cycle,
                             initial_base=initial_pose(body, gait, grid.window_anchor, heading))
            result = run.run(self.cycles, None if stop is None else self._periodic(body, gait, stop))
        except ConfigError as err:
            return failed_record(self.fidelity, "invalid", str(err), wall_s=time.perf_counter() - start, **extra)
        wall = time.perf_counter() - start
        extra["timers"], extra["mach_max"] = result["timers"], result["mach_max"]
        if "failure" in result:
            kind, reason = result["failure"]
            return failed_record(self.fidelity, kind, reason, wall_s=wall, **extra)
        return self._record(body, gait, result, wall, extra)

    def _periodic(self, body, gait, stop: PeriodicStop) -> Callable[[np.ndarray, np.ndarray], bool]:
        """`SwimmerRun.run`'s `until`: whether the objective over the periods so far meets `stop`."""
        return lambda displacement, work: stop.reached(
            self._per_cycle(body, gait, displacement, work)[self.objective.metric].tolist())

    def _per_cycle(self, body, gait, displacement: np.ndarray, work: np.ndarray) -> dict[str, np.ndarray]:
        """Speed, net work, efficiency and speed score of every period from rest, case units (module doc)."""
        case = self.case
        speed = np.hypot(*displacement.T) / gait.period / case.u_ref
        net = work[:, 0] / case.energy_unit
        mass = body.mass / case.reference_length**2
        return {"speed": speed, "net_work": net, "efficiency": efficiency(mass, speed, net),
                "speed_score": speed_score(speed, net, self.objective)}

    def _record(self, body, gait, result: dict, wall: float, extra: dict) -> dict:
        case = self.case
        period = gait.period
        per_cycle = self._per_cycle(body, gait, result["displacement"], result["work"])
        speed, net = per_cycle["speed"], per_cycle["net_work"]
        _, pos, neg = (result["work"] / case.energy_unit).T
        extra["cycles"] = cycles = result["cycles"]
        extra["last_change"] = last_period_change(per_cycle[self.objective.metric].tolist())
        s = result["series"]
        last = [i for i, t in enumerate(s.t) if t >= (cycles - 1) * period]  # the last cycle's samples
        return ok_record(self.fidelity, speed=speed[-1], work=net[-1], positive_work=pos[-1], negative_work=neg[-1],
                         net_work=net[-1], efficiency=per_cycle["efficiency"][-1],
                         speed_score=per_cycle["speed_score"][-1], rotation=float(result["rotation"]),
                         displacement=result["displacement"][-1] / case.reference_length, wall_s=wall,
                         per_cycle=per_cycle,
                         times=[s.t[i] for i in last], centroid_path=[s.centroid[i] for i in last],
                         joint_power=[s.joint_power[i] for i in last], **extra)
