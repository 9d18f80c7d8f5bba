"""The DVD case study from Python
===============================

The analogues of the seed's Figs. 3.4 (start-up FE trace), 4.2 (``|S_yp|``), 4.3 and 4.4 (e_F PSD at
f_rot = 15 and 33 Hz), a focus jump, the robustness over the actuator's uncertainty, the fair fight
against the best-tuned lead-lag, the radial loop (TE PSD, track capture, a 10-track jump, its own fair fight), and the
report docs/dvd_case_study.md with every number.

:func:`greybox.dvd.run_case_study` does the work (S-curve fit, K_act and K_RS3 designs, the nonlinear simulations);
this script writes what it returns, as ``greybox case-study dvd data/dvd_pickup.toml --out-dir docs/dvd_case_study
--report docs/dvd_case_study.md`` does. About 2 minutes on two cores.

Run from anywhere: python examples/dvd_focus_case_study.py [--config CFG] [--out-dir DIR] [--report REPORT.md]
"""

import argparse
import os
import time
from pathlib import Path

from greybox.dvd import run_case_study
from greybox.outputs import save_figure, write_json, write_text

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="data/dvd_pickup.toml")
    parser.add_argument("--out-dir", default="docs/dvd_case_study")
    parser.add_argument("--report", default="docs/dvd_case_study.md")
    args = parser.parse_args()
    os.chdir(ROOT)  # the paths above are relative to the project root, and so are those in the report
    t0 = time.perf_counter()
    study = run_case_study(args.config)
    out, report = Path(args.out_dir), Path(args.report)
    out.mkdir(parents=True, exist_ok=True)
    for name, fig in study.figures().items():
        save_figure(fig, out / name)
    study.elapsed_s = time.perf_counter() - t0
    write_json(out / "case_study.json", study.to_dict())
    write_text(report, study.markdown(figure_dir=os.path.relpath(out, report.parent)))
    print(study.text())
    print(f"case study written to {out} and {report} in {study.elapsed_s:.1f} s")
