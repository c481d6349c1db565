"""`Launcher`: the solver's hot kernels launched past Taichi's per-call argument inspection give the ordinary
call's results bit for bit, pick the compiled variant of their template arguments, and leave what they do not
cover (a wrong array) to Taichi's own call and its error."""
import numpy as np
import pytest
import taichi as ti

from swimopt.optim.gaitfile import GaitFile
from swimopt.assets import EXAMPLES_DIR
from swimopt.solver.fsi import SwimmerRun
from swimopt.solver.lbm import launch
from swimopt.solver.lbm.grid import NestedGrid
from swimopt.solver.lbm.launch import Launcher


@ti.data_oriented
class Accumulator:
    def __init__(self):
        self.x = ti.field(ti.f32, shape=4)

    @ti.kernel
    def add(self, i: ti.i32, w: ti.f32, scaled: ti.template(), s: ti.types.ndarray(dtype=ti.f32, ndim=2)):
        ti.loop_config(serialize=True)
        for _ in range(1):
            if ti.static(scaled):
                self.x[i] += w * s[0, 1]
            else:
                self.x[i] -= w


def test_the_fast_path_takes_each_argument_and_the_variant_of_its_template_value():
    acc = Accumulator()
    add = Launcher(acc, "add")
    s = np.array([[0.0, 3.0]], dtype=np.float32)
    for _ in range(3):  # the first call of each variant is the ordinary one, the next two the fast path
        add(1, 2.0, True, s)
        add(2, 0.5, False, s)
    s[0, 1] = 10.0  # the array is read at each launch, not copied at the first
    add(3, 1.0, True, s)
    assert acc.x.to_numpy().tolist() == [0.0, 18.0, -1.5, 10.0]
    assert len(add._cache) == 2


def test_an_array_the_kernel_does_not_take_gets_taichis_own_error():
    acc = Accumulator()
    add = Launcher(acc, "add")
    add(0, 1.0, True, np.ones((1, 2), dtype=np.float32))
    with pytest.raises(Exception) as fast:
        add(0, 1.0, True, np.ones((1, 2), dtype=np.float64))
    with pytest.raises(Exception) as ordinary:
        acc.add(0, 1.0, True, np.ones((1, 2), dtype=np.float64))
    assert type(fast.value) is type(ordinary.value) and str(fast.value) == str(ordinary.value)


def _coupled_run(steps):
    gait_file = GaitFile.read(EXAMPLES_DIR / "ref3_sample.json")
    grid = NestedGrid("coarse")
    run = SwimmerRun(gait_file.body, gait_file.gait, grid)
    for _ in range(steps):
        grid.step(1, before_finest=run.before_finest)
        grid.track(run.centroid())
    fast_paths = len(grid.fluids[-1]._launch_step._cache) + len(run.ibm._launch_move_pass._cache)
    return (run.states.copy(), run.tau.copy(), grid.fluids[-1].populations()), fast_paths


def test_a_coupled_run_is_bit_for_bit_that_of_taichis_ordinary_calls(monkeypatch):
    """Every hot kernel of the nested grid and the immersed boundary (fluid steps, ring fills, restrictions,
    forcing passes, enclosed-fluid integrals, far field) through `Launcher`, against the same run with every
    launcher on Taichi's ordinary call."""
    fast, fast_paths = _coupled_run(12)
    monkeypatch.setattr(launch, "_supported", lambda: False)
    ordinary, no_fast_paths = _coupled_run(12)
    assert fast_paths == 2 and no_fast_paths == 0  # the finest step and the forcing pass, one variant each
    for a, b in zip(fast, ordinary):
        assert np.array_equal(a, b)
    assert np.abs(fast[1]).max() > 0  # the hinges are loaded: the run coupled fluid and body
