"""Result.plot draws every state and input (with the bounds), and says what is missing without
matplotlib."""
import builtins
import sys

import pytest

import nmpc


def test_plot_saves_a_figure(tmp_path, cstr_path):
    pytest.importorskip("matplotlib")
    res = nmpc.run(nmpc.load_scenario(cstr_path), method="sl", solver="qp")
    fig = res.plot(path=tmp_path / "cstr.png")
    assert (tmp_path / "cstr.png").stat().st_size > 10000
    axes = fig.get_axes()
    assert len(axes) == 3 + 2  # every state, then every input
    assert axes[0].get_ylabel().startswith(res.state_names[0])
    assert axes[3].get_ylabel().startswith(res.control_names[0])
    # Tc's bounds 285 and 315 are drawn as horizontal lines beside the input itself.
    ys = sorted({round(y, 6) for line in axes[3].get_lines()[1:] for y in line.get_ydata()})
    assert ys == [285.0, 315.0]
    assert len(axes[0].get_lines()) == 1  # the states have no bounds in cstr.toml


def test_plot_without_matplotlib(monkeypatch, vdp_path):
    res = nmpc.run(nmpc.load_scenario(vdp_path), method="ms", solver="sqp")
    real_import = builtins.__import__

    def no_matplotlib(name, *args, **kwargs):
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ImportError("No module named 'matplotlib'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_matplotlib)
    for mod in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, mod)
    with pytest.raises(ImportError) as e:
        res.plot()
    assert "Result.plot needs matplotlib" in str(e.value) and "python3-matplotlib" in str(e.value)


def test_help_shows_docstrings():
    import pydoc
    text = pydoc.render_doc(nmpc, renderer=pydoc.plaintext)
    for name in ("load_scenario", "run", "Controller", "compare", "paper", "bench", "Result", "from_dict"):
        assert name in text
    assert "GIL" in nmpc.Controller.__doc__
    assert "trajectory.csv" in nmpc.Result.__doc__
    assert nmpc.Controller.step.__doc__ and nmpc.Scenario.x0.__doc__
