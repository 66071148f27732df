"""The fleet benchmark: one SimBench MV+LV study (every LV feeder's year scan and closed-loop
day, the MV view) on a LocalCluster of 1 and of 2 worker processes, in one run.

Prints per worker count: wall time per stage (split, year scans, MV year scan, closed loops,
MV view), feeder-days per second (a feeder-day: one feeder's closed-loop window, uncontrolled
and coordinated), the speed-up over 1 worker, and a line extrapolating the stages that grow with
the fleet to 10,000 and 100,000 feeders. The Dask overhead per task is measured apart: a batch
of tasks that ship a feeder's net and return at once, against the mean compute of a feeder's
task. Each worker count runs into a fresh folder (nothing reused). The thread-pool measurement
of many real-time steps per slot is bench/fleet_threads.py.

Usage: python bench/fleet.py [--code 1-MVLV-semiurb-all-0-sw] [--workers 1 2] [--feeders N]
       [--scan-days D] [--out bench/results/<machine>/<date>-fleet.md]
"""
from __future__ import annotations

import argparse
import datetime
import os
import pickle
import shutil
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from machine import describe_machine  # noqa: E402


def _noop(feeder=None) -> int:
    return 0 if feeder is None else len(pickle.loads(feeder).name)


def overhead_per_task_s(workers: int, source, n_tasks: int = 200) -> tuple[float, float]:
    """Wall time per task x workers of ``n_tasks`` trivial tasks submitted one by one as the
    fleet submits them: (without data, each shipping one feeder's net)."""
    import logging

    from dask.distributed import Client, LocalCluster, wait

    from dercoord.fleet import _packed

    out = []
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=":0", memory_limit=0,
                      silence_logs=logging.CRITICAL) as cluster, Client(cluster) as c:
        for ship in (False, True):
            feeders = [source.feeders[i % len(source.feeders)] for i in range(n_tasks)]
            packed = [_packed(f) if ship else None for f in feeders]   # as the fleet ships them
            wait([c.submit(_noop, f, pure=False) for f in packed[:20]])
            started = time.perf_counter()
            wait([c.submit(_noop, f, pure=False) for f in packed])
            out.append((time.perf_counter() - started) * workers / n_tasks)
    return tuple(out)


def run(code: str, workers: int, feeders, scan_days, cache_dir, keep=None) -> dict:
    import dercoord
    from dercoord.fleet import fleet

    if keep is not None:
        shutil.rmtree(keep, ignore_errors=True)   # fresh: nothing reused
    out = Path(keep) if keep is not None else Path(tempfile.mkdtemp(prefix=f"fleet-bench-{workers}-"))
    load_before = os.getloadavg()[0]
    try:
        started = time.perf_counter()
        result = fleet(code, out, study=dercoord.Study(), feeders=feeders, workers=workers,
                       scan_days=scan_days, figures=False, progress=True, cache_dir=cache_dir)
        wall = time.perf_counter() - started
    finally:
        if keep is None:
            shutil.rmtree(out, ignore_errors=True)
    ok = result.kpis[result.kpis["status"] == "ok"]
    return {"workers": workers, "wall_s": wall, "timings": result.timings_s,
            "load": (load_before, os.getloadavg()[0]),
            "feeders": len(result.kpis), "ok": len(ok),
            "compute_loop_s_mean": float(ok["time_total_s"].mean()),
            "mv": result.mv.kpis if result.mv is not None else None}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--code", default="1-MVLV-semiurb-all-0-sw")
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--feeders", type=int, default=None, help="the first N feeders (default all)")
    ap.add_argument("--scan-days", type=int, default=None)
    ap.add_argument("--cache-dir", default=str(Path(tempfile.gettempdir()) / "dercoord-simbench"))
    ap.add_argument("--out", default=None, help="also write the report here (markdown)")
    ap.add_argument("--keep", default=None,
                    help="keep the folder of the run with the most workers here (e.g. for "
                         "docs/fleet_semiurb.py --out DIR, which then reuses every feeder)")
    args = ap.parse_args()
    if max(args.workers) > 2:
        print("note: this machine's benchmark uses at most 2 worker processes", file=sys.stderr)
    from dercoord.fleet import source_of

    lines = [f"# Fleet benchmark: {args.code}", "",
             f"machine: {describe_machine()}; {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC",
             f"command: python bench/fleet.py --workers {' '.join(map(str, args.workers))}"
             + (f" --feeders {args.feeders}" if args.feeders else "")
             + (f" --scan-days {args.scan_days}" if args.scan_days else ""), ""]
    source = source_of(args.code, cache_dir=args.cache_dir, scan_days=args.scan_days)
    most = max(args.workers)
    runs = [run(args.code, w, args.feeders, args.scan_days, args.cache_dir,
                args.keep if w == most else None) for w in args.workers]
    base = min(runs, key=lambda r: r["workers"])
    lines += ["| workers | feeders | wall s | split s | year scans s | MV year scan s | closed loops s "
              "| MV view s | feeder-days/s | speed-up | 10,000 feeders h | 100,000 feeders h "
              "| load before / after |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        t = r["timings"]
        growing = t.get("scan_s", 0.0) + t["loop_s"] + t.get("mv_view_s", 0.0)
        per_feeder = growing / r["feeders"]
        fixed = t["split_s"] + t.get("mv_scan_s", 0.0)
        lines.append(
            f"| {r['workers']} | {r['feeders']} | {r['wall_s']:.1f} | {t['split_s']:.1f} | "
            f"{t.get('scan_s', 0):.1f} | {t.get('mv_scan_s', 0):.2f} | {t['loop_s']:.1f} | "
            f"{t.get('mv_view_s', 0):.1f} | {r['feeders'] / growing:.2f} | "
            f"{base['wall_s'] / r['wall_s']:.2f} | {(fixed + 1e4 * per_feeder) / 3600:.1f} | "
            f"{(fixed + 1e5 * per_feeder) / 3600:.1f} | {r['load'][0]:.1f} / {r['load'][1]:.1f} |")
    lines += ["", "Extrapolation: split and MV year scan as measured (they grow with the MV grid, "
              "not here), year scans + closed loops + MV view linear in the feeders at the "
              "measured rate; the MV view's fixed point grows with the feeders too (one LV "
              "batch per feeder and round)."]
    bare, shipped = overhead_per_task_s(max(args.workers), source)
    compute = next(r for r in runs if r["workers"] == most)["compute_loop_s_mean"]
    lines += ["", f"Dask overhead per task ({max(args.workers)} workers, 200 trivial tasks "
              f"submitted one by one, wall x workers / tasks): {bare * 1000:.1f} ms without "
              f"data, {shipped * 1000:.1f} ms shipping one feeder's net each (~70 kB "
              f"pickled, shipped as one pickle); a feeder's closed-loop task computes {compute:.2f} s on average (its "
              f"scenario, year scan and both runs): overhead {100 * shipped / compute:.2f} % "
              "of it (a feeder has two tasks, scan and loop: twice that of the loop task)."]
    if runs[0]["mv"]:
        k = runs[0]["mv"]
        lines.append(f"MV view: substation peak {k['substation_peak_kw']['uncontrolled']:.1f} -> "
                     f"{k['substation_peak_kw']['controlled']:.1f} kW; fixed point "
                     f"{k['fixed_point']['controlled']['rounds']} rounds.")
    lines.append(f"\nload at the end: {os.getloadavg()[0]:.1f} (measured under load: other "
                 "processes shared the 2 cores)")
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
