"""Every error path raises the right exception, with the command line's one-line message."""
import pytest

import nmpc
from conftest import cli_error

# Each case: (what to replace in vdp.toml, by what, a word the message must hold).
BAD_FILES = {
    "unknown_key": ("N = 10", "Nn = 10", "unknown key"),
    "zero_horizon": ("N = 10", "N = 0", "N: must be a positive integer"),
    "x0_length": ("x0 = [0.0, 1.0]", "x0 = [0.0, 1.0, 2.0]", "x0"),
    "bad_model": ('model = "van-der-pol"', 'model = "van-der-poll"', "model"),
    "not_toml": ("N = 10", "N = = 10", ":"),
    "negative_weight": ("R = [1.0]", "R = [-1.0]", "cost.R"),
    "crossed_bounds": ("u_min = [-0.75]", "u_min = [1.5]", "constraints.u_min"),
    "bad_option": ('update = "shift"', 'update = "sometimes"', "successive_linearization.update"),
}


def bad_scenario(tmp_path, vdp_path, case):
    old, new, _ = BAD_FILES[case]
    text = vdp_path.read_text()
    assert old in text
    p = tmp_path / f"{case}.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_file_message_equals_the_command_line(tmp_path, vdp_path, case):
    path = bad_scenario(tmp_path, vdp_path, case)
    expected = cli_error("run", path)
    assert BAD_FILES[case][2] in expected
    with pytest.raises(ValueError) as e:
        nmpc.load_scenario(path)
    assert str(e.value) == expected
    # The same text through from_toml, named as the file, gives the same message.
    with pytest.raises(ValueError) as e:
        nmpc.Scenario.from_toml(path.read_text(), str(path))
    assert str(e.value) == expected


def test_from_dict_message_equals_the_command_line(tmp_path, vdp_path):
    from nmpc import _dict_to_toml
    d = {"model": "van-der-pol", "Ts": 0.25, "N": 10, "steps": 5, "x0": [0.0, 1.0],
         "cost": {"Q": [1.0, 1.0], "R": [1.0]}, "constraints": {"u_min": [2.0], "u_max": [1.0]}}
    path = tmp_path / "from_dict.toml"
    path.write_text(_dict_to_toml(d))
    expected = cli_error("run", path)
    assert "constraints.u_min" in expected
    with pytest.raises(ValueError) as e:
        nmpc.Scenario.from_dict(d, str(path))
    assert str(e.value) == expected


def test_missing_file_is_an_os_error(tmp_path):
    path = tmp_path / "missing.toml"
    expected = cli_error("run", path)
    with pytest.raises(FileNotFoundError) as e:
        nmpc.load_scenario(path)
    assert isinstance(e.value, OSError) and str(e.value) == expected


def test_folder_is_an_os_error(tmp_path):
    expected = cli_error("run", tmp_path)
    with pytest.raises(IsADirectoryError) as e:
        nmpc.load_scenario(tmp_path)
    assert str(e.value) == expected


@pytest.mark.parametrize("option,value", [("method", "shooting"), ("solver", "osqp")])
def test_bad_method_or_solver_message(vdp_path, option, value):
    expected = cli_error("run", vdp_path, f"--{option}", value)  # "--method: unknown method ..."
    sc = nmpc.load_scenario(vdp_path)
    with pytest.raises(ValueError) as e:
        nmpc.run(sc, **{option: value})
    assert "--" + str(e.value) == expected
    with pytest.raises(ValueError) as e:
        nmpc.Controller(sc, **{option: value})
    assert "--" + str(e.value) == expected


@pytest.mark.parametrize("method,solver", [("sl", "sqp"), ("ms", "qp")])
def test_unavailable_pair_message(vdp_path, method, solver):
    expected = cli_error("run", vdp_path, "--method", method, "--solver", solver)
    sc = nmpc.load_scenario(vdp_path)
    with pytest.raises(ValueError) as e:
        nmpc.run(sc, method=method, solver=solver)
    assert str(e.value) == expected
    with pytest.raises(ValueError) as e:
        nmpc.Controller(sc, method=method, solver=solver)
    assert str(e.value) == expected


def test_wrong_argument_types(vdp_path):
    sc = nmpc.load_scenario(vdp_path)
    with pytest.raises(TypeError):
        nmpc.run("examples/vdp.toml")
    with pytest.raises(TypeError):
        nmpc.run(sc, method=3)
    with pytest.raises(TypeError):
        nmpc.Controller(sc, solver=["sqp"])
    with pytest.raises(TypeError):
        nmpc.load_scenario(None)
    with pytest.raises(TypeError):
        nmpc.Scenario.from_toml(3)
    with pytest.raises(TypeError):
        nmpc.compare(sc, out=3)
    with pytest.raises(TypeError):
        nmpc.bench([sc], repeat=1.5)
    with pytest.raises(ValueError):
        nmpc.bench([sc], repeat=0, steps=2)
    with pytest.raises(ValueError):
        nmpc.compare(sc, out="unused", steps=0)


def test_controller_step_shapes(vdp_path):
    ctrl = nmpc.Controller(nmpc.load_scenario(vdp_path), method="ms", solver="sqp")
    with pytest.raises(ValueError) as e:
        ctrl.step([0.0, 1.0, 2.0])
    assert str(e.value) == "x: expected 2 values (one per state), got shape (3,)"
    with pytest.raises(ValueError):
        ctrl.step(0.5)
    with pytest.raises(TypeError):
        ctrl.step("01")
    with pytest.raises(ValueError):
        ctrl.step([0.0, float("nan")])
    with pytest.raises(ValueError):
        ctrl.step([0.0, 1.0], u_prev=[0.0, 0.0])
    assert ctrl.steps == 0  # refused calls did not step
