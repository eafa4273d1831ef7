"""Scenarios from files, TOML text and dicts; fields read and set, with their checks."""
import math

import numpy as np
import pytest

import nmpc
from nmpc import _dict_to_toml
from conftest import read_summary, run_cli

# examples/vdp.toml as a dict.
VDP_DICT = {
    "name": "vdp-dict",
    "model": "van-der-pol",
    "Ts": 0.25, "N": 10, "steps": 40,
    "x0": [0.0, 1.0],
    "initial_guess": "zeros",
    "cost": {"Q": [[1, 0], [0, 1]], "R": [[1]], "QN": np.ones(2), "xs": [0, 0], "us": [0]},
    "constraints": {"u_min": [-0.75], "u_max": [1.0]},
    "multiple_shooting": {"rk4_steps": 1},
    "collocation": {"degree": 3, "points": "legendre", "cost": "mesh-points"},
    "successive_linearization": {"update": "shift"},
    "ipopt": {"tolerance": 1e-8, "max_iterations": 100},
    "plant": {"rtol": 1e-8, "atol": 1e-8},
}

def test_fields_read_from_the_file(vdp_path):
    sc = nmpc.load_scenario(vdp_path)
    assert sc.name == "vdp" and sc.model == "van-der-pol" and sc.path == str(vdp_path)
    assert (sc.N, sc.Ts, sc.steps, sc.nx, sc.nu) == (10, 0.25, 40, 2, 1)
    np.testing.assert_array_equal(sc.x0, [0.0, 1.0])
    np.testing.assert_array_equal(sc.Q, np.eye(2))
    np.testing.assert_array_equal(sc.R, [[1.0]])
    np.testing.assert_array_equal(sc.u_min, [-0.75])
    np.testing.assert_array_equal(sc.u_max, [1.0])
    assert np.all(np.isinf(sc.x_min)) and np.all(sc.x_min < 0)
    assert len(sc.state_names) == 2 and len(sc.control_names) == 1
    assert sc.x0.dtype == np.float64 and sc.Q.shape == (2, 2)


def test_from_toml_and_from_dict_equal_the_file(vdp_path):
    text = vdp_path.read_text()
    a = nmpc.run(nmpc.load_scenario(vdp_path), method="ms", solver="sqp")
    b = nmpc.run(nmpc.Scenario.from_toml(text), method="ms", solver="sqp")
    c = nmpc.run(nmpc.Scenario.from_dict(VDP_DICT), method="ms", solver="sqp")
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, c.u)
    np.testing.assert_array_equal(a.x, c.x)
    assert c.scenario == "vdp-dict"


def test_setting_fields_changes_the_run(tmp_path, vdp_path):
    sc = nmpc.load_scenario(vdp_path)
    sc.N = 20
    sc.steps = 15
    sc.x0 = np.array([0.5, -0.2])
    sc.u_max = [0.5]
    sc.Q = 2 * np.eye(2)
    sc.name = "vdp-changed"
    res = nmpc.run(sc, method="ms", solver="sqp")
    assert res.summary["N"] == 20 and res.steps == 15 and res.scenario == "vdp-changed"
    np.testing.assert_array_equal(res.x[0], [0.5, -0.2])
    assert res.u.max() <= 0.5 + 1e-9
    # The dict route with the same values gives the same closed loop, and so does the command line
    # on that dict written as a file.
    d = dict(VDP_DICT, N=20, steps=15, x0=[0.5, -0.2], name="vdp-changed")
    d["constraints"] = {"u_min": [-0.75], "u_max": [0.5]}
    d["cost"] = dict(VDP_DICT["cost"], Q=[[2, 0], [0, 2]])
    res2 = nmpc.run(nmpc.Scenario.from_dict(d), method="ms", solver="sqp")
    np.testing.assert_array_equal(res.x, res2.x)
    p = tmp_path / "changed.toml"
    p.write_text(_dict_to_toml(d))
    run_cli("run", p, "--method", "ms", "--solver", "sqp", "--out", tmp_path / "out")
    assert read_summary(tmp_path / "out" / "summary.json")["final_state"] == pytest.approx(
        res.final_state.tolist(), rel=1e-12, abs=1e-12)


def test_getters_return_copies(vdp_path):
    sc = nmpc.load_scenario(vdp_path)
    x0 = sc.x0
    x0[0] = 99.0
    assert sc.x0[0] == 0.0


@pytest.mark.parametrize("field,value,message", [
    ("x0", [1.0, 2.0, 3.0], "x0: expected 2 values (one per state), got shape (3,)"),
    ("x0", [[0.0, 1.0]], "x0: expected 2 values (one per state), got shape (1, 2)"),
    ("x0", [0.0, float("nan")], "x0[2]: is NaN"),
    ("x0", [0.0, float("inf")], "x0[2]: must be finite"),
    ("u_min", [-1.0, 0.0], "u_min: expected 1 values (one per input), got shape (2,)"),
    ("Q", np.eye(3), "Q: expected a 2x2 matrix, got shape (3, 3)"),
    ("Q", [1.0, 1.0], "Q: expected a 2x2 matrix, got shape (2,)"),
    ("Q", [[1.0, 2.0], [0.0, 1.0]], "Q: must be symmetric"),
    ("u_min", [2.0], "u_min[1] = 2.000000 exceeds u_max[1] = 1.000000"),
    ("N", 0, "N: must be a positive integer"),
    ("steps", -3, "steps: must be a positive integer"),
    ("Ts", 0.0, "Ts: must be a positive finite number"),
    ("method", "shooting", "method: unknown method 'shooting'"),
    ("solver", "osqp", "solver: unknown solver 'osqp'"),
    ("name", "", "name: must not be empty"),
])
def test_bad_values_raise_value_error(vdp_path, field, value, message):
    sc = nmpc.load_scenario(vdp_path)
    before = getattr(sc, field)
    with pytest.raises(ValueError) as e:
        setattr(sc, field, value)
    assert str(e.value).startswith(message), str(e.value)
    after = getattr(sc, field)
    assert np.array_equal(before, after) if isinstance(before, np.ndarray) else before == after


@pytest.mark.parametrize("field,value", [
    ("N", 20.0), ("N", "20"), ("N", True), ("steps", 1.5), ("Ts", "0.1"), ("Ts", None),
    ("x0", "01"), ("x0", ["a", "b"]), ("x0", None), ("Q", [[None, 0], [0, 1]]), ("name", 3),
])
def test_wrong_types_raise_type_error(vdp_path, field, value):
    sc = nmpc.load_scenario(vdp_path)
    with pytest.raises(TypeError):
        setattr(sc, field, value)


def test_parameters(cstr_path):
    sc = nmpc.load_scenario(cstr_path)
    assert sc.parameters["F0"] == 0.1 and len(sc.parameters) == 10
    x, u = sc.x0, sc.us
    h_dot = sc.f(x, u)[2]  # h' = (F0 - F) / (pi r^2): zero at F = F0
    assert h_dot == 0.0
    sc.set_parameter("F0", 0.2)
    assert sc.parameters["F0"] == 0.2
    assert sc.f(x, u)[2] == pytest.approx(0.1 / (np.pi * 0.219 ** 2), rel=1e-12)
    with pytest.raises(ValueError) as e:
        sc.set_parameter("no_such_parameter", 1.0)
    assert "has no parameter 'no_such_parameter'" in str(e.value)
    with pytest.raises(TypeError):
        sc.set_parameter("F0", "0.2")


def test_names(cstr_path):
    sc = nmpc.load_scenario(cstr_path)
    sc.state_names = ["conc", "temp", "level"]
    sc.control_names = ("Tc", "F")
    assert sc.state_names == ["conc", "temp", "level"] and sc.control_names == ["Tc", "F"]
    sc.steps = 2
    assert nmpc.run(sc, "sl", "qp").summary["state_names"] == ["conc", "temp", "level"]
    with pytest.raises(ValueError) as e:
        sc.state_names = ["a", "b"]
    assert str(e.value) == "state_names: expected 3 names, got 2"
    with pytest.raises(ValueError):
        sc.control_names = ["Tc", ""]
    with pytest.raises(TypeError):
        sc.state_names = "abc"
    with pytest.raises(TypeError):
        sc.control_names = ["Tc", 3]
    assert sc.state_names == ["conc", "temp", "level"]


def test_f_is_the_model(vdp_path):
    sc = nmpc.load_scenario(vdp_path)
    x, u = np.array([0.3, -0.7]), np.array([0.2])
    # Van der Pol as SPEC.md writes it: x1' = (1 - x2^2) x1 - x2 + u, x2' = x1.
    np.testing.assert_allclose(sc.f(x, u), [(1 - x[1] ** 2) * x[0] - x[1] + u[0], x[0]], rtol=1e-15)
    with pytest.raises(ValueError):
        sc.f([0.0], u)


def test_from_dict_type_errors():
    with pytest.raises(TypeError):
        nmpc.Scenario.from_dict([("model", "van-der-pol")])
    with pytest.raises(TypeError):
        nmpc.Scenario.from_dict(dict(VDP_DICT, x0=[0.0, object()]))
    with pytest.raises(TypeError):
        nmpc.Scenario.from_dict({1: 2})


def test_copy_is_independent(vdp_path):
    import copy
    sc = nmpc.load_scenario(vdp_path)
    sc2 = copy.deepcopy(sc)
    sc2.N = 5
    assert sc.N == 10 and sc2.N == 5 and sc.copy().N == 10
    assert math.isfinite(sc.Ts)
