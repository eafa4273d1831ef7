"""The three methods on one plant, from Python: each closed loop, its time per step, and one
figure with every method's states and inputs.

    python3 examples/python/compare_methods.py [SCENARIO.toml] [--steps N] [--out FIGURE.png]

Without a scenario file the plant is the one below, a text model given as strings (a Van der Pol
oscillator with a stronger damping, mu = 1.5): how a Python user brings a plant of their own.
Needs the package `nmpc` (installed, or PYTHONPATH=build/python) and matplotlib for the figure."""
import argparse

import numpy as np

import nmpc

METHODS = [("multiple-shooting", "sqp"), ("collocation", "sqp"), ("successive-linearization", "qp")]

# A plant of one's own: the model as strings (docs/text_models.md), the rest as in a scenario file.
PLANT = {
    "name": "oscillator",
    "Ts": 0.25, "N": 12, "steps": 40, "x0": [0.0, 1.5],
    "model": {
        "states": ["x1", "x2"], "controls": ["u"],
        "parameters": {"mu": 1.5},
        "definitions": {"damping": "mu*(1 - x2^2)"},
        "ode": {"x1": "damping*x1 - x2 + u", "x2": "x1"},
    },
    "cost": {"Q": [1.0, 1.0], "R": [1.0]},
    "constraints": {"u_min": [-0.75], "u_max": [1.0]},
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", help="a scenario file (default: the plant above, given as strings)")
    ap.add_argument("--steps", type=int, help="closed-loop steps instead of the scenario's")
    ap.add_argument("--out", default="compare_methods.png", help="the figure (PNG, SVG, PDF by suffix)")
    args = ap.parse_args()

    sc = nmpc.load_scenario(args.scenario) if args.scenario else nmpc.Scenario.from_dict(PLANT)
    if args.steps:
        sc.steps = args.steps
    results = [nmpc.run(sc, method=m, solver=s) for m, s in METHODS]

    print(f"{sc.name}: {sc.steps} steps, N = {sc.N}, Ts = {sc.Ts}")
    print(f"{'method':<26} {'solver':<6} {'median step':>12} {'cost':>12} {'failures':>9}")
    for r in results:
        s = r.summary
        print(f"{r.method:<26} {r.solver:<6} {1e3 * s['solve_time_s']['median']:9.3f} ms "
              f"{s['closed_loop_cost']:12.6g} {s['failures']:9d}")
    ref = results[0].u
    for r in results[1:]:
        scale = np.maximum(np.abs(ref).max(axis=0), 1e-12)
        print(f"max |u - u_ms| / scale, {r.method}: {np.max(np.abs(r.u - ref) / scale):.3e}")

    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no figure (Debian: apt-get install python3-matplotlib)")
        return
    nx, nu = sc.nx, sc.nu
    fig, axes = plt.subplots(nx + nu, 1, sharex=True, figsize=(7, 1.8 * (nx + nu) + 0.6))
    for r in results:
        for i in range(nx):
            axes[i].plot(r.t, r.x[:, i], label=r.method)
        for j in range(nu):
            axes[nx + j].step(r.t, r.u[:, j], where="post", label=r.method)
    for i, name in enumerate(sc.state_names):
        axes[i].set_ylabel(name)
        for b in (sc.x_min[i], sc.x_max[i]):
            if np.isfinite(b):
                axes[i].axhline(b, color="0.4", linestyle="--", linewidth=0.8)
    for j, name in enumerate(sc.control_names):
        axes[nx + j].set_ylabel(name)
        for b in (sc.u_min[j], sc.u_max[j]):
            if np.isfinite(b):
                axes[nx + j].axhline(b, color="0.4", linestyle="--", linewidth=0.8)
    axes[0].legend(fontsize="small")
    axes[-1].set_xlabel(f"t [{sc.time_unit}]")
    fig.suptitle(f"{sc.name}: the three methods")
    fig.tight_layout()
    fig.savefig(args.out)
    print(f"figure: {args.out}")


if __name__ == "__main__":
    main()
