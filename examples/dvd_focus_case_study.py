"""The DVD focus-loop case study as one command: the analogues of the seed's Figs. 3.4 (start-up FE trace), 4.2
(|S_yp|), 4.3 and 4.4 (e_F PSD at f_rot = 15 and 33 Hz), a focus jump, the robustness over the actuator's
uncertainty, and the short report docs/dvd_case_study.md with every number.

It runs ``greybox case-study dvd data/dvd_focus.toml --out-dir docs/dvd_case_study --report docs/dvd_case_study.md``
(the CLI is the one place that joins the S-curve fit, the designs and the simulation). About 10 s on two cores.

Run from the project root: python examples/dvd_focus_case_study.py [--out-dir DIR] [--report REPORT.md]
"""

import argparse
import os
import sys
from pathlib import Path

from greybox.cli import main

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="data/dvd_focus.toml")
    parser.add_argument("--out-dir", default="docs/dvd_case_study")
    parser.add_argument("--report", default="docs/dvd_case_study.md")
    args = parser.parse_args()
    os.chdir(ROOT)  # the paths above are relative to the project root, and so are those in the report
    sys.exit(main(["case-study", "dvd", args.config, "--out-dir", args.out_dir, "--report", args.report]))
