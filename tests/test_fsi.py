"""The coupled swimmer (LBM + IBM + Pinocchio) on a small two-level grid: short runs that check the coupling's
physics — rest stays rest, a neutrally buoyant body is carried by a uniform stream, the momentum of fluid and body
together is conserved while they exchange it, and the run is stable."""
import math

import numpy as np
import pytest

from swimopt.solver.body import BodyConfig
from swimopt.solver.gait import GaitConfig

ti = pytest.importorskip("taichi")


@pytest.fixture(scope="module", autouse=True)
def runtime():
    from swimopt.solver.lbm.runtime import init_taichi

    init_taichi()


REARWARD_WAVE = (0.8, 0.6), (0.0, -math.pi / 2)  # a wave running from head to tail: the swimmer goes head first


@pytest.fixture(scope="module")
def one_period_on_coarse(runtime):
    """The record of one period from rest on the `coarse` preset of the default body with the rearward wave (several
    tests read it; the run is deterministic, so one run serves them all)."""
    from swimopt.solver.case import CaseConfig
    from swimopt.solver.fsi import LBMEnvironment
    from swimopt.solver.metrics import ObjectiveConfig

    env = LBMEnvironment(CaseConfig(), ObjectiveConfig(), grid="coarse", cycles=1)
    return env.evaluate([(BodyConfig(), GaitConfig(*REARWARD_WAVE))])[0]


TWO_LEVELS = ({"x": [-6, 6], "y": [-6, 10]}, {"x": [-2.5, 2.5], "y": [-2, 3]})
ONE_LEVEL = ({"x": [-4, 4], "y": [-6, 6]},)  # sound from the tail reaches the far field after ~300 steps


def small_grid(far_velocity=(0.0, 0.0), mach=0.04, levels=TWO_LEVELS):
    from swimopt.solver.lbm.grid import NestedGrid
    from swimopt.solver.lbm.gridconfig import GridConfig

    cfg = GridConfig(levels=levels, finest_dx=0.025, mach=mach, window_threshold=0.25, window_anchor=(0.0, 0.0),
                     name="test")
    grid = NestedGrid(cfg, far_velocity=far_velocity)
    grid.init_equilibrium(1.0, far_velocity)
    return grid


def fluid_momentum(grid):
    """Total momentum of the fluid, each region counted on the finest level covering it (case units)."""
    total = np.zeros(2)
    for k in range(grid.n_levels):
        f = grid.level_fields(k)
        weight = np.ones_like(f["rho"])
        if k + 1 < grid.n_levels:
            inner = grid.level_box(k + 1)
            X, Y = np.meshgrid(f["x"], f["y"], indexing="ij")
            weight[(X > inner.x0) & (X < inner.x1) & (Y > inner.y0) & (Y < inner.y1)] = 0.0
        cell = f["dx"] ** 2
        total += [np.sum(weight * f["rho"] * f["ux"]) * cell, np.sum(weight * f["rho"] * f["uy"]) * cell]
    return total


def body_momentum(run):
    _, vels = run.mb.link_states(np.concatenate([run.q_base, run.gait.angles(run.t)]),
                                 np.concatenate([run.v_base, run.gait.rates(run.t)]))
    return (run.body.masses[:, None] * vels[:, :2]).sum(0)


def stabilisation_momentum(run):
    """Linear momentum M_A a of the added-mass stabilisation at the last acceleration (its lag is part of the
    scheme's bookkeeping: (M + M_A) a_{k+1} - M_A a_k = W sums to Delta(M v) = sum W dt - Delta(M_A a) dt)."""
    q = np.concatenate([run.q_base, run.gait.angles(run.t)])
    poses, acc = run.mb.link_states(q, run._a_prev)  # J a: link-centre accelerations (without dJ/dt dq)
    out = np.zeros(2)
    for (x, y, th), a_lin, (m1, m2, _) in zip(poses, acc[:, :2], run._stabilising_mass):
        rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        out += rot @ np.diag([m1, m2]) @ rot.T @ a_lin
    return out


def test_a_body_at_rest_in_fluid_at_rest_stays_at_rest():
    from swimopt.solver.fsi import SwimmerRun

    grid = small_grid()
    run = SwimmerRun(BodyConfig(), GaitConfig((0.0, 0.0), (0.0, 0.0)), grid)
    q0 = run.q_base.copy()
    grid.step(60, before_finest=run.before_finest)
    assert np.abs(run.v_base).max() < 1e-6
    assert np.abs(run.q_base - q0).max() < 1e-6
    assert grid.status().ok and grid.status().u_max < 1e-5


def test_a_neutrally_buoyant_body_is_carried_by_a_uniform_stream():
    from swimopt.solver.fsi import SwimmerRun

    u = 0.01
    grid = small_grid(far_velocity=(0.0, u))
    run = SwimmerRun(BodyConfig(), GaitConfig((0.0, 0.0), (0.0, 0.0)), grid)
    speeds = []
    for _ in range(6):
        grid.step(25, before_finest=run.before_finest)
        assert grid.status().ok
        speeds.append(run.v_base[1])
    # released from rest, viscous drag brings it up to the stream's speed, without overshoot or oscillation
    assert all(b > a for a, b in zip(speeds, speeds[1:])), speeds
    assert 0.4 * u < speeds[-1] < 1.02 * u, speeds
    assert abs(run.v_base[0]) < 1e-3 * u and abs(run.v_base[2]) < 1e-3


@pytest.mark.parametrize("density", [1.0, 3.0, 10.0])
def test_swimming_start_is_stable_and_keeps_the_total_momentum_zero(density):
    """Started from rest (fluid at rest, zero total momentum) a rearward-travelling wave makes the fluid and the
    body exchange momentum over a few hundred steps; the total (the links' plus the fluid's outside them: the IBM
    fluid inside a link is not physical) stays zero at every density of the links. One level, closed for these
    steps (sound from the tail reaches the far field after ~300), so that this checks the coupling's bookkeeping
    alone (level interfaces are tests/lbm's business)."""
    from swimopt.solver.fsi import SwimmerRun

    grid = small_grid(levels=ONE_LEVEL)
    run = SwimmerRun(BodyConfig(density=density), GaitConfig(*REARWARD_WAVE), grid)
    start = np.zeros(2)  # the hinges move at t = 0 (dq/dt != 0): the base's start cancels their momentum
    lag0 = stabilisation_momentum(run) * run.dt
    peak = 0.0
    for _ in range(8):
        grid.step(30, before_finest=run.before_finest)
        grid.track(run.centroid())
        assert grid.status().ok, grid.status().reason
        pf, pb = fluid_momentum(grid), body_momentum(run)
        # the fluid has taken the last IBM impulse, the body takes it (and the enclosed momentum's change) at
        # the next step: count it as given
        p_in = run._enclosed[0].sum(0)  # enclosed momentum the body's last update used
        pending = run._ibm_force.force.sum(0) * run.dt
        peak = max(peak, np.abs(pf - p_in).max(), np.abs(pb).max())
        lag = stabilisation_momentum(run) * run.dt - lag0
        total = pf - p_in + pb + pending + lag
        assert np.abs(total - start).max() < 0.05 * peak + 1e-7, (pf, p_in, pb, pending, lag, start)
    assert np.isfinite(run.v_base).all() and np.abs(run.v_base).max() < 0.1
    assert peak > 1e-4  # momentum was exchanged


def test_rearward_travelling_wave_swims_head_first_on_the_coarse_grid(one_period_on_coarse):
    """One gait period from rest on the `coarse` preset: a wave running from head to tail (phi2 = -pi/2) drives the
    swimmer forward, head first, and so it starts heading -y (`wake_heading`: towards the short side of the paper's
    boxes); the metric record is complete and in the case's units."""
    record = one_period_on_coarse
    assert record["status"] == "ok", record["reason"]
    dx, dy = record["displacement"]
    assert record["heading"] == -math.pi / 2 and -dy > 0.02 and abs(dx) < -dy  # forward along the initial heading
    assert record["speed"] > 0.05 and record["work"] > 0 and record["positive_work"] >= record["work"]
    e_k = 0.5 * BodyConfig().mass * record["speed"] ** 2 / 0.5  # in the reported unit 1/2 rho U_ref^2 (2a)^2
    assert record["efficiency"] == pytest.approx(e_k / record["work"])
    assert len(record["joint_power"]) > 10 and len(record["centroid_path"]) == len(record["times"])
    # the fluid beside the body moves with its surface, faster than the centroid: U_t in lattice units (U_ref is
    # Ma c_s) bounds the highest lattice Mach number from below
    assert record["speed"] * 0.04 < record["mach_max"] <= 0.3


def test_a_swimmer_swims_as_fast_whichever_side_of_its_start_the_grid_leaves_room_for_its_wake():
    """A swimmer in a fluid at rest swims the same whichever way it heads. The paper's boxes leave more room on one
    side of the start (`coarse`: the finest level spans [-2, 6] in y around it); mirrored in y they leave it on the
    other. The environment starts the swimmer heading for the short side either way (`wake_heading`), so the two
    runs are one run turned by pi: the same metrics to rounding, the displacement reversed. Started heading +y on
    both (as before `wake_heading`), ref3's fastest design differs by 0.3 % after these two periods, and swims 4 %
    slower after thirty when its wake trails into the short side (docs/validation.md, "Swimming direction")."""
    from swimopt.optim.study import load_preset
    from swimopt.solver.fsi import LBMEnvironment
    from swimopt.solver.lbm.gridconfig import load_grid_config

    study = load_preset("ref3").with_objective("speed")
    body, gait = study.configs([0.953, 0.891, -0.996])  # head first, towards +y when started heading +y
    grid = load_grid_config("coarse").to_dict()
    mirrored = {**grid, "name": "coarse-mirrored", "window_anchor": [grid["window_anchor"][0], -grid["window_anchor"][1]],
                "levels": [{"x": b["x"], "y": [-b["y"][1], -b["y"][0]]} for b in grid["levels"]]}
    runs = [LBMEnvironment(study.case, study.objective, grid=g, cycles=2).evaluate_one(body, gait)
            for g in (grid, mirrored)]
    assert [r["status"] for r in runs] == ["ok", "ok"]
    assert [r["heading"] for r in runs] == [-math.pi / 2, math.pi / 2]  # towards each grid's short side
    here, there = runs
    assert here["displacement"][1] < -0.5 and there["displacement"][1] > 0.5
    assert np.allclose(here["displacement"], -np.asarray(there["displacement"]), rtol=1e-4, atol=1e-5)
    for key in ("speed", "work", "positive_work", "efficiency"):
        assert here[key] == pytest.approx(there[key], rel=1e-4), key


def test_an_evaluation_gives_the_same_record_whatever_its_environment_evaluated_before():
    """The fluid environment builds its grid once and resets it for every next evaluation (the kernels are
    instantiated once per worker): a design evaluated again after another one, whose run moved the window, gets
    the record of its first evaluation on the new grid, bit for bit."""
    from swimopt.solver.case import CaseConfig
    from swimopt.solver.fsi import LBMEnvironment
    from swimopt.solver.lbm.gridconfig import GridConfig
    from swimopt.solver.metrics import ObjectiveConfig

    spec = GridConfig(levels=TWO_LEVELS, finest_dx=0.04, mach=0.04, window_threshold=0.02,  # shifts in a period
                      window_anchor=(0.0, 0.0), name="test").to_dict()
    env = LBMEnvironment(CaseConfig(), ObjectiveConfig(), grid=spec, cycles=1)
    body = BodyConfig()
    first = env.evaluate_one(body, GaitConfig(*REARWARD_WAVE))
    grid = env._grid
    assert grid.window.shifts > 0
    other = env.evaluate_one(body, GaitConfig((0.5, 0.9), (0.0, -2.5)))
    again = env.evaluate_one(body, GaitConfig(*REARWARD_WAVE))
    assert env._grid is grid

    def physics(record):
        return {k: v for k, v in record.items() if k not in ("wall_s", "timers")}

    assert first["status"] == other["status"] == "ok"
    assert physics(other) != physics(first)
    assert physics(again) == physics(first)


def test_a_run_faster_than_the_grids_mach_limit_is_a_failed_evaluation_that_says_so(one_period_on_coarse):
    """The guard rail on compressibility: the same one-period run as above on a `coarse` grid whose `mach_limit` lies
    below the highest lattice Mach number the run reaches stops as diverged, names the Mach number in its reason
    and records how fast the fluid got (`mach_max` above the limit); under the preset's limit it is a success."""
    from swimopt.solver.case import CaseConfig
    from swimopt.solver.fsi import LBMEnvironment
    from swimopt.solver.lbm.gridconfig import load_grid_config
    from swimopt.solver.metrics import ObjectiveConfig

    pair = (BodyConfig(), GaitConfig(*REARWARD_WAVE))
    ok = one_period_on_coarse
    assert ok["status"] == "ok", ok["reason"]
    limit = 0.8 * ok["mach_max"]
    spec = {**load_grid_config("coarse").to_dict(), "mach_limit": limit, "name": "coarse-strict"}
    failed = LBMEnvironment(CaseConfig(), ObjectiveConfig(), grid=spec, cycles=1).evaluate([pair])[0]
    assert failed["status"] == "diverged" and "lattice Mach number" in failed["reason"]
    assert limit < failed["mach_max"] <= ok["mach_max"]



def test_a_long_head_link_and_a_short_tail_stay_inside_the_finest_level():
    """var3's corner L1 = 1.8, L3 = 0.4 (L2 = 0.8): 3.2 long like ref3's swimmer, it starts well inside the finest
    level, whose edge is about 0.4 past its tail tip. The check that the body stays inside bounds each link by its own
    semi-major axis (the short tail link by 0.2, not by the head's 0.9): one period on `coarse` runs."""
    from swimopt.optim.study import load_preset
    from swimopt.solver.case import CaseConfig
    from swimopt.solver.fsi import LBMEnvironment
    from swimopt.solver.metrics import ObjectiveConfig

    study = load_preset("var3")
    design = [1.0, 1.0, -0.8, 1.8, 0.4]
    body, gait = study.configs(design)
    assert body.major_axes == pytest.approx((1.8, 0.8, 0.4)) and study.feasible_set().contains(design)
    record = LBMEnvironment(CaseConfig(), ObjectiveConfig(), grid="coarse", cycles=1).evaluate([(body, gait)])[0]
    assert record["status"] == "ok", record["reason"]

def test_per_cycle_metrics_give_every_shorter_run_and_an_early_stop_is_a_shorter_run(one_period_on_coarse):
    """A run of two periods from rest lists the metrics of both; its last period's are the record's, and its first
    period's are those of a one-period run (the run is deterministic, so an N-cycle evaluation also gives the
    objective of every shorter one). The two-period run is a run of up to 3 periods stopped by a rule that the
    second period meets (a change of the objective below 100 %): the record is that of a two-period run and says so
    (periods run, the limit, the rule, the last change)."""
    from swimopt.solver.case import CaseConfig
    from swimopt.solver.fsi import LBMEnvironment
    from swimopt.solver.metrics import ObjectiveConfig, last_period_change
    from swimopt.solver.periodic import PeriodicStop

    pair = (BodyConfig(), GaitConfig(*REARWARD_WAVE))
    one = one_period_on_coarse
    stop = PeriodicStop(1.0, periods=1, min_cycles=2)
    env = LBMEnvironment(CaseConfig(), ObjectiveConfig(), grid="coarse", cycles=3, until_periodic=stop)
    two = env.evaluate([pair])[0]
    assert two["status"] == "ok", two["reason"]
    assert (one["cycles"], one["max_cycles"], one["until_periodic"], one["last_change"]) == (1, 1, None, None)
    assert (two["cycles"], two["max_cycles"], two["until_periodic"]) == (2, 3, stop.to_dict())
    assert two["last_change"] == pytest.approx(last_period_change(two["per_cycle"]["efficiency"]), rel=1e-12)
    assert two["last_change"] < 1.0
    period = pair[1].period
    assert period <= min(two["times"]) and max(two["times"]) <= 2 * period + 1.0  # the last period's samples
    cycles = two["per_cycle"]
    assert all(len(cycles[k]) == 2 for k in ("speed", "net_work", "efficiency", "speed_score"))
    for key, name in (("speed", "speed"), ("net_work", "work"), ("efficiency", "efficiency"), ("speed_score", "speed_score")):
        assert cycles[key][1] == pytest.approx(two[name], rel=1e-12)
        assert cycles[key][0] == pytest.approx(one[name], rel=1e-6)
    assert cycles["speed"][1] > cycles["speed"][0]  # still accelerating from rest
    assert ObjectiveConfig("speed").per_cycle(two) == cycles["speed_score"]
    assert ObjectiveConfig().per_cycle(two) == cycles["efficiency"]


def test_window_shifts_do_not_disturb_the_carried_body():
    """The same neutrally buoyant body in a stream, with the window following it (shifting by whole coarse cells)
    and with the window held still: the body's motion agrees — the shift moves the fluid exactly, no kick."""
    from swimopt.solver.fsi import SwimmerRun
    from swimopt.solver.lbm.grid import NestedGrid
    from swimopt.solver.lbm.gridconfig import GridConfig

    u = 0.01
    traces = {}
    for threshold in (None, 0.02):
        cfg = GridConfig(levels=TWO_LEVELS, finest_dx=0.025, mach=0.04, window_threshold=threshold,
                         window_anchor=(0.0, 0.0), name="test")
        grid = NestedGrid(cfg, far_velocity=(0.0, u))
        grid.init_equilibrium(1.0, (0.0, u))
        run = SwimmerRun(BodyConfig(), GaitConfig((0.0, 0.0), (0.0, 0.0)), grid)
        shifts, trace = 0, []
        for _ in range(12):
            grid.step(10, before_finest=run.before_finest)
            shifts += grid.track(run.centroid()) != (0, 0)
            trace.append(run.v_base[1])
        traces[threshold] = (shifts, np.array(trace), run.q_base.copy())
    assert traces[None][0] == 0 and traces[0.02][0] >= 1
    np.testing.assert_allclose(traces[0.02][1], traces[None][1], rtol=0.02, atol=1e-5)
    np.testing.assert_allclose(traces[0.02][2], traces[None][2], atol=2e-3)


def test_a_window_shift_leaves_the_hydrodynamic_wrench_unchanged():
    """A window shift copies the fluid by whole cells: the swimming links feel the same wrench at every step as
    without it (the cells that enter at the far edge are all that differs). The fluid inside each link, whose
    change of momentum is part of the wrench, must be measured where the links are after the shift, not at their
    lattice position of before it (which put a one-step kick of about a third of the torque into the hinges)."""
    from swimopt.solver.fsi import SwimmerRun

    wrenches = {}
    for shift in (False, True):
        grid = small_grid()
        run = SwimmerRun(BodyConfig(), GaitConfig(*REARWARD_WAVE), grid)
        trace = []

        def hook(g, run=run, trace=trace):
            run.before_finest(g)
            trace.append(np.concatenate([run._wrench.ravel(), run.tau]))

        for step in range(30):
            grid.step(1, before_finest=hook)
            if shift and step in (10, 20):
                grid.shift(1, 0)
        assert grid.window.shifts == (2 if shift else 0)
        wrenches[shift] = np.array(trace)
    scale = np.abs(wrenches[False]).max(0)
    assert (np.abs(wrenches[True] - wrenches[False]) / scale).max() < 1e-3
