import pytest
import taichi as ti


@pytest.fixture(scope="session", autouse=True)
def taichi_cpu():
    """One Taichi runtime for the LBM tests: CPU, one thread (the machine is shared), f32; the compiler's source
    excerpts formatted as `runtime.init_taichi` has them."""
    from swimopt.solver.lbm.runtime import fast_source_excerpts

    fast_source_excerpts()
    ti.init(arch=ti.cpu, cpu_max_num_threads=1, log_level=ti.WARN, default_fp=ti.f32)
    yield
