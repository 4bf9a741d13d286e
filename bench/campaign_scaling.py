"""Campaign throughput and scaling (docs/performance.md, "Campaigns"): not a test, a measurement.

    .venv/bin/python bench/campaign_scaling.py [--runs 1000] [--duration 0.3] [--rounds 3] [--repeats 7]

1. throughput per core: a 48-run campaign of 0.3 model time (paper_case1, 4 RK4 substeps) on one worker,
   --repeats times (median, min, max: one 0.2 s campaign says little on a shared machine);
2. scaling: a --runs campaign of --duration on the own process pool with 1 and 2 workers, and on a Dask
   LocalCluster of 2 single-thread worker processes (started once; its start-up excluded, as the own
   pool's: wall_s of summary.json is measured from the first submit), --rounds rounds interleaved; the
   ratios are computed per round, and their median printed.

    .venv/bin/python bench/campaign_scaling.py --timeline [--runs 1000] [--duration 0.3]

prints instead where the time of the 1- and 2-worker campaigns goes: when each chunk started and ended on
which worker process (from the first submit), and the rate of a bare ``run_batch`` (48 runs, the chunk's
lean loop) in one process and in two processes side by side: whether the 2 cores scale at all just then.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from tsgyro_rt import campaign

FILE = """\
name = "scaling"
scenario = "paper_case1"
runs = {runs}
seed = 1
duration = {duration}

[vary]
"plant_uncertainty.c1" = {{ normal = [0.0, 0.02] }}
"plant_uncertainty.c2" = {{ normal = [0.0, 0.02] }}
"x0" = {{ uniform = [-0.005, 0.005] }}

[spec]
true_position_max = 2e-3
"""


def _timed_chunk(log: str, camp: Any, chunk: int, index: int) -> list[dict[str, Any]]:
    """campaign.run_chunk, its process, start and end appended to the file ``log``."""
    t0 = time.time()
    rows = campaign.run_chunk(camp, chunk, index)
    with open(log, "a", encoding="utf-8") as fh:
        fh.write(f"{index} {os.getpid()} {t0} {time.time()}\n")
    return rows


def _bare_rate(path: str, repeats: int) -> float:
    """Median instance-steps/s of run_batch(lean=True) on the first 48 runs of a campaign file."""
    from tsgyro_rt import batch

    camp = campaign.load_campaign(path)
    scs = [campaign.run_scenario(camp, r) for r in range(48)]
    batch.run_batch(scs[:8], duration=0.001, lean=True)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        batch.run_batch(scs, lean=True)
        times.append(time.perf_counter() - t0)
    return 48 * round(camp.duration / 1e-5) / statistics.median(times)


def timeline(d: Path, runs: int, duration: float) -> None:
    """The chunks of a campaign on 1 and 2 workers, and bare run_batch in 1 and 2 processes."""
    f = d / "timeline.toml"
    f.write_text(FILE.format(runs=runs, duration=duration), encoding="utf-8")
    with ProcessPoolExecutor(1) as one:
        alone = one.submit(_bare_rate, str(f), 5).result()
    with ProcessPoolExecutor(2) as two:
        pair = [fut.result() for fut in [two.submit(_bare_rate, str(f), 5) for _ in range(2)]]
    print(f"bare run_batch(lean=True), 48 runs: 1 process {alone:,.0f} instance-steps/s; 2 processes side by "
          f"side {pair[0]:,.0f} + {pair[1]:,.0f} = {sum(pair) / alone:.2f}x")
    log = d / "chunks.log"
    first: list[float] = []

    def submit(pool: Any, camp: Any, chunk: int, index: int, attempt: int) -> Any:
        if not first:
            first.append(time.time())
        return pool.submit(_timed_chunk, str(log), camp, chunk, index)

    walls = {}
    orig = campaign._submit
    campaign._submit = submit  # type: ignore[assignment]
    try:
        for w in (1, 2):
            log.write_text("", encoding="utf-8")
            first.clear()
            walls[w] = campaign.run_campaign(f, d / f"timeline{w}", workers=w, plots=False).summary["wall_s"]
            print(f"{runs} runs x {duration} model time, {w} worker(s): wall {walls[w]:.2f} s")
            for line in sorted(log.read_text(encoding="utf-8").split("\n")[:-1], key=lambda x: float(x.split()[2])):
                index, pid, t0, t1 = line.split()
                print(f"  chunk {index} on process {pid}: {float(t0) - first[0]:.3f} s to {float(t1) - first[0]:.3f} s")
    finally:
        campaign._submit = orig  # type: ignore[assignment]
    print(f"2 workers / 1 worker: {walls[1] / walls[2]:.2f}x")


def main() -> None:
    """Run the measurements and print one line each."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=1000, help="runs of the scaling campaign (default 1000)")
    ap.add_argument("--duration", type=float, default=0.3, help="model time of its runs (default 0.3)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of the scaling runs (default 3)")
    ap.add_argument("--repeats", type=int, default=7, help="48-run campaigns for the throughput (default 7)")
    ap.add_argument("--timeline", action="store_true",
                    help="instead: the chunks of the 1- and 2-worker campaigns, and bare run_batch side by side")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="tsg-camp-bench-") as tmp:
        d = Path(tmp)
        if args.timeline:
            timeline(d, args.runs, args.duration)
            return
        f48 = d / "t48.toml"
        f48.write_text(FILE.format(runs=48, duration=0.3), encoding="utf-8")
        rates = sorted(campaign.run_campaign(f48, d / f"t48_{i}", workers=1, plots=False)
                       .summary["instance_steps_per_s"] for i in range(args.repeats))
        print(f"48 runs x 0.3 model time, 1 worker, {args.repeats} campaigns: median "
              f"{statistics.median(rates):,.0f} instance-steps/s (min {rates[0]:,.0f}, max {rates[-1]:,.0f})")
        f = d / "scale.toml"
        f.write_text(FILE.format(runs=args.runs, duration=args.duration), encoding="utf-8")
        from distributed import Client, LocalCluster

        walls: dict[str, list[float]] = {"pool1": [], "pool2": [], "dask": []}
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc, \
                Client(lc) as client:
            for r in range(args.rounds):
                for key in walls:
                    out = d / f"{key}_{r}"
                    s = (campaign.run_campaign(f, out, executor=client, plots=False) if key == "dask" else
                         campaign.run_campaign(f, out, workers=int(key[-1]), plots=False)).summary
                    walls[key].append(s["wall_s"])
                print(f"round {r + 1}: {args.runs} runs x {args.duration} model time, wall s: process pool 1 worker "
                      f"{walls['pool1'][-1]:.2f}, 2 workers {walls['pool2'][-1]:.2f}, Dask LocalCluster 2 workers "
                      f"{walls['dask'][-1]:.2f}; 2 workers / 1 worker "
                      f"{walls['pool1'][-1] / walls['pool2'][-1]:.2f}x, Dask / process pool "
                      f"{walls['dask'][-1] / walls['pool2'][-1]:.2f}x")
        steps = args.runs * round(args.duration / 1e-5)
        scale = [a / b for a, b in zip(walls["pool1"], walls["pool2"])]
        dask = [a / b for a, b in zip(walls["dask"], walls["pool2"])]
        print(f"median of {args.rounds} rounds: 1 worker {statistics.median(walls['pool1']):.2f} s "
              f"({steps / statistics.median(walls['pool1']):,.0f} instance-steps/s); "
              f"2 workers / 1 worker {statistics.median(scale):.2f}x; "
              f"Dask / process pool (2 workers) {statistics.median(dask):.2f}x")


if __name__ == "__main__":
    main()
