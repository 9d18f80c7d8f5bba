"""Batch S-curve fitting throughput: curves per second in this process, on a local process pool of 2, and on a Dask
LocalCluster of 1 and 2 workers (python benchmarks/bench_batch.py [--curves N]).

The same 300-point curves (the analytical model, one start) in every column; the baseline is the serial run in this
process, measured in the same run. On 2 cores, 2 workers can at best double it; Dask adds its scheduling and the
transfer of each file's bytes and results. Goal: 2 processes or 2 Dask workers ≥ 1.3× the serial rate.
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def make_curves(folder: Path, n: int) -> list[Path]:
    from greybox.dvd.optics import SCurveModel

    model = SCurveModel("analytical")
    dz = np.linspace(-25e-6, 25e-6, 300)
    paths = []
    for k in range(n):
        e = model.evaluate(dz) * (1 + 0.01 * k) + 0.005 * np.random.default_rng(k).standard_normal(dz.size)
        path = folder / f"c{k:03d}.csv"
        path.write_text("dz_um,e_F\n" + "\n".join(f"{a * 1e6:.5f},{b:.6f}" for a, b in zip(dz, e)))
        paths.append(path)
    return paths


def rate(paths, out: Path, executor=None, jobs=1) -> float:
    from greybox.dvd.batch import fit_files

    out.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    rows = fit_files(paths, out_dir=out, model="analytical", starts=1, executor=executor, jobs=jobs)
    elapsed = time.perf_counter() - t0
    assert all(r["status"] == "ok" for r in rows)
    return len(paths) / elapsed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--curves", type=int, default=96)
    args = parser.parse_args()
    print(__doc__.split("\n\n")[0])
    from distributed import Client, LocalCluster

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        paths = make_curves(folder, args.curves)
        rate(paths[:4], folder / "warm")  # compile caches, imports
        serial = rate(paths, folder / "serial")
        pool = rate(paths, folder / "pool", jobs=2)  # a fresh pool: its start-up is part of what a user pays
        rows = [("serial (this process)", serial), ("process pool, 2", pool)]
        for workers in (1, 2):
            with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as c, \
                    Client(c) as client:
                rate(paths[: 2 * workers], folder / f"warm{workers}", executor=client.get_executor())  # imports
                rows.append((f"Dask LocalCluster, {workers}", rate(paths, folder / f"dask{workers}",
                                                                     executor=client.get_executor())))
    print(f"{'runner':<26} {'curves/s':>9} {'ratio':>7}")
    for name, value in rows:
        print(f"{name:<26} {value:9.2f} {value / serial:7.2f}")
    best_two = max(pool, rows[-1][1]) / serial
    ok = best_two >= 1.3
    print(f"goal: 2 workers ≥ 1.3× serial — {'met' if ok else 'MISSED'} ({best_two:.2f}×)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
