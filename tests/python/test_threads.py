"""Thread safety (issue 5; docs/threading.md).

Steps on different networks from several Python threads must give exactly the results of
serial runs (Ipopt + MUMPS included), and the long C++ calls must release the GIL so that
other Python threads run meanwhile.
"""
from __future__ import annotations

import json
import random
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from dercoord import _core

N_THREADS = 4


def ev_feeder(n_nodes: int, seed: int) -> dict:
    """A random 0.4 kV tree with an 11 kW EV at every node: always needs coordination."""
    rng = random.Random(seed)
    return {
        "format": "dercoord-case", "version": 1, "name": f"ev feeder {n_nodes}/{seed}",
        "nodes": [{"id": i, "vn_kv": 0.4} for i in range(n_nodes)],
        "slack": {"node": 0},
        "lines": [{"id": i, "from_node": rng.randint(max(0, i - 2), i), "to_node": i + 1,
                   "r_ohm": rng.uniform(0.02, 0.04), "x_ohm": 0.01, "i_max_a": 250.0}
                  for i in range(n_nodes - 1)],
        "households": [{"id": i, "node": i, "p_load_kw": 0.5,
                        "ev": {"s_kva": 11.0, "p_sched_kw": 11.0, "soc": rng.random()},
                        "pv": {"s_kva": 5.0, "p_fore_kw": rng.uniform(0.0, 2.0)}}
                       for i in range(1, n_nodes)],
        "limits": {"v_min_pu": 0.97, "loading_max_percent": 40.0},
    }


def fingerprint(step: dict) -> tuple:
    """What a caller acts on: status, set-points, objective, Ipopt iterations, voltages."""
    households = tuple(sorted((hid, tuple(sorted(sp.items())))
                              for hid, sp in step["households"].items()))
    return (step["status"], step["coordinated"], step["iterations"], households,
            json.dumps(step["objective_eur_per_h"], sort_keys=True),
            step["vm_pu_after"].tobytes())


def make_handles() -> list:
    cases = [ev_feeder(n, seed) for n, seed in [(10, 2), (12, 3), (14, 4), (16, 5), (18, 6),
                                                  (20, 7)]]
    return [_core.CaseHandle.from_json(json.dumps(c)) for c in cases]


@pytest.fixture(scope="module")
def handles() -> list:
    return make_handles()


def concurrent_steps_differ(handles: list, rounds: int = 3) -> list[str]:
    """Steps run from N_THREADS threads against serial runs: one line per difference."""
    serial = [fingerprint(_core.run_step(h)) for h in handles]
    if not all(f[1] for f in serial):
        return ["a case did not need the SOCP, so Ipopt is not exercised"]
    problems = []
    for _ in range(rounds):
        jobs = [i for i in range(len(handles)) for _ in range(3)] + [2] * 6  # case 2 shared
        random.Random(0).shuffle(jobs)
        with ThreadPoolExecutor(max_workers=N_THREADS) as pool:
            results = list(pool.map(lambda i: (i, fingerprint(_core.run_step(handles[i]))), jobs))
        problems += [f"case {i}: concurrent step differs" for i, r in results if r != serial[i]]
    return problems


# MUMPS 5.x sequential (Debian's libdmumps_seq, under Ipopt 3.11) keeps Fortran module state:
# concurrent solves print "PB allocation in DMUMPS_LOAD_INIT" and corrupt the heap (measured:
# 3 crashes in 3 runs of 4 threads). The check runs in a child process so that a crash fails
# this test instead of killing pytest; run_step serialises its Ipopt call (ipopt_socp.cpp), so this must pass.
def test_concurrent_steps_equal_serial_steps():
    child = subprocess.run([sys.executable, __file__], capture_output=True, text=True,
                           timeout=600)
    assert "DMUMPS" not in child.stdout + child.stderr, child.stdout + child.stderr
    assert child.returncode == 0, f"exit {child.returncode}: {child.stdout}{child.stderr}"


def test_concurrent_power_flow_batches_equal_serial(handles):
    rng = np.random.default_rng(3)
    inputs = []
    for h in handles:
        p, q = h.scheduled_injections()
        scale = rng.uniform(0.0, 1.0, size=(50, 1))
        inputs.append((h, scale * p, scale * q))
    serial = [h.power_flow_batch(p, q).vm_pu.copy() for h, p, q in inputs]
    with ThreadPoolExecutor(max_workers=N_THREADS) as pool:
        results = list(pool.map(lambda x: x[0].power_flow_batch(x[1], x[2]).vm_pu.copy(),
                                inputs * 3))
    for k, vm in enumerate(results):
        np.testing.assert_array_equal(vm, serial[k % len(inputs)])


def longest_pause_of_python_thread(call) -> tuple[float, float]:
    """Runs `call` in a worker; returns (its duration, the longest gap of a Python loop in
    this thread meanwhile). A call that holds the GIL stops this loop for its whole duration."""
    done = threading.Event()
    span = {}

    def worker():
        start = time.perf_counter()
        call()
        span["s"] = time.perf_counter() - start
        done.set()

    thread = threading.Thread(target=worker)
    last, gap = time.perf_counter(), 0.0
    thread.start()
    while not done.is_set():
        now = time.perf_counter()
        gap, last = max(gap, now - last), now
    thread.join()
    return span["s"], gap


@pytest.mark.parametrize("which", ["power_flow_batch", "run_step", "power_flow_3ph_batch"])
def test_long_calls_release_the_gil(which):
    handle = _core.CaseHandle.from_json(json.dumps(ev_feeder(16, 5)))
    p, q = handle.scheduled_injections()
    n_calls = 2
    # A batch long enough to tell (>= ~0.1 s) however fast this machine is: time a small one
    # and scale the number of steps from it.
    started = time.perf_counter()
    handle.power_flow_batch(np.tile(p, (1000, 1)), np.tile(q, (1000, 1)))
    steps = int(1000 * max(1.0, 0.1 / max(time.perf_counter() - started, 1e-6)))
    big_p, big_q = np.tile(p, (steps, 1)), np.tile(q, (steps, 1))
    # The phase frame costs more per step than the balanced sweep: a tenth of the steps.
    p3, q3 = handle.scheduled_injections_3ph()
    big_p3 = np.repeat(p3[None], max(steps // 10, 200), axis=0)
    big_q3 = np.repeat(q3[None], max(steps // 10, 200), axis=0)
    # The step on a feeder big enough to take >= ~0.02 s with the LDL' solver.
    step_handle = _core.CaseHandle.from_json(json.dumps(ev_feeder(120, 5)))
    long_calls = {
        "power_flow_batch": lambda: [handle.power_flow_batch(big_p, big_q)
                                     for _ in range(n_calls)],
        "run_step": lambda: [_core.run_step(step_handle) for _ in range(n_calls)],
        "power_flow_3ph_batch": lambda: [handle.power_flow_3ph_batch(big_p3, big_q3)
                                         for _ in range(n_calls)],
    }
    duration, gap = longest_pause_of_python_thread(long_calls[which])
    per_call = duration / n_calls
    assert per_call > 0.02, "the call is too short to tell"
    # Holding the GIL would stop this thread's loop for at least one whole call.
    assert gap < 0.5 * per_call, f"{which}: Python paused {gap:.3f} s, a call takes {per_call:.3f} s"

if __name__ == "__main__":
    # The child process of test_concurrent_steps_equal_serial_steps.
    found = concurrent_steps_differ(make_handles())
    print("\n".join(found) or "concurrent steps equal serial steps")
    sys.exit(1 if found else 0)
