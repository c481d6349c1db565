"""The test run spreads over the machine's cores (pytest-xdist, `-n logical --dist loadfile` in pyproject.toml):
one worker process per core, each test file run whole by one worker, so that its module fixtures are built once.
The workers share the cores as the local evaluation pool's workers do: each worker's Taichi and torch take
cores // workers threads, unless the environment already says how many."""
import os

_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if _WORKERS > 1:
    _SHARE = str(max(1, (os.cpu_count() or 1) // _WORKERS))
    os.environ.setdefault("TI_CPU_MAX_NUM_THREADS", _SHARE)
    os.environ.setdefault("OMP_NUM_THREADS", _SHARE)
