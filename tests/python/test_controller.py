"""Controller.step in a Python loop: with the scenario's plant it is nmpc.run's closed loop, step
for step; prediction, reset and the fallback status."""
import numpy as np
import pytest

import nmpc
from conftest import EXAMPLES, PAIRS


def python_loop(sc, method, solver, steps=None):
    """The closed loop of simulate_closed_loop, written in Python around Controller and Plant."""
    ctrl, plant = nmpc.Controller(sc, method=method, solver=solver), nmpc.Plant(sc)
    x = sc.x0
    X, U, status, iters = [], [], [], []
    for _ in range(steps or sc.steps):
        u = ctrl.step(x)
        X.append(x)
        U.append(u)
        status.append(ctrl.status)
        iters.append(ctrl.iterations)
        assert ctrl.solve_time_s > 0
        x = plant.step(x, u)
    return np.array(X), np.array(U), status, iters, x


@pytest.mark.parametrize("scenario", ["vdp", "cstr"])
@pytest.mark.parametrize("method,solver", PAIRS)
def test_controller_loop_equals_run(scenario, method, solver):
    sc = nmpc.load_scenario(EXAMPLES / f"{scenario}.toml")
    sc.steps = min(sc.steps, 30)
    res = nmpc.run(sc, method=method, solver=solver)
    X, U, status, iters, x_final = python_loop(sc, method, solver)
    np.testing.assert_allclose(X, res.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(U, res.u, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(x_final, res.final_state, rtol=1e-12, atol=1e-12)
    assert status == res.status
    assert iters == res.iterations.tolist()
    # Every controller gives its plan (after an ok step).
    ctrl = nmpc.Controller(sc, method=method, solver=solver)
    u = ctrl.step(sc.x0)
    assert ctrl.status == "ok"
    X, Uplan = ctrl.predicted_states(), ctrl.predicted_controls()
    assert X.shape == (sc.N + 1, sc.nx) and Uplan.shape == (sc.N, sc.nu)
    np.testing.assert_allclose(X[0], sc.x0, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(Uplan[0], u, rtol=1e-9, atol=1e-9)


def rk4(f, x, u, h):
    k1 = f(x, u)
    k2 = f(x + 0.5 * h * k1, u)
    k3 = f(x + 0.5 * h * k2, u)
    k4 = f(x + h * k3, u)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_python_rk4_plant(vdp_path):
    # A plant written in Python (fixed-step RK4, 20 sub-steps per sample) around the controller:
    # it tracks the CVODES loop of nmpc.run to the RK4 error, reaching the origin the same way.
    sc = nmpc.load_scenario(vdp_path)
    ctrl = nmpc.Controller(sc, method="ms", solver="sqp")
    res = nmpc.run(sc, method="ms", solver="sqp")
    x = sc.x0
    for k in range(sc.steps):
        np.testing.assert_allclose(x, res.x[k], atol=1e-6)
        u = ctrl.step(x)
        assert ctrl.status == "ok"
        assert sc.u_min[0] - 1e-9 <= u[0] <= sc.u_max[0] + 1e-9
        for _ in range(20):
            x = rk4(sc.f, x, u, sc.Ts / 20)
    assert np.linalg.norm(x) < 1e-2


@pytest.mark.parametrize("scenario", ["vdp", "cstr"])
def test_python_rk4_plant_equals_the_cpp_rk4_plant(scenario):
    # The same loop twice: the plant an RK4 written here on sc.f, then the library's RK4
    # (sc.rk4); the controller sees the same states to rounding, so the loops agree to 1e-12.
    sc = nmpc.load_scenario(EXAMPLES / f"{scenario}.toml")
    sc.steps = 30
    loops = []
    for plant in (lambda x, u: rk4(sc.f, x, u, sc.Ts), lambda x, u: sc.rk4(x, u, sc.Ts, 1)):
        ctrl = nmpc.Controller(sc, method="ms", solver="sqp")
        x, X, U = sc.x0, [], []
        for _ in range(sc.steps):
            u = ctrl.step(x)
            X.append(x)
            U.append(u)
            x = plant(x, u)
        loops.append((np.array(X), np.array(U)))
    scale_x = np.abs(loops[1][0]).max(axis=0)
    scale_u = np.abs(loops[1][1]).max(axis=0)
    np.testing.assert_allclose(loops[0][0] / scale_x, loops[1][0] / scale_x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(loops[0][1] / scale_u, loops[1][1] / scale_u, rtol=0, atol=1e-12)


def test_prediction_and_reset(vdp_path):
    sc = nmpc.load_scenario(vdp_path)
    ctrl = nmpc.Controller(sc, method="ms", solver="sqp")
    assert ctrl.status == "" and ctrl.steps == 0
    assert ctrl.predicted_states().shape[0] == 0
    u0 = ctrl.step(sc.x0)
    X, U = ctrl.predicted_states(), ctrl.predicted_controls()
    assert X.shape == (sc.N + 1, sc.nx) and U.shape == (sc.N, sc.nu)
    np.testing.assert_allclose(X[0], sc.x0, atol=1e-12)
    np.testing.assert_allclose(U[0], u0, atol=1e-12)
    np.testing.assert_array_equal(ctrl.u_prev, u0)
    assert (ctrl.method, ctrl.solver, ctrl.steps) == ("multiple-shooting", "sqp", 1)
    ctrl.step([0.3, 0.2])
    ctrl.reset()
    assert ctrl.steps == 0 and ctrl.status == ""
    np.testing.assert_array_equal(ctrl.u_prev, sc.us)
    np.testing.assert_array_equal(ctrl.step(sc.x0), u0)  # as a new controller


def test_u_prev_argument_sets_the_rate_reference(cstr_path):
    # The CSTR's rate bound |dTc| <= 3 is measured from u_prev.
    sc = nmpc.load_scenario(cstr_path)
    ctrl = nmpc.Controller(sc, method="sl", solver="qp")
    u_prev = np.array([290.0, 0.1])
    u = ctrl.step(sc.x0, u_prev=u_prev)
    assert abs(u[0] - u_prev[0]) <= 3 + 1e-9


def test_controller_keeps_its_own_scenario(vdp_path):
    sc = nmpc.load_scenario(vdp_path)
    ctrl = nmpc.Controller(sc, method="ms", solver="sqp")
    sc.N = 3
    ctrl.step(sc.x0)
    assert ctrl.predicted_controls().shape == (10, 1) and ctrl.scenario.N == 10


def test_failed_solve_reports_a_status(vdp_path):
    # One SQP iteration allowed: the step fails, the input is the fallback within bounds, no raise.
    sc = nmpc.Scenario.from_toml(vdp_path.read_text() + "\n[sqp]\nmax_iterations = 1\n")
    ctrl = nmpc.Controller(sc, method="ms", solver="sqp")
    u = ctrl.step([2.0, -1.0])
    assert ctrl.status != "ok" and ctrl.fallback
    assert sc.u_min[0] <= u[0] <= sc.u_max[0]
    # vdp.toml's guess is zeros, no previous solution: the failed solve ran again from the rollout.
    assert ctrl.retried


def test_ctrl_c_stops_a_run():
    # A closed loop of hours, interrupted by SIGINT after 0.5 s: KeyboardInterrupt within a second
    # or so, and the interpreter goes on (the next run works). In a child process, so that the
    # signal reaches nobody else.
    import subprocess
    import sys
    import textwrap
    code = textwrap.dedent(f"""
        import os, signal, threading, time, nmpc
        sc = nmpc.load_scenario({str(EXAMPLES / "cstr.toml")!r})
        sc.steps = 1000000
        threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
        t0 = time.monotonic()
        try:
            nmpc.run(sc, method="ms", solver="ipopt")
            print("not interrupted")
        except KeyboardInterrupt:
            print("interrupted after %.2f s" % (time.monotonic() - t0))
        sc.steps = 3
        print("next run:", nmpc.run(sc, method="ms", solver="ipopt").steps)
    """)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert lines[0].startswith("interrupted after"), p.stdout
    assert float(lines[0].split()[2]) < 5.0
    assert lines[1] == "next run: 3"


def test_real_time_iteration_in_two_phases_equals_run(tmp_path):
    """prepare() after applying u, feedback(x) at the measurement: the loop of nmpc.run with
    [sqp] real_time_iteration, step for step; only the SQP's real-time iteration prepares."""
    text = (EXAMPLES / "vdp.toml").read_text().replace('initial_guess = "zeros"', 'initial_guess = "shift"')
    path = tmp_path / "vdp_rti.toml"
    path.write_text(text + "\n[sqp]\nreal_time_iteration = true\n")
    sc = nmpc.load_scenario(path)
    sc.steps = 15
    res = nmpc.run(sc, method="ms", solver="sqp")
    ctrl, plant = nmpc.Controller(sc, method="ms", solver="sqp"), nmpc.Plant(sc)
    x, U, prepared = sc.x0, [], []
    for k in range(sc.steps):
        if k > 0:
            prepared.append(ctrl.prepare())
        u = ctrl.feedback(x)
        assert ctrl.status == "ok"
        U.append(u)
        x = plant.step(x, u)
    assert all(prepared)
    np.testing.assert_allclose(np.array(U), res.u, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(x, res.final_state, rtol=1e-12, atol=1e-12)
    assert res.iterations.tolist()[1:] == [1] * (sc.steps - 1)
    # Without real-time iteration there is nothing to prepare; feedback() is a whole step.
    other = nmpc.Controller(nmpc.load_scenario(EXAMPLES / "vdp.toml"), method="ms", solver="sqp")
    other.step(sc.x0)
    assert other.prepare() is False
