"""A plant given as strings: a text model (docs/text_models.md) in Scenario.from_dict or
from_toml, compiled at load as for a file, runs as the command line runs it."""
import numpy as np
import pytest

import nmpc
from nmpc import _dict_to_toml
from conftest import EXAMPLES, cli_error, read_trajectory, run_cli

# Van der Pol as strings: the twin of the built-in model of examples/vdp.toml.
VDP_TEXT = {
    "name": "vdp-strings",
    "Ts": 0.25, "N": 10, "steps": 40, "x0": [0.0, 1.0], "initial_guess": "zeros",
    "model": {
        "states": ["x1", "x2"], "controls": ["u"],
        "parameters": {"mu": 1.0},
        "definitions": {"damping": "mu*(1 - x2^2)"},
        "ode": {"x1": "damping*x1 - x2 + u", "x2": "x1"},
    },
    "cost": {"Q": [1.0, 1.0], "R": [1.0], "QN": [1.0, 1.0]},
    "constraints": {"u_min": [-0.75], "u_max": [1.0]},
    "successive_linearization": {"update": "shift"},
    "ipopt": {"tolerance": 1e-8, "max_iterations": 100},
    "plant": {"rtol": 1e-8, "atol": 1e-8},
}


@pytest.fixture(autouse=True)
def model_cache(tmp_path, monkeypatch):
    # Compiled models go to a cache of this test's own (the command line inherits it).
    cache = tmp_path / "model-cache"
    cache.mkdir(mode=0o700)
    monkeypatch.setenv("NMPC_CACHE_DIR", str(cache))


@pytest.mark.parametrize("method,solver", [("ms", "sqp"), ("dc", "ipopt"), ("sl", "qp")])
def test_text_model_from_strings_runs_as_the_command_line_and_the_builtin(tmp_path, method, solver):
    sc = nmpc.Scenario.from_dict(VDP_TEXT)
    assert sc.state_names == ["x1", "x2"] and sc.parameters == {"mu": 1.0}
    np.testing.assert_allclose(sc.f([0.3, -0.7], [0.2]), [(1 - 0.49) * 0.3 + 0.7 + 0.2, 0.3], rtol=1e-15)
    res = nmpc.run(sc, method=method, solver=solver)
    assert res.status == ["ok"] * 40

    # The command line on the same text, written as a file: the same closed loop.
    path = tmp_path / "vdp_strings.toml"
    path.write_text(_dict_to_toml(VDP_TEXT))
    run_cli("run", path, "--method", method, "--solver", solver, "--out", tmp_path / "out")
    csv = read_trajectory(tmp_path / "out" / "trajectory.csv")
    np.testing.assert_allclose(res.x[:, 0], csv["x1"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res.u[:, 0], csv["u1"], rtol=1e-12, atol=1e-12)

    # The built-in model's closed loop, scaled by each column's largest magnitude.
    builtin = nmpc.run(nmpc.load_scenario(EXAMPLES / "vdp.toml"), method=method, solver=solver)
    for a, b in ((res.x, builtin.x), (res.u, builtin.u)):
        scale = np.abs(b).max(axis=0)
        np.testing.assert_allclose(a / scale, b / scale, rtol=0, atol=1e-9)


def test_text_model_parameter_from_python():
    sc = nmpc.Scenario.from_dict(VDP_TEXT)
    sc.set_parameter("mu", 2.0)
    np.testing.assert_allclose(sc.f([0.3, -0.7], [0.0]), [2.0 * (1 - 0.49) * 0.3 + 0.7, 0.3], rtol=1e-15)
    sc.steps = 5
    assert nmpc.run(sc, method="ms", solver="sqp").summary["failures"] == 0


@pytest.mark.parametrize("ode,word", [
    ({"x1": "damping*x1 - x2 + u +", "x2": "x1"}, "model.ode.x1"),
    ({"x1": "damping*x1 - x2 + v", "x2": "x1"}, "model.ode.x1"),
    ({"x1": "damping*x1 - x2 + u"}, "model.ode"),
])
def test_bad_expression_message_equals_the_command_line(tmp_path, ode, word):
    d = dict(VDP_TEXT, model=dict(VDP_TEXT["model"], ode=ode))
    path = tmp_path / "bad.toml"
    path.write_text(_dict_to_toml(d))
    expected = cli_error("run", path)
    assert word in expected
    with pytest.raises(ValueError) as e:
        nmpc.Scenario.from_dict(d, str(path))
    assert str(e.value) == expected
