"""Time and peak memory of a 10,000-node radial feeder: build, one solve, a 96-step batch.

    python bench/large_feeder.py [--nodes 10000] [--steps 96] [--seed 5]

The feeder is a random tree of 0.4 kV cable sections (each node hangs off one of the last 50
nodes, so it is long and branchy, like a street network) with a small load at every node.
Peak memory is the process's maximum resident set size (getrusage), which counts the C++
core's allocations too; it is printed before and after each stage, so the growth per stage
is the difference. No timing is asserted anywhere (bench/ only prints).
"""
from __future__ import annotations

import argparse
import json
import platform
import resource
import time

import numpy as np

import dercoord
from dercoord.case import Case


def feeder(n_nodes: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    parents = [int(rng.integers(max(0, i - 50), i)) for i in range(1, n_nodes)]
    return {
        "format": "dercoord-case", "version": 1, "name": f"random radial {n_nodes}",
        "nodes": [{"id": i, "vn_kv": 0.4} for i in range(n_nodes)],
        "slack": {"node": 0, "vm_pu": 1.03},
        "lines": [{"id": i, "from_node": p, "to_node": i + 1,
                   "r_ohm": float(rng.uniform(1e-4, 4e-4)), "x_ohm": float(rng.uniform(5e-5, 2e-4)),
                   "i_max_a": 5000.0} for i, p in enumerate(parents)],
        "households": [{"id": i, "node": i, "p_load_kw": float(rng.uniform(0.0, 0.06)),
                        "q_load_kvar": float(rng.uniform(0.0, 0.01))} for i in range(1, n_nodes)],
    }


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def timed(label: str, fn):
    before = peak_rss_mib()
    start = time.perf_counter()
    out = fn()
    seconds = time.perf_counter() - start
    print(f"{label:<28} {seconds * 1e3:10.2f} ms   peak RSS {before:8.1f} -> {peak_rss_mib():8.1f} MiB")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, default=10_000)
    parser.add_argument("--steps", type=int, default=96)
    parser.add_argument("--seed", type=int, default=5)
    args = parser.parse_args()
    print(f"dercoord {dercoord.__version__}, Python {platform.python_version()}, "
          f"{platform.machine()} {platform.processor() or ''}".rstrip())
    print(f"feeder: {args.nodes} nodes, batch: {args.steps} steps")
    data = timed("generate case dict", lambda: feeder(args.nodes, args.seed))
    text = json.dumps(data)
    case = timed("validate (Python schema)", lambda: Case.from_dict(data))
    timed("read + build (C++)", lambda: case.handle)
    result = timed("solve (schedules)", lambda: dercoord.power_flow(case))
    print(f"  status {result.status}, {result.iterations} iterations, "
          f"vm_min {result.vm_pu.min():.4f} pu, losses {result.losses_kw:.2f} kW")
    rng = np.random.default_rng(args.seed + 1)
    p_inj, q_inj = case.handle.scheduled_injections()
    scale = rng.uniform(0.2, 1.5, size=(args.steps, 1))
    p_kw, q_kvar = scale * p_inj, scale * q_inj
    batch = timed(f"batch ({args.steps} steps)", lambda: dercoord.power_flow_batch(case, p_kw, q_kvar))
    print(f"  {len(batch) - batch.n_not_converged}/{len(batch)} converged, "
          f"iterations {int(batch.iterations.min())}..{int(batch.iterations.max())}")
    print(f"case JSON: {len(text) / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
