"""compare, paper and bench from Python: the command line's files, the report's path, bench.json's
rows."""
import json
import pathlib

import numpy as np

import nmpc
from conftest import PAIRS, read_trajectory, run_cli

RTI_PAIRS = [("multiple-shooting", "sqp-rti"), ("collocation", "sqp-rti")]
BENCH_KEYS = {"scenario", "method", "solver", "median_step_s", "median_feedback_s", "p95_step_s", "max_step_s", "steps",
              "u_diff_vs_ipopt", "speedup_vs_ipopt", "mean_iterations"}


def test_compare_writes_the_report_and_every_run(tmp_path, vdp_path):
    sc = nmpc.load_scenario(vdp_path)
    report = nmpc.compare(sc, out=tmp_path / "py", steps=6)
    assert report == str(tmp_path / "py" / "report.md")
    text = pathlib.Path(report).read_text()
    assert "nmpc compare: vdp" in text
    run_cli("compare", vdp_path, "--out", tmp_path / "cli", "--steps", 6)
    for method, solver in PAIRS:
        a = read_trajectory(tmp_path / "py" / "vdp" / f"{method}-{solver}" / "trajectory.csv")
        b = read_trajectory(tmp_path / "cli" / "vdp" / f"{method}-{solver}" / "trajectory.csv")
        assert len(a["step"]) == 6
        for col in a:
            if col not in ("solve_time_s", "status"):
                np.testing.assert_array_equal(a[col], b[col])
        assert a["status"] == b["status"]
    # The same sections as the command line's report (timings aside).
    cli_text = (tmp_path / "cli" / "report.md").read_text()
    heads = lambda t: [l for l in t.splitlines() if l.startswith("#")]
    assert heads(text) == heads(cli_text)


def test_paper_report(tmp_path):
    report = nmpc.paper(out=tmp_path, steps=3)
    assert pathlib.Path(report) == tmp_path / "report.md"
    text = pathlib.Path(report).read_text()
    assert "Sanchez" in text
    for name in ("vdp", "cstr"):
        for method, solver in PAIRS:
            summary = json.loads((tmp_path / name / f"{method}-{solver}" / "summary.json").read_text())
            assert summary["steps"] == 3 and summary["scenario"] == name


def test_bench_rows(tmp_path, vdp_path):
    sc = nmpc.load_scenario(vdp_path)
    rows = nmpc.bench([sc], out=tmp_path, repeat=2, steps=5)
    assert rows == json.loads((tmp_path / "bench.json").read_text())
    assert len(rows) == len(PAIRS) + len(RTI_PAIRS)
    assert {(r["method"], r["solver"]) for r in rows} == set(PAIRS) | set(RTI_PAIRS)
    for r in rows:
        assert BENCH_KEYS <= set(r)
        assert r["scenario"] == "vdp" and r["steps"] == 10
        assert 0 < r["median_step_s"] <= r["p95_step_s"] <= r["max_step_s"]
        assert 0 < r["median_feedback_s"] <= r["median_step_s"]
        if r["solver"] == "ipopt":
            assert r["u_diff_vs_ipopt"] == 0
        elif r["solver"] == "sqp-rti":
            assert r["u_diff_vs_ipopt"] < 1e-2  # tracks the solution, does not converge
        else:
            assert r["u_diff_vs_ipopt"] < 1e-4
    # The method's IPOPT median step over the row's (sqp-rti and qp rows against their method's ipopt row).
    ipopt = {r["method"]: r["median_step_s"] for r in rows if r["solver"] == "ipopt"}
    for r in rows:
        assert r["speedup_vs_ipopt"] > 0
        assert abs(r["speedup_vs_ipopt"] - ipopt[r["method"]] / r["median_step_s"]) <= 1e-12 * r["speedup_vs_ipopt"]
    # The default: the paper's two scenarios.
    rows = nmpc.bench(out=tmp_path / "both", repeat=1, steps=2)
    assert {r["scenario"] for r in rows} == {"vdp", "cstr"} and len(rows) == 2 * (len(PAIRS) + len(RTI_PAIRS))
