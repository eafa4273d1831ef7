#!/usr/bin/env python3
"""Log-log slope of time against N for the BM_HorizonSweep family of bench_riccati_ipm.

    build/bench_riccati_ipm --benchmark_filter=HorizonSweep --benchmark_repetitions=5 \
        --benchmark_format=json > sweep.json
    python3 benchmarks/fit_slope.py sweep.json

Uses the median aggregate when repetitions were run, else the single run; least squares on
(log N, log time), and on (log N, log time per IPM iteration): the iteration count of the sweep's
QPs grows a little with N (8 at N = 10, 11 from N = 100), which the first slope includes.
Standard library only.
"""
import json
import math
import sys


def main(path):
    with open(path) as f:
        data = json.load(f)
    points, iters = {}, {}
    for b in data["benchmarks"]:
        name = b["name"]
        if not name.startswith("BM_HorizonSweep/"):
            continue
        agg = b.get("aggregate_name")
        if agg not in (None, "median"):
            continue
        n = int(name.split("/")[1].split("_")[0])
        if agg == "median" or n not in points:
            points[n] = b["real_time"]
            iters[n] = b.get("ipm_iterations", 1.0)
    if len(points) < 2:
        sys.exit("fit_slope.py: fewer than two BM_HorizonSweep points in " + path)
    def fit(values):
        xs = [math.log(n) for n in sorted(values)]
        ys = [math.log(values[n]) for n in sorted(values)]
        mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
        return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)

    for n in sorted(points):
        print(f"N = {n:5d}  {points[n]:10.2f} us  ({points[n] / n:.3f} us per stage, "
              f"{iters[n]:.0f} iterations, {points[n] / n / iters[n] * 1000:.0f} ns per stage "
              f"and iteration)")
    print(f"log-log slope {fit(points):.3f} (time), "
          f"{fit({n: points[n] / iters[n] for n in points}):.3f} (time per iteration)")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "/dev/stdin")
