"""fit_files with a caller's executor, progress reports, and the summary CSV."""

import csv
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from greybox.dvd.batch import collect_inputs, fit_files, summary_csv
from greybox.dvd.optics import SCurveModel


def test_swappable_executor_progress_and_summary(tmp_path):
    dz = np.linspace(-20, 20, 120)
    e = SCurveModel("analytical").evaluate(dz * 1e-6)
    for k in range(3):
        (tmp_path / f"u{k}.csv").write_text("dz_um,e_F\n" + "\n".join(f"{z},{v + 0.01 * k}" for z, v in zip(dz, e)))
    (tmp_path / "broken.csv").write_text("nothing here\n")
    out = tmp_path / "out"
    out.mkdir()
    seen = []
    with ThreadPoolExecutor(max_workers=2) as pool:
        rows = fit_files(collect_inputs([str(tmp_path)]), out_dir=out, model="analytical", starts=1, executor=pool,
                         progress=lambda done, total, row: seen.append((done, total)))
        assert not pool._shutdown  # the caller's executor is left running
    assert sorted(seen) == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert [r["status"] for r in rows] == ["input error", "ok", "ok", "ok"]  # sorted file order: broken, u0, u1, u2
    offsets = [r["offset"] for r in rows[1:]]
    np.testing.assert_allclose(offsets, [0.0, 0.01, 0.02], atol=1e-6)
    summary_csv(rows, out / "summary.csv")
    back = list(csv.DictReader((out / "summary.csv").open()))
    assert [r["file"] for r in back] == [r["file"] for r in rows]
    assert "astigmatism_mm" in back[1]
