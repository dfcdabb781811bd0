"""The README's in-process example, run as a user would paste it: it converges, the paw is where it
was sent, the joints are inside their limits, and it prints the status and the joints it says."""

from __future__ import annotations

import numpy as np

from helpers import readme_block_after
from wbik.core.kinematics import frame_position

MARKER = "is a library of its own, used as one uses mink or pink:"


def test_the_readme_library_example_runs_and_solves(capsys):
    code = readme_block_after(MARKER)
    assert "solver.solve(" in code and "PostureTask" in code and "load_robot" in code
    assert len([line for line in code.splitlines() if line.strip()]) <= 12  # as short as mink's
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    robot, result, feet = scope["robot"], scope["result"], scope["feet"]
    assert result.status.name == "CONVERGED"
    for task in feet:
        assert np.linalg.norm(frame_position(robot, result.q, task.frame) - task.target) <= 1e-6
    lifted = frame_position(robot, result.q, feet[0].frame) - frame_position(robot, robot.q_stand, feet[0].frame)
    assert np.abs(lifted - [0.05, 0.0, 0.08]).max() <= 1e-6
    joints = result.q[robot.idx_q]
    assert np.all(joints >= robot.q_min) and np.all(joints <= robot.q_max)
    out = capsys.readouterr().out
    assert out.startswith("CONVERGED [") and str(joints.round(3)[0]) in out
