"""Track jumps of the DVD radial loop over the disc's phase
=========================================================

Does every jump land on its target track?

For each rotation frequency and jump size, the jump command is given at 12 evenly spaced angles of one revolution
(the eccentricity's velocity and acceleration differ at each), with K_act and its capture controller, the
eccentricity feedforward on, and the configured detector and actuator (data/dvd_pickup.toml). Prints, per case, how
many of the 12 jumps re-locked on the target and the range of jump times. About 5 s (K_act; K_RS3 adds its design, 2 s).

Run from anywhere: python examples/radial_jump_sweep.py [--config CFG] [--controller standard|designed]
"""

import argparse
from pathlib import Path

import numpy as np

from greybox.dvd.case_study import setup
from greybox.dvd.procedures import run_track_jump
from greybox.dvd.radial_loop import RadialSequence

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "data" / "dvd_pickup.toml"))
    parser.add_argument("--controller", choices=("standard", "designed"), default="standard")
    args = parser.parse_args()
    radial = setup(args.config, "radial", procedure="track-jump" if args.controller == "standard" else "radial-psd")
    main = radial.standard.controller if args.controller == "standard" else radial.chosen
    cfg = radial.config
    print(f"{main.name}: {radial.describe()}")
    print("f_rot (Hz)  tracks  landed on target  jump time (ms)")
    failures = 0
    for f_rot in cfg["psd"]["f_rot_hz"]:
        disc = cfg.disc(f_rot_hz=f_rot)
        for tracks in (1, 3, -10, 50, -200):
            ok, times = 0, []
            for at in 0.08 + np.arange(12) / (12 * f_rot):
                r = run_track_jump(radial.loop, main=main, capture=radial.standard.capture, disc=disc,
                                   sequence=RadialSequence(), tracks=tracks, kick_V=cfg["radial.jump"]["kick_V"],
                                   jump_at_s=float(at), duration_s=float(at) + 0.03)
                ok += r.relocked
                times += [r.jump_time_s * 1e3] if r.relocked else []
            failures += 12 - ok
            span = f"{min(times):.2f}–{max(times):.2f}" if times else "—"
            print(f"{f_rot:10g}  {tracks:6d}  {ok:6d} of 12      {span}")
    raise SystemExit(1 if failures else 0)
