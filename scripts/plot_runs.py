#!/usr/bin/env python3
"""Draws the comparison figures of an `nmpc compare` / `nmpc paper` output directory.

For each scenario folder DIR/<scenario>/ holding runs <method>-<solver>/{trajectory.csv,summary.json},
writes DIR/figures/<scenario>_<variable>.png and .svg: every state, every input (as steps), and the
time per MPC step, the runs overlaid, bounds dashed grey, the reference dashed black (constant, or as it
moved), axes labelled with units.

Usage: plot_runs.py DIR [SCENARIO ...]
Exit status 0 on success, 3 when matplotlib is missing (the caller then says how to get it).
"""
import csv
import json
import math
import os
import sys

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
except ImportError:  # pragma: no cover - depends on the machine
    sys.stderr.write("plot_runs.py: matplotlib is not installed (Debian: apt-get install python3-matplotlib)\n")
    sys.exit(3)

STYLES = {
    "multiple-shooting": dict(color="#1f77b4", linestyle="-"),
    # Drawn first and wider, so that it shows around multiple shooting where the two coincide.
    "collocation": dict(color="#d62728", linestyle="-", linewidth=3.2, alpha=0.6),
    "successive-linearization": dict(color="#2ca02c", linestyle="-."),
}
SOLVER_MARKERS = {"ipopt": "o", "sqp": "s", "qp": "^"}


def read_run(folder):
    with open(os.path.join(folder, "summary.json")) as f:
        summary = json.load(f)
    with open(os.path.join(folder, "trajectory.csv")) as f:
        rows = list(csv.DictReader(f))
    return summary, rows


def label_with_unit(name, unit):
    return f"{name} [{unit}]" if unit else name


# The method sets the colour; a solver other than the method's usual one is dotted.
USUAL_SOLVER = {"multiple-shooting": "ipopt", "collocation": "ipopt", "successive-linearization": "qp"}


def style(summary, index):
    s = dict(STYLES.get(summary["method"], dict(color=f"C{index}", linestyle="-")))
    if summary["solver"] != USUAL_SOLVER.get(summary["method"], summary["solver"]):
        s["linestyle"] = ":"
    return s


def draw_bounds(ax, lo, hi):
    finite = [b for b in (lo, hi) if b is not None and math.isfinite(b)]
    for n, b in enumerate(finite):
        ax.axhline(b, color="0.4", linestyle=(0, (4, 3)), linewidth=0.9, label="bound" if n == 0 else None)


def draw_reference(ax, summary, kind, i):
    """The reference the controller tracked, dashed black: constant, or per step when it moves."""
    ref = summary.get("reference")
    if not ref:
        return
    key = "xs" if kind == "x" else "us"
    if ref.get("kind", "constant") == "constant":
        values = ref.get(key) or []
        if i < len(values):
            ax.axhline(values[i], color="k", linestyle="--", linewidth=1.0, label="reference")
        return
    t = ref.get("t") or []
    rows = ref.get(key) or []
    if not rows or not t:
        return
    y = [r[i] for r in rows]
    if kind == "u":  # inputs hold over each sample
        tt = t[: len(y)] + [t[len(y)] if len(t) > len(y) else t[-1] + float(summary["Ts"])]
        ax.step(tt, y + y[-1:], where="post", color="k", linestyle="--", linewidth=1.0, label="reference")
    elif ref.get("kind") == "changes":
        ax.step(t[: len(y)], y, where="post", color="k", linestyle="--", linewidth=1.0, label="reference")
    else:
        ax.plot(t[: len(y)], y, color="k", linestyle="--", linewidth=1.0, label="reference")


def save(fig, out_dir, stem):
    for ext in ("png", "svg"):
        fig.savefig(os.path.join(out_dir, f"{stem}.{ext}"), dpi=130 if ext == "png" else None)
    plt.close(fig)


def plot_scenario(root, scenario, out_dir):
    folder = os.path.join(root, scenario)
    runs = []
    for name in sorted(os.listdir(folder)):
        run_dir = os.path.join(folder, name)
        if os.path.isfile(os.path.join(run_dir, "summary.json")):
            runs.append(read_run(run_dir))
    if not runs:
        return []
    first = runs[0][0]
    time_unit = first.get("time_unit", "s")
    bounds = first.get("bounds", {})
    written = []
    variables = [("x", i, n, first["state_units"][i]) for i, n in enumerate(first["state_names"])]
    variables += [("u", i, n, first["control_units"][i]) for i, n in enumerate(first["control_names"])]
    for kind, i, name, unit in variables:
        fig, ax = plt.subplots(figsize=(7, 3.6))
        for idx, (summary, rows) in enumerate(runs):
            t = [float(r["t"]) for r in rows]
            label = f'{summary["method"]} / {summary["solver"]}'
            if kind == "x":
                # States: the samples and the final state.
                y = [float(r[f"x{i + 1}"]) for r in rows] + [summary["final_state"][i]]
                tt = t + [t[-1] + float(summary["Ts"])] if t else []
                ax.plot(tt, y, label=label, **{"linewidth": 1.6, **style(summary, idx)})
            else:
                y = [float(r[f"u{i + 1}"]) for r in rows]
                tt = t + [t[-1] + float(summary["Ts"])] if t else []
                ax.step(tt, y + y[-1:], where="post", label=label, **{"linewidth": 1.6, **style(summary, idx)})
        key = "x" if kind == "x" else "u"
        lo = (bounds.get(f"{key}_min") or [None] * (i + 1))[i]
        hi = (bounds.get(f"{key}_max") or [None] * (i + 1))[i]
        draw_bounds(ax, lo, hi)
        draw_reference(ax, first, kind, i)
        ax.set_xlabel(f"time [{time_unit}]")
        ax.set_ylabel(label_with_unit(name, unit))
        ax.set_title(f"{scenario}: {'state' if kind == 'x' else 'input'} {name}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        fig.tight_layout()
        stem = f"{scenario}_{kind}{i + 1}_{name}".replace("/", "_")
        save(fig, out_dir, stem)
        written.append(stem)
    # Time per MPC step, log scale: the methods differ by orders of magnitude.
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for idx, (summary, rows) in enumerate(runs):
        steps = [int(r["step"]) for r in rows]
        ms = [1e3 * float(r["solve_time_s"]) for r in rows]
        st = style(summary, idx)
        st["linewidth"] = 1.0
        st.pop("alpha", None)
        ax.plot(steps, ms, marker=SOLVER_MARKERS.get(summary["solver"], "."), markersize=3,
                label=f'{summary["method"]} / {summary["solver"]}', **st)
    ax.set_yscale("log")
    # Ticks at 1, 2, 5 x 10^k, written plainly (0.05, 2, 10), no minor labels.
    ax.yaxis.set_major_locator(matplotlib.ticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("MPC step")
    ax.set_ylabel("time per step [ms]")
    ax.set_title(f"{scenario}: time per MPC step")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    save(fig, out_dir, f"{scenario}_time_per_step")
    written.append(f"{scenario}_time_per_step")
    return written


def main(argv):
    if len(argv) < 2:
        sys.stderr.write(__doc__)
        return 2
    root = argv[1]
    scenarios = argv[2:] or sorted(d for d in os.listdir(root) if os.path.isdir(os.path.join(root, d)) and d != "figures")
    out_dir = os.path.join(root, "figures")
    os.makedirs(out_dir, exist_ok=True)
    for s in scenarios:
        for stem in plot_scenario(root, s, out_dir):
            print(f"figures/{stem}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
