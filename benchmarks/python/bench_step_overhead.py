"""The cost of calling the C++ controller from Python: the wall time of `ctrl.step(x)` seen from
Python minus the wall time of the C++ call it makes (measured around it in C++), per step; and,
beside it, that C++ call minus the step's own time (`ctrl.solve_time_s`, what trajectory.csv
reports, measured inside the controller: a difference there is C++, not Python).

    PYTHONPATH=build/python /usr/bin/python3 benchmarks/python/bench_step_overhead.py [SCENARIO.toml]

The overhead covers argument checks, the copies in and out, and releasing and retaking the GIL.
The same state is solved again and again (warm-started, so each step is short and stable)."""
import pathlib
import statistics
import sys
import time

import numpy as np

import nmpc

ROOT = pathlib.Path(__file__).resolve().parents[2]


def measure(sc, method, solver, reps):
    ctrl = nmpc.Controller(sc, method=method, solver=solver)
    x = np.array(sc.x0, dtype=float)
    for _ in range(50):
        ctrl.step(x)  # warm up: the warm start settles
    overhead, outside, inner = [], [], []
    clock = time.perf_counter
    for _ in range(reps):
        t0 = clock()
        ctrl.step(x)
        t1 = clock()
        overhead.append((t1 - t0) - ctrl._call_time_s)
        outside.append(ctrl._call_time_s - ctrl.solve_time_s)
        inner.append(ctrl.solve_time_s)
    return statistics.median(overhead), statistics.median(outside), statistics.median(inner)


def main():
    path = sys.argv[1] if len(sys.argv) > 1 else ROOT / "examples" / "vdp.toml"
    sc = nmpc.load_scenario(path)
    nmpc.keep_heap_mapped()  # as the command line does (IPOPT's per-solve allocations)
    print(f"{sc.name}: median per step over 2000 calls")
    print(f"{'method':<26} {'solver':<6} {'C++ step [us]':>14} {'Python overhead [us]':>21} "
          f"{'C++ call - step [us]':>21}")
    for method, solver in [("multiple-shooting", "sqp"), ("collocation", "sqp"), ("successive-linearization", "qp"),
                           ("multiple-shooting", "ipopt")]:
        o, c, i = measure(sc, method, solver, 2000 if solver != "ipopt" else 300)
        print(f"{method:<26} {solver:<6} {1e6 * i:14.1f} {1e6 * o:21.2f} {1e6 * c:21.2f}")


if __name__ == "__main__":
    main()
