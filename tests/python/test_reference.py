"""A moving reference from Python: Controller.set_reference with the scenario's preview gives
nmpc.run's closed loop step for step; shapes are checked; the summary carries the reference."""
import numpy as np
import pytest

import nmpc
from conftest import EXAMPLES, PAIRS


def python_loop(sc, method, solver):
    ctrl, plant = nmpc.Controller(sc, method=method, solver=solver), nmpc.Plant(sc)
    x = sc.x0
    X, U = [], []
    for k in range(sc.steps):
        ctrl.set_reference(*ctrl.reference_preview(k * sc.Ts))
        u = ctrl.step(x)
        X.append(x)
        U.append(u)
        x = plant.step(x, u)
    return np.array(X), np.array(U)


@pytest.mark.parametrize("method,solver", PAIRS)
def test_set_reference_loop_equals_run(method, solver):
    sc = nmpc.load_scenario(EXAMPLES / "cstr_setpoint_change.toml")
    sc.steps = 40  # the change at t = 5 is step 20
    res = nmpc.run(sc, method=method, solver=solver)
    X, U = python_loop(sc, method, solver)
    np.testing.assert_allclose(X, res.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(U, res.u, rtol=1e-12, atol=1e-12)
    ref = res.summary["reference"]
    assert ref["kind"] == "changes"
    assert ref["xs"][20][2] == 0.7 and ref["xs"][19][2] == 0.659


def test_reference_preview_and_shapes():
    sc = nmpc.load_scenario(EXAMPLES / "cstr_setpoint_change.toml")
    ctrl = nmpc.Controller(sc, method="sl")
    xs, us = ctrl.reference_preview(4.0)  # stages at 4.0, 4.25, ...: the change at 5.0 is stage 4
    assert xs.shape == (sc.N + 1, 3) and us.shape == (sc.N, 2)
    assert xs[3, 2] == 0.659 and xs[4, 2] == 0.7 and us[4, 0] == 302.0
    # One vector: the same reference at every stage.
    ctrl.set_reference([0.8778, 324.5, 0.659], [300.0, 0.1])
    u = ctrl.step(sc.x0)
    assert ctrl.status == "ok" and u.shape == (2,)
    with pytest.raises(ValueError, match="xs: expected shape"):
        ctrl.set_reference(np.zeros((sc.N, 3)), us)
    with pytest.raises(ValueError, match="us: expected shape"):
        ctrl.set_reference(xs, np.zeros((sc.N + 1, 2)))
    with pytest.raises(ValueError, match="must be finite"):
        ctrl.set_reference(np.full(3, np.inf), us)
    with pytest.raises(TypeError):
        ctrl.set_reference("xs", us)


def test_constant_scenario_preview_is_its_reference():
    sc = nmpc.load_scenario(EXAMPLES / "vdp.toml")
    ctrl = nmpc.Controller(sc)
    xs, us = ctrl.reference_preview(3.0)
    assert (xs == 0).all() and (us == 0).all()
