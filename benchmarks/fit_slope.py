#!/usr/bin/env python3
"""Log-log slope of time against N for the BM_HorizonSweep family of bench_riccati_ipm.

    build/bench_riccati_ipm --benchmark_filter=HorizonSweep --benchmark_repetitions=5 \
        --benchmark_format=json > sweep.json
    python3 benchmarks/fit_slope.py sweep.json

Uses the median aggregate when repetitions were run, else the single run; least squares on
(log N, log time). Standard library only.
"""
import json
import math
import sys


def main(path):
    with open(path) as f:
        data = json.load(f)
    points = {}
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
    if len(points) < 2:
        sys.exit("fit_slope.py: fewer than two BM_HorizonSweep points in " + path)
    xs = [math.log(n) for n in sorted(points)]
    ys = [math.log(points[n]) for n in sorted(points)]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
    for n in sorted(points):
        print(f"N = {n:5d}  {points[n]:10.2f} us  ({points[n] / n:.3f} us per stage)")
    print(f"log-log slope {slope:.3f}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "/dev/stdin")
