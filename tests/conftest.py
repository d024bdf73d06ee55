import os

os.environ.setdefault("MUJOCO_GL", "egl")

# The plan's wall-time estimate measures a few updates of a real trainer; tests that plan a sweep
# skip it (tests/replicate/test_plan_summary.py checks it with the measurement mocked).
os.environ.setdefault("REPLICATE_NO_ESTIMATE", "1")
