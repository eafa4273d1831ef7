"""nmpc.run equals `nmpc run`'s files (trajectory.csv, summary.json) on the paper's scenarios, for
every method x solver: the same C++ closed loop, so to 1e-12 (in fact to the bit)."""
import math

import numpy as np
import pytest

import nmpc
from conftest import EXAMPLES, PAIRS, read_summary, read_trajectory, run_cli

# Timing differs between any two runs; every other value of summary.json must be equal.
TIMING_KEYS = {"solve_time_s", "feedback_time_s"}


@pytest.mark.parametrize("scenario", ["vdp", "cstr"])
@pytest.mark.parametrize("method,solver", PAIRS)
def test_run_equals_command_line(tmp_path, scenario, method, solver):
    path = EXAMPLES / f"{scenario}.toml"
    run_cli("run", path, "--method", method, "--solver", solver, "--out", tmp_path)
    csv = read_trajectory(tmp_path / "trajectory.csv")
    summary = read_summary(tmp_path / "summary.json")

    res = nmpc.run(nmpc.load_scenario(path), method=method, solver=solver)
    sc = nmpc.load_scenario(path)
    steps, nx, nu = sc.steps, sc.nx, sc.nu
    assert res.t.shape == (steps,) and res.x.shape == (steps, nx) and res.u.shape == (steps, nu)
    assert res.solve_time_s.shape == (steps,) and res.iterations.shape == (steps,)
    assert len(res.status) == steps and res.final_state.shape == (nx,)
    assert (res.method, res.solver, res.scenario) == (method, solver, scenario)

    np.testing.assert_allclose(res.t, csv["t"], rtol=0, atol=1e-12)
    for i in range(nx):
        np.testing.assert_allclose(res.x[:, i], csv[f"x{i + 1}"], rtol=1e-12, atol=1e-12)
    for j in range(nu):
        np.testing.assert_allclose(res.u[:, j], csv[f"u{j + 1}"], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(res.iterations, csv["iterations"].astype(int))
    assert res.status == csv["status"]
    assert np.all(res.solve_time_s > 0)
    np.testing.assert_allclose(res.final_state, summary["final_state"], rtol=1e-12, atol=1e-12)

    # summary: the same keys, the same values (timing aside).
    assert set(res.summary) == set(summary)
    for key in set(summary) - TIMING_KEYS:
        a, b = res.summary[key], summary[key]
        if isinstance(b, float):
            assert math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12), key
        elif key == "final_state":
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
        else:
            assert a == b, key
    assert set(res.summary["solve_time_s"]) == {"mean", "median", "p95", "max"}
    assert res.summary["solve_time_s"]["median"] == pytest.approx(float(np.median(res.solve_time_s)))


def test_run_defaults_follow_the_command_line(tmp_path, cstr_path):
    # Without method/solver: the scenario's, as `nmpc run` without options.
    run_cli("run", cstr_path, "--out", tmp_path)
    summary = read_summary(tmp_path / "summary.json")
    res = nmpc.run(nmpc.load_scenario(cstr_path))
    assert (res.method, res.solver) == (summary["method"], summary["solver"])
    np.testing.assert_allclose(res.x[:, 0], read_trajectory(tmp_path / "trajectory.csv")["x1"], rtol=1e-12)
    # A method alone takes that method's default solver (qp for sl), as --method alone does.
    assert nmpc.run(nmpc.load_scenario(cstr_path), method="sl").solver == "qp"
