"""Every offered QP backend is exact to its tolerance: the unconstrained minimiser to 1e-8 relative,
a KKT residual ≤ 1e-9 on constrained problems, on random ill-conditioned problems of the shape IK
builds (P = JᵀW²J + λI with a tiny λ, a nearly dependent row, condition numbers up to 2e7, the
planar3 case's 1.2e7 among them: a solve of P in double precision loses up to cond(P)·1e-16, so
beyond ~1e8 no backend working on P can promise 1e-8). The reference minimiser is the
least-squares solution of [WJ; √λ I] x = [We; 0] by an SVD, whose condition number is the square
root of P's."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

from wbik.core import Configuration, available_backends, kkt_residual, load_robot, solve_ik
from wbik.core.backends import make_backend
from wbik.core.limits import JointPositionLimit
from wbik.core.qp import QP
from wbik.core.tasks import FramePositionTask

BACKENDS = ["daqp", "proxqp", "osqp"]
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def test_the_offered_backends_are_the_tested_ones():
    assert set(BACKENDS) <= set(available_backends())


def ik_like_qp(seed: int, n: int, m: int, damping: float, bound: float | None, rows: int) -> tuple[QP, np.ndarray]:
    """P = JᵀW²J + λI from a random J (m × n, with a few nearly dependent rows), c = −JᵀW²e;
    the box ±bound (None: free) and ``rows`` random rows G x ≤ h through a point near the origin."""
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(m, n))
    if m > 2:
        J[-1] = J[0] + 1e-7 * rng.normal(size=n)  # a near-singular direction
    w = 10.0 ** rng.uniform(-1, 1.5, m)
    e = rng.normal(scale=1e-2, size=m)
    WJ = J * w[:, None]
    P = WJ.T @ WJ + damping * np.eye(n)
    c = -WJ.T @ (w * e)
    exact = np.linalg.lstsq(np.vstack([WJ, np.sqrt(damping) * np.eye(n)]),
                            np.concatenate([w * e, np.zeros(n)]), rcond=None)[0]
    lb = np.full(n, -np.inf) if bound is None else np.full(n, -bound)
    ub = np.full(n, np.inf) if bound is None else np.full(n, bound)
    G = h = None
    if rows:
        G = rng.normal(size=(rows, n))
        h = rng.uniform(0.0, 1e-3, rows)
    return QP(P, c, None, None, lb, ub, G, h), exact


@pytest.mark.parametrize("backend", BACKENDS)
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 24), m=st.integers(3, 30), log_damping=st.floats(-7, -3))
def test_unconstrained_minimiser_to_1e_8(backend, seed, n, m, log_damping):
    qp, exact = ik_like_qp(seed, n, m, 10.0**log_damping, None, 0)
    assume(np.linalg.cond(qp.P) <= 2e7)
    x = make_backend(backend).solve(qp)
    assert np.linalg.norm(x - exact) <= 1e-8 * np.linalg.norm(exact) + 1e-15


@pytest.mark.parametrize("backend", BACKENDS)
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 24), m=st.integers(3, 30), log_damping=st.floats(-7, -3),
       bound=st.floats(1e-4, 1e-2), rows=st.integers(0, 6))
def test_constrained_kkt_residual_below_1e_9(backend, seed, n, m, log_damping, bound, rows):
    qp, _ = ik_like_qp(seed, n, m, 10.0**log_damping, bound, rows)
    assume(np.linalg.cond(qp.P) <= 2e7)
    x = make_backend(backend).solve(qp)
    assert kkt_residual(qp, x) <= 1e-9


@pytest.mark.parametrize("backend", BACKENDS)
def test_planar3_ill_conditioned_step(backend):
    """planar3 at q = (0.3, 1.0, −0.7), tip target offset (1e-3, −5e-4, 0), damping 1e-6, joint
    limits inactive: the step is the exact minimiser (JᵀJ + λI)⁻¹Jᵀe to 1e-8 relative (proxqp with
    an absolute eps of 1e-10 was 7 % off here)."""
    robot = load_robot("planar3")
    config = Configuration(robot, np.array([0.3, 1.0, -0.7]))
    task = FramePositionTask("tip", config.position("tip") + [1e-3, -5e-4, 0.0])
    J, e = task.jacobian(config), task.error(config)
    exact = np.linalg.solve(J.T @ J + 1e-6 * np.eye(3), J.T @ e)
    dq = solve_ik(config, [task], [JointPositionLimit(robot)], damping=1e-6, backend=backend)
    assert np.linalg.norm(dq - exact) <= 1e-8 * np.linalg.norm(exact)


def test_backends_cap_their_iterations_truthfully():
    assert make_backend("proxqp").max_iterations == 200
    assert make_backend("daqp").max_iterations == 1000
    assert make_backend("osqp").max_iterations == 20000


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_backend_prints_nothing(backend, capfd):
    """A service's stdout is its own: no backend writes to it, neither when no constraint is active
    (osqp's polishing prints "Polishing not needed" there, whatever ``verbose``: it is off) nor when
    one is."""
    for bound in (None, 1e-3):
        qp, _ = ik_like_qp(7, 18, 24, 1e-6, bound, 0)
        solver = make_backend(backend)
        for _ in range(3):
            solver.solve(qp)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
