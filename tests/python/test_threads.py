"""The GIL is released during solves: two threads with two controllers give the results of one
after the other; one controller used by two threads at once refuses the second, uncorrupted."""
import threading
import time

import numpy as np
import pytest

import nmpc
from conftest import EXAMPLES


def loop(sc, method, solver, out, key):
    ctrl, plant = nmpc.Controller(sc, method=method, solver=solver), nmpc.Plant(sc)
    x, us = sc.x0, []
    for _ in range(sc.steps):
        u = ctrl.step(x)
        us.append(u)
        x = plant.step(x, u)
    out[key] = (np.array(us), x)


@pytest.mark.parametrize("pairs", [
    [("vdp", "ms", "sqp"), ("cstr", "dc", "sqp")],
    [("cstr", "sl", "qp"), ("vdp", "ms", "ipopt")],
    [("vdp", "dc", "ipopt"), ("cstr", "ms", "ipopt")],
])
def test_two_threads_equal_sequential(pairs):
    scs = []
    for name, _, _ in pairs:
        sc = nmpc.load_scenario(EXAMPLES / f"{name}.toml")
        sc.steps = 25
        scs.append(sc)
    seq = {}
    for i, (sc, (_, m, s)) in enumerate(zip(scs, pairs)):
        loop(sc, m, s, seq, i)
    par = {}
    threads = [threading.Thread(target=loop, args=(sc, m, s, par, i)) for i, (sc, (_, m, s)) in enumerate(zip(scs, pairs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i in range(len(pairs)):
        np.testing.assert_array_equal(par[i][0], seq[i][0])
        np.testing.assert_array_equal(par[i][1], seq[i][1])


def test_two_runs_in_threads_equal_sequential():
    sc_v = nmpc.load_scenario(EXAMPLES / "vdp.toml")
    sc_c = nmpc.load_scenario(EXAMPLES / "cstr.toml")
    seq = [nmpc.run(sc_v, "dc", "sqp"), nmpc.run(sc_c, "sl", "qp")]
    par = [None, None]

    def go(i, sc, m, s):
        par[i] = nmpc.run(sc, m, s)
    ts = [threading.Thread(target=go, args=(0, sc_v, "dc", "sqp")), threading.Thread(target=go, args=(1, sc_c, "sl", "qp"))]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    for a, b in zip(seq, par):
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.u, b.u)


def test_gil_is_released_during_a_run():
    # While a closed loop runs in a thread, the main thread keeps executing Python.
    sc = nmpc.load_scenario(EXAMPLES / "cstr.toml")
    done = threading.Event()
    t = threading.Thread(target=lambda: (nmpc.run(sc, "ms", "ipopt"), done.set()))
    ticks = 0
    t.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    t.join()
    assert ticks > 20  # the run takes ~0.5 s; a held GIL would leave the main thread at ~1 tick


def test_one_controller_from_two_threads_is_refused_not_corrupted():
    sc = nmpc.load_scenario(EXAMPLES / "cstr.toml")
    sc.steps = 40
    reference = {}
    loop(sc, "dc", "ipopt", reference, 0)

    ctrl, plant = nmpc.Controller(sc, method="dc", solver="ipopt"), nmpc.Plant(sc)
    refused, errors, us = [], [], []
    running = threading.Event()
    finished = threading.Event()

    def owner():
        x = sc.x0
        running.set()
        for _ in range(sc.steps):
            u = ctrl.step(x)
            us.append(u)
            x = plant.step(x, u)
        finished.set()

    def intruder():
        running.wait()
        while not finished.is_set():
            try:
                ctrl.predicted_controls()
            except RuntimeError as e:
                refused.append(str(e))
            except Exception as e:  # anything else is a failure
                errors.append(repr(e))

    t1, t2 = threading.Thread(target=owner), threading.Thread(target=intruder)
    t1.start()
    t2.start()
    t1.join()
    t2.join()
    assert not errors
    assert refused, "the second thread was never refused"
    assert "busy in another thread" in refused[0]
    np.testing.assert_array_equal(np.array(us), reference[0][0])
