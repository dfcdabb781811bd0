"""Every method and solve option is selectable per request, over a real in-process Zenoh router."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbik.core import Configuration, available_backends, load_robot
from wbik.core.methods import METHODS
from wbik.server.codec import MAX_TIME_BUDGET_S, request_to_problem
from wbik.server.errors import RequestError
from wbik.v1 import solve_pb2

from wbik_client import WbikError
from wbik_client.client import make_request

GO1 = load_robot("go1")
STAND = Configuration(GO1, GO1.q_stand)
OFFSET = np.array([0.02, -0.01, 0.03])


def near_stance():
    feet = {f: STAND.position(f) + OFFSET for f in GO1.feet}
    base = (GO1.q_stand[:3] - np.array([0.0, 0.0, 0.02]), [0.0, 0.0, 0.0, 1.0])
    return feet, base


def fk_feet(joints, base_pose):
    q = GO1.make_q([base_pose.position.x, base_pose.position.y, base_pose.position.z],
                   [base_pose.orientation.x, base_pose.orientation.y,
                    base_pose.orientation.z, base_pose.orientation.w], joints)
    data = GO1.model.createData()
    pin.framesForwardKinematics(GO1.model, data, q)
    return {f: data.oMf[GO1.frame_id(f)].translation.copy() for f in GO1.feet}


def test_every_method_answers(client):
    """One request per method: every one replies; the second-order ones converge; the gradient
    method (jacobian_transpose) is slower but still improving; the joints reach what they claim."""
    feet, base = near_stance()
    start = max(np.linalg.norm(STAND.position(f) - p) for f, p in feet.items())
    for method in METHODS:
        max_it = 30 if method == "jacobian_transpose" else 100
        reply = client.solve(feet, base, method=method, tolerance=1e-6, max_iterations=max_it)
        assert isinstance(reply, solve_pb2.SolveReply), method
        assert reply.iterations >= 1
        got = fk_feet(list(reply.joint_positions), reply.base)
        err = max(np.linalg.norm(got[f] - p) for f, p in feet.items())
        foot_res = max(r.residual for r in reply.residuals if r.name in feet)
        assert foot_res == pytest.approx(err, abs=1e-9), method
        if method == "jacobian_transpose":
            assert reply.status in (solve_pb2.SOLVE_STATUS_MAX_ITERATIONS, solve_pb2.SOLVE_STATUS_CONVERGED)
            assert err < 0.5 * start
        else:
            assert reply.status == solve_pb2.SOLVE_STATUS_CONVERGED, f"{method}: {reply.message}"
            assert err <= 1e-6


def test_every_backend_answers_the_same(client):
    feet, base = near_stance()
    joints = {}
    for backend in available_backends():
        reply = client.solve(feet, base, backend=backend)
        assert reply.status == solve_pb2.SOLVE_STATUS_CONVERGED, f"{backend}: {reply.message}"
        joints[backend] = np.array(reply.joint_positions)
    ref = joints["proxqp"]
    for backend, j in joints.items():
        assert np.abs(j - ref).max() < 1e-4, backend


def test_unknown_method_and_backend(client):
    feet, base = near_stance()
    with pytest.raises(WbikError) as e:
        client.solve(feet, base, method="levenberg")
    assert e.value.code == "ERROR_CODE_UNKNOWN_METHOD" and e.value.error.field == "options.method"
    assert "jacobian_transpose" in e.value.error.message  # the reply lists what is available
    with pytest.raises(WbikError) as e:
        client.solve(feet, base, backend="cplex-9000")
    assert e.value.code == "ERROR_CODE_UNKNOWN_METHOD" and e.value.error.field == "options.backend"
    # and the service goes on
    assert client.solve(feet, base).status == solve_pb2.SOLVE_STATUS_CONVERGED


def test_multistart_over_the_wire(client):
    """A target the local solve misses: restarts reach it, the reply counts them, and the same
    request (same random_seed) gives the same joints."""
    rng = np.random.default_rng(7)
    base = (GO1.q_stand[:3], GO1.q_stand[3:7])
    for _ in range(200):
        c = Configuration(GO1, GO1.random_q(rng))
        feet = {f: c.position(f) for f in GO1.feet}
        local = client.solve(feet, base, tolerance=1e-5)
        if local.status != solve_pb2.SOLVE_STATUS_CONVERGED:
            break
    else:
        pytest.fail("no target the local solve misses in 200 draws")
    assert local.restarts == 0
    a = client.solve(feet, base, tolerance=1e-5, restarts=50, time_budget_s=-1.0, random_seed=3, backend="daqp")
    b = client.solve(feet, base, tolerance=1e-5, restarts=50, time_budget_s=-1.0, random_seed=3, backend="daqp")
    assert a.status == solve_pb2.SOLVE_STATUS_CONVERGED, a.message
    assert a.restarts >= 1 and a.restarts == b.restarts
    assert list(a.joint_positions) == list(b.joint_positions)  # daqp: bit for bit
    got = fk_feet(list(a.joint_positions), a.base)
    assert max(np.linalg.norm(got[f] - p) for f, p in feet.items()) <= 1e-5


def test_velocity_limits_over_the_wire(client):
    """dt bounds every step: one iteration moves no joint by more than v_max·dt."""
    feet, base = near_stance()
    dt = 0.002
    reply = client.solve(feet, base, dt=dt, max_iterations=1)
    moved = np.abs(np.array(reply.joint_positions) - GO1.joints_of(GO1.q_stand))
    assert np.all(moved <= GO1.v_max * dt + 1e-9)
    assert moved.max() > 0.5 * (GO1.v_max * dt).min()  # the limit is what held it back
    assert reply.status == solve_pb2.SOLVE_STATUS_MAX_ITERATIONS


def test_com_in_support_over_the_wire(client):
    """A base target far ahead with com_in_support: the CoM stays inside the feet's polygon."""
    feet = {f: STAND.position(f) for f in GO1.feet}
    base = (GO1.q_stand[:3] + np.array([0.25, 0.0, 0.0]), [0.0, 0.0, 0.0, 1.0])
    free = client.solve(feet, base)
    held = client.solve(feet, base, com_in_support=True, support_margin=0.03)
    for reply, inside in ((free, False), (held, True)):
        q = GO1.make_q([reply.base.position.x, reply.base.position.y, reply.base.position.z],
                       [reply.base.orientation.x, reply.base.orientation.y,
                        reply.base.orientation.z, reply.base.orientation.w],
                       list(reply.joint_positions))
        com = pin.centerOfMass(GO1.model, GO1.model.createData(), q)
        front = max(p[0] for p in feet.values())
        assert (com[0] <= front - 0.03 + 1e-6) == inside, (com, front)


def test_option_validation():
    """Bad option values are typed errors naming the field (decoded here without a router)."""
    feet, base = near_stance()
    cases = [
        ({"restarts": 10_001}, "ERROR_CODE_INVALID_ARGUMENT", "options.restarts"),
        ({"time_budget_s": float("nan")}, "ERROR_CODE_NON_FINITE", "options.time_budget_s"),
        ({"time_budget_s": 61.0}, "ERROR_CODE_INVALID_ARGUMENT", "options.time_budget_s"),
        ({"dt": -0.01}, "ERROR_CODE_INVALID_ARGUMENT", "options.dt"),
        ({"dls_lambda": float("inf")}, "ERROR_CODE_NON_FINITE", "options.dls_lambda"),
        ({"metric": [1.0] * 5}, "ERROR_CODE_INVALID_ARGUMENT", "options.metric"),
        ({"metric": [1.0] * 17 + [0.0]}, "ERROR_CODE_INVALID_ARGUMENT", "options.metric"),
        ({"metric": [1.0] * 17 + [float("nan")]}, "ERROR_CODE_NON_FINITE", "options.metric"),
        ({"support_margin": -1.0}, "ERROR_CODE_INVALID_ARGUMENT", "options.support_margin"),
        ({"method": "qp ", "backend": ""}, "ERROR_CODE_UNKNOWN_METHOD", "options.method"),
    ]
    for opts, code, field in cases:
        req = make_request(feet, base, robot="go1", request_id="v", **opts)
        with pytest.raises(RequestError) as e:
            request_to_problem(GO1, req)
        assert solve_pb2.ErrorCode.Name(e.value.code) == code, opts
        assert e.value.field == field, opts
    # two feet cannot make a support polygon
    two = dict(list(feet.items())[:2])
    with pytest.raises(RequestError) as e:
        request_to_problem(GO1, make_request(two, base, robot="go1", request_id="v", com_in_support=True))
    assert e.value.field == "options.com_in_support"


def test_options_map_onto_the_core():
    feet, base = near_stance()
    req = make_request(feet, base, robot="go1", request_id="m", method="weighted_pinv", restarts=7, time_budget_s=0.5,
                       random_seed=42, dt=0.01, dls_lambda=0.3, nullspace_gain=2.5,
                       metric=[2.0] * 18, com_in_support=True, support_margin=0.01)
    problem, _ = request_to_problem(GO1, req)
    o = problem.options
    assert (o.method, o.restarts, o.time_budget_s, o.random_seed, o.dt) == ("weighted_pinv", 7, 0.5, 42, 0.01)
    assert (o.dls_lambda, o.nullspace_gain, o.metric, o.com_in_support,
            o.support_margin) == (0.3, 2.5, (2.0,) * 18, True, 0.01)
    defaults, _ = request_to_problem(GO1, make_request(feet, base, robot="go1", request_id="d"))
    d = defaults.options
    assert (d.method, d.backend, d.restarts, d.time_budget_s, d.dt, d.metric,
            d.com_in_support) == ("qp", "daqp", 0, 0.1, 0.0, None, False)
    unlimited, _ = request_to_problem(GO1, make_request(feet, base, robot="go1", request_id="u", time_budget_s=-1.0))
    assert unlimited.options.time_budget_s == MAX_TIME_BUDGET_S  # "no limit" still ends at the service's cap
