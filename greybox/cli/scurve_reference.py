"""``greybox scurve-reference CONFIG.toml --out curve.csv``: an S-curve by scalar wave optics (greybox.dvd.wave)."""

from __future__ import annotations

import argparse

from .common import LazyProgress, add_outputs, guard, say

__all__ = ["register"]


def register(sub) -> None:
    """Add the ``scurve-reference`` subcommand."""
    p = sub.add_parser("scurve-reference", help="compute an S-curve by scalar wave optics (a reference for fit-scurve)",
                       description="The focus-error S-curve of a pick-up described by a TOML file ([optics]: the "
                       "S-curve model's parameters plus the beam's fill of the pupil, Zernike aberrations, the "
                       "quadrants' gap and the spot offset; [scan]: dz_min_um, dz_max_um, points, noise_mv, seed), "
                       "by the Collins integral of the returning field (greybox.dvd.wave). The CSV has dz_um, e_F "
                       "and sum (greybox fit-scurve reads it as it is); --json adds the four quadrants' powers.")
    p.add_argument("config", metavar="CONFIG.toml", help="reference configuration")
    p.add_argument("--out", required=True, metavar="FILE.csv", help="the curve as CSV ('-': standard output)")
    add_outputs(p, json_help="write the curve, the quadrant powers and the optics as JSON",
                plot_help="plot e_F and Σ against Δz")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Compute, print a summary, write the CSV (and JSON, plot)."""
    from greybox.dvd.wave import load_reference, reference_curve
    from greybox.outputs import commit_together, save_figure, write_json, write_rows

    guard([args.config], {"--out": args.out, "--json": args.json, "--plot": args.plot}, ["--plot"])
    config = load_reference(args.config)
    curve = reference_curve(config, progress=LazyProgress("Δz"))
    say(f"{args.config}: {curve.summary()}")
    with commit_together():  # every output or none
        write_rows(args.out, curve.rows(), ["dz_um", "e_F", "sum"])
        if args.json:
            write_json(args.json, curve.to_dict())
        if args.plot:
            save_figure(curve.plot(), args.plot)
    return 0
