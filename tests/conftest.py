import os

os.environ.setdefault("MUJOCO_GL", "egl")

# Under pytest-xdist (`-n 2` in .ci/run) two test processes share CI's two cores: one intra-op
# thread each, set before torch is imported, so they do not oversubscribe the cores.
if os.environ.get("PYTEST_XDIST_WORKER"):
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

# The plan's wall-time estimate measures a few updates of a real trainer; tests that plan a sweep
# skip it (tests/replicate/test_plan_summary.py checks it with the measurement mocked).
os.environ.setdefault("REPLICATE_NO_ESTIMATE", "1")
