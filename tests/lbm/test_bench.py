import pytest

from swimopt.solver.lbm.bench import bench_periodic


def test_bench_periodic_small():
    r = bench_periodic(n=64, steps=20)
    assert set(r) >= {"mlups", "n", "steps", "threads", "seconds"}
    assert r["mlups"] > 0 and r["n"] == 64 and r["steps"] == 20 and r["threads"] == 1 and r["ok"]


def test_bandwidth_copy_moves_the_populations():
    """The copy kernel of the bandwidth bound really streams the state (not optimised away): copied there and back
    with zero force, over a state overwritten in between, the populations come back."""
    import numpy as np

    from swimopt.solver.lbm.bench import _StreamCopy, bench_bandwidth
    from swimopt.solver.lbm.fluid import Fluid

    fl = Fluid(16, 16, 0.6)
    fl.clear_force()
    rng = np.random.default_rng(0)
    f0 = 1.0 / 9 + 0.01 * rng.standard_normal((9, 16, 16))
    fl.set_populations(f0)
    copy = _StreamCopy(fl)
    copy.copy(fl.parity)  # current -> other
    fl.set_populations(np.full_like(f0, 1.0 / 9))
    copy.copy(1 - fl.parity)  # other -> current
    np.testing.assert_allclose(fl.populations(), f0, atol=1e-7)
    r = bench_bandwidth(n=64, steps=5)
    assert r["copy_mlups"] > 0 and r["bandwidth_gbs"] == pytest.approx(r["copy_mlups"] * 80 / 1e3)


def test_launch_costs_are_reported():
    from swimopt.solver.lbm.bench import bench_launch

    r = bench_launch(repeat=20)
    assert r["threads"] == 1 and all(r[k] > 0 for k in ("empty_us", "parallel_us", "serial_us", "args_us",
                                                          "args_launcher_us"))


def test_loop_spread_reports_cores_used_per_loop_length():
    from swimopt.solver.lbm.bench import bench_loop_spread

    r = bench_loop_spread(items=(16, 4096), total_work=2_000_000)
    assert set(r["cores_used"]) == {"16", "4096"} and all(0 < v < 1.5 for v in r["cores_used"].values())
