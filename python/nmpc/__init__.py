"""nmpc: nonlinear model predictive control from Python, on the C++ toolkit.

Three methods (multiple shooting ``ms``, collocation ``dc``, successive linearization ``sl``) and
three solvers (``ipopt``; ``sqp``, ours, for ms and dc; ``qp``, ours, for sl), as the command
line ``nmpc`` runs them (SPEC.md)::

    import nmpc
    sc = nmpc.load_scenario("examples/vdp.toml")
    sc.N = 20
    res = nmpc.run(sc, method="ms", solver="sqp")   # closed loop: res.x, res.u, res.summary
    ctrl = nmpc.Controller(sc, method="sl")         # your own loop: u = ctrl.step(x)

Bad input raises ValueError (TypeError for a wrong type, OSError for a missing file) with the
message the command line prints. Every solve runs with the GIL released.
"""

from __future__ import annotations

import json
import math
import os
import re
from typing import Any, Iterable, Mapping, Optional, Sequence

import numpy as np

from ._nmpc import Controller, Plant, Scenario, __version__, keep_heap_mapped, load_scenario
from . import _nmpc

__all__ = ["Scenario", "Result", "Controller", "Plant", "load_scenario", "run", "compare", "paper", "bench",
           "keep_heap_mapped", "__version__"]


# --- Scenario.from_dict: a dict becomes TOML text, read by the same parser as a file -------------

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(key: Any, where: str) -> str:
    if not isinstance(key, str):
        raise TypeError(f"{where}: keys must be strings, got {type(key).__name__}")
    return key if _BARE_KEY.match(key) else json.dumps(key)


def _toml_value(value: Any, where: str) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, f"{where}[{i + 1}]") for i, v in enumerate(value)) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{_toml_key(k, where)} = {_toml_value(v, f'{where}.{k}')}"
                               for k, v in value.items()) + "}"
    raise TypeError(f"{where}: cannot be written in a scenario (type {type(value).__name__})")


def _toml_table(d: Mapping, prefix: str, lines: list) -> None:
    tables = []
    for key, value in d.items():
        name = _toml_key(key, prefix or "scenario")
        full = f"{prefix}.{name}" if prefix else name
        if isinstance(value, Mapping):
            tables.append((full, value))
        else:
            lines.append(f"{name} = {_toml_value(value, full)}")
    for full, value in tables:
        lines.append("")
        lines.append(f"[{full}]")
        _toml_table(value, full, lines)


def _dict_to_toml(d: Mapping) -> str:
    if not isinstance(d, Mapping):
        raise TypeError(f"Scenario.from_dict: expected a dict, got {type(d).__name__}")
    lines: list = []
    _toml_table(d, "", lines)
    return "\n".join(lines) + "\n"


def _from_dict(cls, d: Mapping, source: str = "<dict>") -> Scenario:
    """Scenario.from_dict(d, source="<dict>")

    A scenario from a dict with the keys of a scenario file (nested dicts are its tables, e.g.
    ``{"model": "van-der-pol", "Ts": 0.25, "N": 10, "steps": 40, "x0": [0, 1],
    "cost": {"Q": [[1, 0], [0, 1]], "R": [[1]]}}``). The dict is written as TOML and read by the
    same parser as a file, so the checks and messages are those of a file (ValueError); a value
    TOML cannot hold raises TypeError."""
    return cls.from_toml(_dict_to_toml(d), source)


Scenario.from_dict = classmethod(_from_dict)


# --- Results ---------------------------------------------------------------------------------------

class Result:
    """One closed-loop run, as ``nmpc run --out`` writes it.

    Attributes (numpy arrays, one row per closed-loop step k = 0 .. steps-1, as trajectory.csv):
      t             (steps,)      time at the start of step k
      x             (steps, nx)   plant state at the start of step k
      u             (steps, nu)   input applied during step k
      solve_time_s  (steps,)      wall time of the controller's whole step, seconds
      iterations    (steps,)      solver iterations
      status        list of str   'ok' or the failure's word
      final_state   (nx,)         the state after the last step
      summary       dict          summary.json (closed_loop_cost, solve_time_s stats, failures, ...)
      scenario, method, solver    names, as in summary.json
      termination   str           '' when every step ran, else why the run ended early
    """

    def __init__(self, data: dict, scenario: Scenario):
        self.scenario: str = data["scenario"]
        self.method: str = data["method"]
        self.solver: str = data["solver"]
        self.t: np.ndarray = data["t"]
        self.x: np.ndarray = data["x"]
        self.u: np.ndarray = data["u"]
        self.solve_time_s: np.ndarray = data["solve_time_s"]
        self.iterations: np.ndarray = data["iterations"]
        self.status: list = list(data["status"])
        self.final_state: np.ndarray = data["final_state"]
        self.summary: dict = json.loads(data["summary_json"])
        self.termination: str = data["termination"]
        self.state_names = list(scenario.state_names)
        self.control_names = list(scenario.control_names)

    @property
    def steps(self) -> int:
        """Number of closed-loop steps run."""
        return len(self.t)

    def __repr__(self) -> str:
        s = self.summary
        return (f"<nmpc.Result {self.scenario} {self.method}/{self.solver}: {self.steps} steps, "
                f"median step {1e3 * s['solve_time_s']['median']:.3f} ms, cost {s['closed_loop_cost']:.6g}, "
                f"{s['failures']} failures>")

    def plot(self, path: Optional[str] = None, show: bool = False):
        """Draws the states and the inputs against time, with their bounds (dashed), like the
        report's figures. Saves to `path` when given (PNG, SVG, ... by its suffix); shows the
        window when `show`. Returns the matplotlib Figure. Needs matplotlib (Debian:
        apt-get install python3-matplotlib); without it, raises ImportError saying so."""
        try:
            import matplotlib
            if not show:
                matplotlib.use("Agg", force=False)
            import matplotlib.pyplot as plt
        except ImportError as e:
            raise ImportError("Result.plot needs matplotlib, which is not installed "
                              "(Debian: apt-get install python3-matplotlib; pip: pip install matplotlib)") from e
        nx, nu = self.x.shape[1], self.u.shape[1]
        bounds = self.summary.get("bounds", {})
        units_x = self.summary.get("state_units", [""] * nx)
        units_u = self.summary.get("control_units", [""] * nu)
        tu = self.summary.get("time_unit", "")
        fig, axes = plt.subplots(nx + nu, 1, sharex=True, figsize=(7, 1.8 * (nx + nu) + 0.6), squeeze=False)
        t_x = np.append(self.t, self.t[-1] + self.summary["Ts"]) if self.steps else self.t
        x_all = np.vstack([self.x, self.final_state]) if self.steps else self.x

        def draw_bounds(ax, lo, hi):
            for b in (lo, hi):
                if b is not None:
                    ax.axhline(b, color="0.4", linestyle="--", linewidth=0.8)

        for i in range(nx):
            ax = axes[i, 0]
            ax.plot(t_x, x_all[:, i], color="C0")
            draw_bounds(ax, bounds.get("x_min", [None] * nx)[i], bounds.get("x_max", [None] * nx)[i])
            unit = f" [{units_x[i]}]" if units_x[i] else ""
            ax.set_ylabel(f"{self.state_names[i]}{unit}")
        for j in range(nu):
            ax = axes[nx + j, 0]
            if self.steps:
                ax.step(np.append(self.t, t_x[-1]), np.append(self.u[:, j], self.u[-1, j]), where="post",
                        color="C1")
            draw_bounds(ax, bounds.get("u_min", [None] * nu)[j], bounds.get("u_max", [None] * nu)[j])
            unit = f" [{units_u[j]}]" if units_u[j] else ""
            ax.set_ylabel(f"{self.control_names[j]}{unit}")
        axes[-1, 0].set_xlabel(f"t [{tu}]" if tu else "t")
        fig.suptitle(f"{self.scenario}: {self.method} / {self.solver}")
        fig.tight_layout()
        if path:
            fig.savefig(path)
        if show:
            plt.show()
        return fig


def _check_name(value: Any, name: str) -> Optional[str]:
    if value is not None and not isinstance(value, str):
        raise TypeError(f"{name}: expected a str, got {type(value).__name__}")
    return value


def _check_scenario(scenario: Any) -> Scenario:
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario: expected an nmpc.Scenario, got {type(scenario).__name__}")
    return scenario


def _check_out(out: Any) -> str:
    if not isinstance(out, (str, os.PathLike)):
        raise TypeError(f"out: expected a path, got {type(out).__name__}")
    return os.fspath(out)


def _check_steps(steps: Any) -> Optional[int]:
    if steps is None:
        return None
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)):
        raise TypeError(f"steps: expected an integer, got {type(steps).__name__}")
    return int(steps)


def run(scenario: Scenario, method: Optional[str] = None, solver: Optional[str] = None,
        progress: bool = False) -> Result:
    """run(scenario, method=None, solver=None, progress=False) -> Result

    The closed loop of `scenario`, as ``nmpc run SCENARIO --method M --solver S``: the same
    trajectory, to the last bit. method: ``multiple-shooting``/``ms``, ``collocation``/``dc``,
    ``successive-linearization``/``sl``; solver: ``ipopt``, ``sqp`` (ms, dc), ``qp`` (sl). Either
    left out takes the scenario's, as the command line does (a method's default solver is ``qp``
    for sl, else ``ipopt``). With `progress`, reports on stderr as the command line does.
    The GIL is released during the run."""
    _check_scenario(scenario)
    data = _nmpc._run(scenario, _check_name(method, "method"), _check_name(solver, "solver"), bool(progress))
    return Result(data, scenario)


def compare(scenario: Scenario, out: str = "compare", steps: Optional[int] = None, progress: bool = False) -> str:
    """compare(scenario, out="compare", steps=None, progress=False) -> str

    ``nmpc compare``: every method x solver on `scenario`, each run's files under
    out/<scenario>/<method>-<solver>/, figures under out/figures/, and out/report.md, whose path
    is returned. `steps` shortens (or lengthens) every closed loop."""
    _check_scenario(scenario)
    return _nmpc._compare(scenario, _check_out(out), _check_steps(steps), bool(progress))


def paper(out: str = "results", steps: Optional[int] = None, progress: bool = False) -> str:
    """paper(out="results", steps=None, progress=False) -> str

    ``nmpc paper``: the paper's two scenarios (Van der Pol, CSTR) x every method x solver, with
    the report; returns the path of out/report.md."""
    return _nmpc._paper(_check_out(out), _check_steps(steps), bool(progress))


def bench(scenarios: Optional[Iterable[Scenario]] = None, out: str = "bench", repeat: int = 5,
          steps: Optional[int] = None, verbose: bool = False) -> list:
    """bench(scenarios=None, out="bench", repeat=5, steps=None, verbose=False) -> list of dict

    ``nmpc bench``: the time per step of every method x solver on `scenarios` (default: the
    paper's two), `repeat` closed loops each, in this process; writes out/bench.json and returns
    its rows ({scenario, method, solver, median_step_s, median_feedback_s, p95_step_s,
    max_step_s, mean_step_s, steps, u_diff_vs_ipopt, speedup_vs_ipopt (the same method's IPOPT
    median step over this row's; None without an IPOPT row), mean_iterations, failures,
    text_model}). With `verbose`, prints the command line's table."""
    if scenarios is not None:
        if isinstance(scenarios, Scenario):
            scenarios = [scenarios]
        scenarios = [_check_scenario(s) for s in scenarios]
    if isinstance(repeat, bool) or not isinstance(repeat, (int, np.integer)):
        raise TypeError(f"repeat: expected an integer, got {type(repeat).__name__}")
    text = _nmpc._bench(scenarios, _check_out(out), int(repeat), _check_steps(steps), bool(verbose))
    return json.loads(text)
