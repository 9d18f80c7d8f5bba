"""The DVD focus actuator in its locked loop: what the record determines
=======================================================================

Writes OUT/dvd_locked.csv (r, y, u: 52 920 samples at 88.2 kHz, PRBS ±1 µm at r, 0.02 µm noise on the lens position),
OUT/k_act_lens.toml (K_act as seen from the lens position) and OUT/dvd_actuator_prior.toml (the actuator model with a
datasheet prior f0 = 45 ± 0.9 Hz), then prints the Cramér–Rao identifiability of the record at the true θ (OUT is a
new temporary folder when not given).

The commands of docs/identification.md::

    python examples/dvd_identifiability.py OUT
    greybox identify data/dvd_focus_actuator.toml OUT/dvd_locked.csv --controller OUT/k_act_lens.toml
    greybox identify OUT/dvd_actuator_prior.toml OUT/dvd_locked.csv --controller OUT/k_act_lens.toml --algorithm oe \\
        --theta0 f0_hz=49.5 zeta=0.11 sens_mm_per_V=1.1
"""

import sys
import tempfile
from pathlib import Path

import numpy as np

from greybox.dvd.actuator import load_actuator
from greybox.dvd.identification import locked_loop_record
from greybox.fitting.identifiability import identifiability
from greybox.fitting.responses import output_error_information

ROOT = Path(__file__).resolve().parents[1]


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    source = ROOT / "data" / "dvd_focus_actuator.toml"
    model = load_actuator(source)
    rec = locked_loop_record(model)
    np.savetxt(out / "dvd_locked.csv", np.column_stack([rec.r, rec.y, rec.u]), delimiter=",", header="r,y,u",
               comments="", fmt="%.17g")
    K = rec.controller
    (out / "k_act_lens.toml").write_text(
        f"# {K.description}\n[controller]\nTs = {rec.Ts!r}\nR = {[float(v) for v in K.R]}\nS = {[float(v) for v in K.S]}\n")
    text = source.read_text().replace(
        'f0_hz = { value = 45.0, min = 10.0, max = 200.0,',
        'f0_hz = { value = 45.0, min = 10.0, max = 200.0, prior = { mean = 45.0, sigma = 0.9 },')
    (out / "dvd_actuator_prior.toml").write_text(text)
    info = output_error_information(model, model.parameters.theta(), {"r": rec.r, "y": rec.y}, (K.R, K.S))
    print(identifiability(info, model.parameters.theta(), model.parameters.free_names,
                          source="Cramér–Rao bound at the true θ").text())


if __name__ == "__main__":
    if len(sys.argv) > 1:
        main(Path(sys.argv[1]))
    else:
        folder = Path(tempfile.mkdtemp(prefix="dvd_identifiability_"))
        main(folder)
        print(f"files in {folder}")
