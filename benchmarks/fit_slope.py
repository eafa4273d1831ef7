#!/usr/bin/env python3
"""Log-log slope of time against N for a horizon-sweep family of Google Benchmark rows: the QP's
BM_HorizonSweep of bench_riccati_ipm (the default), or the SQP's SqpHorizonSweep of bench_sqp.

    build/benchmarks/bench_riccati_ipm --benchmark_filter=BM_HorizonSweep/ \
        --benchmark_repetitions=5 --benchmark_format=json > sweep.json
    python3 benchmarks/fit_slope.py sweep.json
    build/benchmarks/bench_sqp --benchmark_filter=SqpHorizonSweep --benchmark_repetitions=3 \
        --benchmark_format=json > sqp_sweep.json
    python3 benchmarks/fit_slope.py sqp_sweep.json --family SqpHorizonSweep/ --iterations iters_per_step

Uses the median aggregate when repetitions were run, else the single run; least squares on
(log N, log time), and on (log N, log time per iteration; the counter named by --iterations):
the iteration count of the sweep's QPs grows a little with N (8 at N = 10, 11 from N = 100),
which the first slope includes.
Standard library only.
"""
import argparse
import json
import math
import sys


def main(path, family, iterations):
    with open(path) as f:
        data = json.load(f)
    points, iters = {}, {}
    for b in data["benchmarks"]:
        name = b["name"]
        if not name.startswith(family):
            continue
        agg = b.get("aggregate_name")
        if agg not in (None, "median"):
            continue
        n = int(name.split("/")[1].split("_")[0])
        if agg == "median" or n not in points:
            points[n] = b["real_time"]
            iters[n] = b.get(iterations, 1.0)
    if len(points) < 2:
        sys.exit("fit_slope.py: fewer than two " + family + " points in " + path)
    def fit(values):
        xs = [math.log(n) for n in sorted(values)]
        ys = [math.log(values[n]) for n in sorted(values)]
        mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
        return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)

    for n in sorted(points):
        print(f"N = {n:5d}  {points[n]:10.2f} us  ({points[n] / n:.3f} us per stage, "
              f"{iters[n]:.2f} iterations, {points[n] / n / iters[n] * 1000:.0f} ns per stage "
              f"and iteration)")
    print(f"log-log slope {fit(points):.3f} (time), "
          f"{fit({n: points[n] / iters[n] for n in points}):.3f} (time per iteration)")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", nargs="?", default="/dev/stdin", help="Google Benchmark JSON output")
    parser.add_argument("--family", default="BM_HorizonSweep/", help="benchmark name prefix")
    parser.add_argument("--iterations", default="ipm_iterations",
                        help="counter holding the iterations of one timed unit")
    args = parser.parse_args()
    main(args.path, args.family, args.iterations)
