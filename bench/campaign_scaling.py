"""Campaign throughput and scaling (docs/performance.md, "Campaigns"): not a test, a measurement.

    .venv/bin/python bench/campaign_scaling.py [--runs 1000] [--duration 0.02]

1. throughput per core: a 48-run campaign of 0.3 model time (paper_case1, 4 RK4 substeps) on one worker,
   5 times (median, min, max);
2. scaling: a --runs campaign of --duration on the own process pool with 1 and 2 workers, and on a Dask
   LocalCluster of 2 single-thread worker processes (cluster start-up excluded: wall_s of summary.json is
   measured from the first submit).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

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


def main() -> None:
    """Run the measurements and print one line each."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=0.02)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="tsg-camp-bench-") as tmp:
        d = Path(tmp)
        f48 = d / "t48.toml"
        f48.write_text(FILE.format(runs=48, duration=0.3), encoding="utf-8")
        # a 0.2 s campaign: one run says little on a shared machine, the median of 5 more
        rates = sorted(campaign.run_campaign(f48, d / f"t48_{i}", workers=1, plots=False)
                       .summary["instance_steps_per_s"] for i in range(5))
        print(f"48 runs x 0.3 model time, 1 worker, 5 campaigns: median {rates[2]:,.0f} instance-steps/s "
              f"(min {rates[0]:,.0f}, max {rates[-1]:,.0f})")
        f = d / "scale.toml"
        f.write_text(FILE.format(runs=args.runs, duration=args.duration), encoding="utf-8")
        walls = {}
        for w in (1, 2):
            s = campaign.run_campaign(f, d / f"pool{w}", workers=w, plots=False).summary
            walls[f"pool{w}"] = s["wall_s"]
            print(f"{args.runs} runs x {args.duration} model time, process pool, {w} worker(s): {s['wall_s']:.2f} s, "
                  f"{s['instance_steps_per_s']:,.0f} instance-steps/s")
        from distributed import Client, LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc, \
                Client(lc) as client:
            s = campaign.run_campaign(f, d / "dask", executor=client, plots=False).summary
        walls["dask"] = s["wall_s"]
        print(f"{args.runs} runs x {args.duration} model time, Dask LocalCluster, 2 workers: {s['wall_s']:.2f} s, "
              f"{s['instance_steps_per_s']:,.0f} instance-steps/s")
        print(f"2 workers / 1 worker: {walls['pool1'] / walls['pool2']:.2f}x; "
              f"Dask / process pool (2 workers): {walls['dask'] / walls['pool2']:.2f}x")


if __name__ == "__main__":
    main()
