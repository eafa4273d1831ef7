#!/usr/bin/env python3
"""Draws the figures of an `nmpc sweep` output directory from DIR/cases.csv and DIR/sweep.json.

For a grid over two states (the others fixed): per method x solver, a map of the converged cases
and of the cost against the best pair on each case, over the initial states. For samples (or a
grid over more states): the distribution of the cost ratios and of the median step times, one
curve per pair. Writes DIR/figures/sweep_*.png and .svg and prints each PNG's path.

Usage: plot_sweep.py DIR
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
except ImportError:  # pragma: no cover - depends on the machine
    sys.stderr.write("plot_sweep.py: matplotlib is not installed (Debian: apt-get install python3-matplotlib)\n")
    sys.exit(3)


def save(fig, out, stem):
    os.makedirs(os.path.join(out, "figures"), exist_ok=True)
    for ext in ("png", "svg"):
        fig.savefig(os.path.join(out, "figures", f"{stem}.{ext}"), dpi=110)
    plt.close(fig)
    print(f"figures/{stem}.png")


def main(out):
    with open(os.path.join(out, "sweep.json")) as f:
        meta = json.load(f)
    with open(os.path.join(out, "cases.csv")) as f:
        rows = list(csv.DictReader(f))
    pairs = meta["pairs"]
    states = meta["state_names"]
    # The best cost per case among the pairs that converged on it.
    best = {}
    for r in rows:
        if r["converged"] == "1":
            c = float(r["closed_loop_cost"])
            best[r["case"]] = min(best.get(r["case"], math.inf), c)

    def ratio(r):
        if r["converged"] != "1" or r["case"] not in best or best[r["case"]] <= 0:
            return math.nan
        return float(r["closed_loop_cost"]) / best[r["case"]]

    by_pair = {p: [r for r in rows if f"{r['method']}:{r['solver']}" == p] for p in pairs}
    grid = meta.get("grid") or []
    varying = [i for i, g in enumerate(grid) if g > 1]
    if meta.get("mode") == "grid" and len(varying) == 2:
        i, j = varying
        xi, xj = f"x0_{states[i]}", f"x0_{states[j]}"
        fig, axes = plt.subplots(2, len(pairs), figsize=(3.2 * len(pairs) + 1, 6.2), squeeze=False)
        for k, p in enumerate(pairs):
            rs = by_pair[p]
            xs = [float(r[xi]) for r in rs]
            ys = [float(r[xj]) for r in rs]
            conv = [1.0 if r["converged"] == "1" else 0.0 for r in rs]
            ax = axes[0][k]
            ax.scatter(xs, ys, c=conv, cmap="RdYlGn", vmin=0, vmax=1, marker="s", s=max(4, 4000 / max(1, len(rs))))
            ax.set_title(f"{p}\nconverged (green)", fontsize=9)
            ax.set_xlabel(states[i])
            ax.set_ylabel(states[j])
            ax = axes[1][k]
            lr = [math.log10(ratio(r)) if not math.isnan(ratio(r)) else math.nan for r in rs]
            sc = ax.scatter(xs, ys, c=lr, cmap="viridis", vmin=0, vmax=max(0.05, max([v for v in lr if not math.isnan(v)] or [0.05])),
                            marker="s", s=max(4, 4000 / max(1, len(rs))))
            ax.set_title("log10 cost / best", fontsize=9)
            ax.set_xlabel(states[i])
            ax.set_ylabel(states[j])
            fig.colorbar(sc, ax=ax)
        fig.suptitle(f"sweep of {meta['scenario']}: {len(rows) // max(1, len(pairs))} initial states")
        fig.tight_layout()
        save(fig, out, "sweep_maps")
    # Distributions, for every sweep.
    fig, ax = plt.subplots(figsize=(7, 4))
    for p in pairs:
        vs = sorted(v for v in (ratio(r) for r in by_pair[p]) if not math.isnan(v))
        if vs:
            ax.step(vs, [(n + 1) / len(by_pair[p]) for n in range(len(vs))], where="post", label=p)
    ax.set_xscale("log")
    ax.set_xlabel("closed-loop cost / best pair's cost on the same case")
    ax.set_ylabel("share of cases (converged, at most this ratio)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"sweep of {meta['scenario']}: cost against the best")
    fig.tight_layout()
    save(fig, out, "sweep_cost_ratio")
    fig, ax = plt.subplots(figsize=(7, 4))
    for p in pairs:
        vs = sorted(float(r["median_step_s"]) * 1e3 for r in by_pair[p])
        if vs:
            ax.step(vs, [(n + 1) / len(vs) for n in range(len(vs))], where="post", label=p)
    ax.set_xscale("log")
    ax.set_xlabel("median time per MPC step of a case [ms]")
    ax.set_ylabel("share of cases")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"sweep of {meta['scenario']}: time per step")
    fig.tight_layout()
    save(fig, out, "sweep_step_time")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.stderr.write(__doc__)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
