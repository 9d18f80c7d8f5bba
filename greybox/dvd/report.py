"""The Markdown report of the DVD case study (focus and radial loops), written from the numbers of one run."""

from __future__ import annotations

import math

__all__ = ["case_study_markdown"]



def _main_on(result: dict, digits: int) -> str:
    """"; main controller on after X ms" from a start-up's or jump's JSON (empty for JSON without it)."""
    main = result.get("main_on_s")
    return "" if main is None else f"; the main controller took over (mode `locked`) at {main * 1e3:.{digits}f} ms"

def _fmt(v, spec=".3f", none="—"):
    return none if v is None else format(v, spec)


def _worse_margins(m: dict, best: dict) -> list[str]:
    """The margins (nominal and worst over the grid) where ``m`` is below ``best``, as text."""
    out = []
    for scope in ("nominal", "worst"):
        for key, unit, fmt in (("modulus", "", ".3f"), ("gain_db", " dB", ".2f"), ("phase_deg", "°", ".1f"),
                               ("delay_s", " µs", ".1f")):
            a, b = m[scope][key], best[scope][key]
            if a is not None and b is not None and a < b * (1 - 1e-6):
                scale = 1e6 if key == "delay_s" else 1
                out.append(f"{scope} {key.split('_')[0]} {format(a * scale, fmt)}{unit} < {format(b * scale, fmt)}{unit}")
    return out


def _fair_fight(ff: dict, signal: str) -> list[str]:
    """The fair-fight section: constraints, the controllers' table, per-harmonic table and the verdict."""
    c, gs = ff["constraints"], ff["grid_search"]
    byname = {x["name"]: x for x in ff["controllers"]}
    best_tau = byname["K_act_best"]["worst_db"]
    # the reference K_act is the rule's tuning, not optimised: say so when it misses a constraint the others meet
    short = [f"{x['name']} (the rule's tuning, shown as it is: nominal ΔM {x['nominal']['modulus']:.3f}, worst "
             f"{x['worst']['modulus']:.3f})" for x in ff["controllers"]
             if x["nominal"]["modulus"] < c["modulus_min"] or x["worst"]["modulus"] < c["box_modulus_min"]]
    who = "Every controller below" + (f" except {', '.join(short)}" if short else "")
    lines = [f"{who} is held to the same constraints, K_RS3's own: nominal modulus margin ≥ "
             f"{c['modulus_min']:g}, max |S_up| ≤ {c['sup_max_db']:.1f} dB, stable with modulus margin ≥ "
             f"{c['box_modulus_min']:g} on all {c['plants']} plants of the uncertainty grid (imposed on "
             f"{c['grid_points']} frequencies, checked on {c['check_points']} and by the closed-loop roots). "
             "The objective is the worst |S_yp| over the disc's harmonics relative to K_act (dB; the "
             f"{signal} PSD at a harmonic moves by the same amount). K_act_best is the standard lead-lag structure "
             "K(s + ω_i)/s·(1 + s/ω_z)/(1 + s/ω_p)·1/(1 + s/ω_f), Tustin, with its five parameters optimised by "
             f"IPOPT from the rule's tuning and from the best points of a global grid search "
             f"(each parameter × e^(−{gs['step']:g}, 0, +{gs['step']:g}) around the rule's: {gs['feasible']} of "
             f"{gs['points']} points stable with the margins and the |S_up| bound on every plant, the best at "
             f"{_fmt(gs['best_tau_db'], '+.2f')} dB), each parameter within e^±3 of the rule's "
             f"({ff['time_s']['K_act_best']:.0f} s; the starts run until two agree on the best: "
             f"{sum(1 for r in ff['starts'] if abs(r['tau_db'] - best_tau) < 0.01)} of {len(ff['starts'])} IPOPT runs "
             "end at the optimum kept); "
             "K_RS3 refined optimises R', S' of K_RS3's class from the Youla-and-reduction K_RS3 "
             f"({ff['time_s']['K_RS3_refined']:.1f} s; `greybox.control_design.fixed_order`). K_RS3 refined matched is the "
             "same program held, in addition, to K_act_best's own margins: its nominal modulus, gain, phase and "
             "delay margins on the nominal plant and its worst-case ones on every other plant, the gain, phase and "
             "delay margins exactly at their crossings, started from K_RS3 and from K_act_best "
             f"({ff['time_s']['K_RS3_refined_matched']:.1f} s). A Tustin lead-lag with an integrator and a roll-off "
             "is itself in K_RS3's class (real roots only), so the question is how much of the class each method "
             "finds.", "",
             "| controller | worst vs K_act (dB) | nominal ΔM / gain / phase / delay | worst ΔM / gain / phase / delay "
             "over the grid |", "|---|---|---|---|"]
    us = lambda v: _fmt(None if v is None else v * 1e6, ".1f")  # noqa: E731
    for x in ff["controllers"]:
        n, w = x["nominal"], x["worst"]
        lines.append(f"| {x['name']} | {x['worst_db']:+.2f} | {n['modulus']:.3f} / {_fmt(n['gain_db'], '.2f')} dB / "
                     f"{_fmt(n['phase_deg'], '.1f')}° / {us(n['delay_s'])} µs | {w['modulus']:.3f} / "
                     f"{_fmt(w['gain_db'], '.2f')} dB / {_fmt(w['phase_deg'], '.1f')}° / {us(w['delay_s'])} µs |")
    lines += ["", "| f (Hz) | " + " | ".join(x["name"] for x in ff["controllers"]) + " |",
              "|---|" + "---|" * len(ff["controllers"])]
    for k, f in enumerate(ff["harmonics_hz"]):
        lines.append(f"| {f:g} | " + " | ".join(f"{x['relative_db'][k]:+.2f}" for x in ff["controllers"]) + " |")
    if all("psd_db" in x for x in ff["controllers"]):
        lines += ["", f"The same controllers in the nonlinear loop ({signal} PSD at each harmonic in dB, Welch, the same "
                  "disc and noise for all; the last row is the largest error over the runs):", "",
                  "| f (Hz) | " + " | ".join(x["name"] for x in ff["controllers"]) + " |",
                  "|---|" + "---|" * len(ff["controllers"])]
        for k, f in enumerate(ff["harmonics_hz"]):
            lines.append(f"| {f:g} | " + " | ".join(f"{x['psd_db'][k]:.1f}" for x in ff["controllers"]) + " |")
        scale, unit = (1e3, "nm") if signal == "TE" else (1.0, "µm")
        lines.append(f"| max error ({unit}) | " + " | ".join(
            f"{x['max_abs_error_um'] * scale:.{2 if unit == 'nm' else 4}f}" + ("" if x["held"] else " (lost lock)")
            for x in ff["controllers"]) + " |")
    if {"K_act_best", "K_RS3", "K_RS3_refined"} <= set(byname):
        best = byname["K_act_best"]
        gap = lambda name: min(b - r for b, r in zip(best["relative_db"], byname[name]["relative_db"]))  # noqa: E731
        side = lambda g: f"{g:.2f} dB below" if g >= 0 else f"{-g:.2f} dB above"  # noqa: E731
        lines += ["", f"The refinement adds {ff['refinement_db']:.2f} dB at the worst harmonic. At its worst "
                  f"harmonic against K_act_best, K_RS3 as designed is {side(gap('K_RS3'))} it and K_RS3 refined "
                  f"{side(gap('K_RS3_refined'))}, with "
                  + ("; ".join(_worse_margins(byname["K_RS3_refined"], best)) or "no margin below K_act_best's")
                  + "."]
        if "K_RS3_refined_matched" in byname:
            m = byname["K_RS3_refined_matched"]
            worse = _worse_margins(m, best)
            g = gap("K_RS3_refined_matched")
            met = g >= 1.0 and not worse
            lines.append(f"Held to K_act_best's margins, the refinement is {side(g)} K_act_best at its worst harmonic"
                         + (f", with {'; '.join(worse)}" if worse else
                            ", with no margin below K_act_best's (nominal and worst case)") + ".")
            if ff.get("order_curve"):
                lines += [""] + _order_curve(ff, best)
            else:
                why = ([f"it misses by {1.0 - g:.2f} dB"] if g < 1.0 else []) + (
                    ["the margins above fall short"] if worse else [])
                verdict = "met." if met else "not met: " + " and ".join(why) + "."
                lines.append(f"**Goal (≥ 1 dB below K_act_best at every harmonic, no worse worst-case margins): "
                             f"{verdict}**")
    return lines


def _order_curve(ff: dict, best: dict, goal_db: float = 1.0) -> list[str]:
    """The matched refinement's order curve (table) and the goal's verdict computed from its rows."""
    curve = ff["order_curve"]
    us = lambda v: _fmt(None if v is None else v * 1e6, ".2f")  # noqa: E731
    lo, hi = curve[0]["order"], curve[-1]["order"]
    lines = [f"The same matched program at orders {lo} to {hi} (`greybox.dvd.order_fight`): R = (1 + q⁻¹)R', "
             "S = (1 − q⁻¹)S' with deg R' = deg S' = N − 1, S' monic; from order 4 on S' is held stable (its "
             "reflection coefficients are the variables), and each order starts from the previous one's optimum "
             "padded as R·(1 + c q⁻¹), S·(1 + c q⁻¹) (the same controller) with its coefficients perturbed by "
             + " / ".join(sorted({f"{r['perturbation']:.0e}" for r in curve if r.get("perturbation")}) or ["0"])
             + " relative, IPOPT kept within a box around that start; the padding itself is kept when the solve "
             "is not better, so the curve never gets worse with the order. Every row is checked on the fine grid "
             "and by the closed-loop roots of every plant "
             f"({ff['time_s'].get('order_curve', 0.0):.1f} s for orders {lo + 1} to {hi}).", "",
             "| order | worst harmonic vs K_act (dB, negative: better) | margin over K_act_best at the worst harmonic "
             "(dB, positive: better) | nominal ΔM / gain / phase / delay | worst ΔM / gain / phase / delay over the "
             "grid | feasible | the row's controller |", "|---|---|---|---|---|---|---|"]
    for r in curve:
        n, w = r["nominal"], r["worst"]
        kept = ("refined at this order" if r["from"].endswith("refined") else
                "the order below, padded and perturbed (no better solve)" if "rejected" in r["from"]
                else "the order below, padded (no better solve)" if "padded" in r["from"]
                else "K_RS3 refined matched (above)")
        lines.append(f"| {r['order']} | {r['tau_db']:+.3f} | {r['vs_best_db']:+.3f} | {n['modulus']:.4f} / "
                     f"{_fmt(n['gain_db'], '.3f')} dB / {_fmt(n['phase_deg'], '.2f')}° / {us(n['delay_s'])} µs | "
                     f"{w['modulus']:.4f} / {_fmt(w['gain_db'], '.3f')} dB / {_fmt(w['phase_deg'], '.2f')}° / "
                     f"{us(w['delay_s'])} µs | {'yes' if r['feasible'] else 'NO'} | {kept} |")
    bound = ff.get("lti_bound")
    if bound and bound.get("relaxed", {}).get("tau_db") is not None:
        top = min(r["tau_db"] for r in curve)
        lines += [""] + _bound_lines(bound, next(r for r in curve if r["tau_db"] <= top + 1e-6),
                                     len(ff["harmonics_hz"]))
    ok = [r for r in curve if r["feasible"] and not _worse_margins(r, best)]
    met = [r for r in ok if r["vs_best_db"] >= goal_db]
    head = (f"**Goal (≥ {goal_db:g} dB below K_act_best at every harmonic, no worse nominal or worst-case margins), "
            f"orders {lo} to {hi}: ")
    if met:
        r = met[0]
        lines += ["", head + f"met from order {r['order']}, {r['vs_best_db']:.2f} dB below K_act_best.**"]
    elif ok:
        top = max(r["vs_best_db"] for r in ok)
        r = next(r for r in ok if r["vs_best_db"] >= top - 1e-6)  # the lowest order at the best value
        lines += ["", head + f"not met: the best, order {r['order']}, is {r['vs_best_db']:.2f} dB below K_act_best "
                  f"at its worst harmonic and misses by {goal_db - r['vs_best_db']:.2f} dB.**"]
    else:
        lines += ["", head + "not met: no order keeps K_act_best's margins.**"]
    return lines


def _psd_tables(ctrls: dict, a: str, b: str, *, scale: float, unit: str, digits: int) -> tuple[list[str], bool]:
    """The PSD table at the harmonics (both controllers, their difference, the linear predictions) and the rms / max
    error table (× ``scale`` in ``unit``); and whether ``b`` is lower than ``a`` at every harmonic."""
    names = list(ctrls)
    lines = ["| f_rot | harmonic | f (Hz) | " + " | ".join(f"{n} (dB)" for n in names) + f" | {b} − {a} (dB) | "
             "linear prediction " + " / ".join(names) + " (dB) |", "|---|---|---|" + "---|" * (len(names) + 2)]
    all_lower = True
    for ca_, cb_ in zip(ctrls[a]["cases"], ctrls[b]["cases"]):
        for ha, hb in zip(ca_["harmonics"], cb_["harmonics"]):
            diff = hb["psd_db"] - ha["psd_db"]
            all_lower &= diff < 0
            lines.append(f"| {ca_['f_rot_hz']:g} Hz | {ha['harmonic']} | {ha['f_hz']:g} | {ha['psd_db']:.1f} | "
                         f"{hb['psd_db']:.1f} | {diff:+.1f} | {_fmt(ha['linear_prediction_db'], '.1f')} / "
                         f"{_fmt(hb['linear_prediction_db'], '.1f')} |")
    lines += ["", "| f_rot | " + " | ".join(f"{n} rms / max ({unit})" for n in names) + " |",
              "|---|" + "---|" * len(names)]
    for k, case in enumerate(ctrls[a]["cases"]):
        cells = [f"{ctrls[n]['cases'][k]['rms_error_um'] * scale:.{digits}f} / "
                 f"{ctrls[n]['cases'][k]['max_abs_error_um'] * scale:.{digits}f}" for n in names]
        lines.append(f"| {case['f_rot_hz']:g} Hz | " + " | ".join(cells) + " |")
    return lines, all_lower


def _radial(r: dict, fig) -> tuple[list[str], list[tuple[str, bool]]]:
    """The radial loop's section and its checks."""
    act, psd = r["actuator"], r["psd"]
    ctrls = {c["name"]: c for c in psd["controllers"]}
    names = list(ctrls)
    a, b = names[0], names[-1]
    tol = r["tracking_tolerance_um"]
    ecc = ", ".join(f"{100 * c:g} %" for c in r["eccentricity_harmonics"][1:])
    lines = ["", "## The radial (tracking) loop", "",
             f"- **Actuator** (`data/dvd_radial_actuator.toml`, the two-axis actuator's tracking coil): f0 = "
             f"{act['f0_hz']:g} Hz, ζ = {act['zeta']:g}, {act['sens_mm_per_V']:g} mm/V, R = {act['R_ohm']:g} Ω, "
             f"L = {act['L_uH']:g} µH; the same fs, delay, DAC and uncertainty box as focus.",
             f"- **Push-pull tracking error** TE = A sin(2π δ/p), p = {r['track_pitch_um']:g} µm (DVD), A = "
             f"{r['te_amplitude_V']:g} V: slope {r['slope_V_per_um']:.3f} V/µm at a track centre, linear only "
             "near it, a stable zero every p and an unstable one half-way; beyond ±p/2 the spot slips a track. The "
             "on-track signal 1 + m cos(2π δ/p) (the RF ripple) tells the two zeros apart. White TE noise "
             f"{r['te_noise_rms_V']:g} V rms.",
             f"- **Disc**: eccentricity {r['eccentricity_um']:g} µm peak at f_rot with harmonics 2–4 at {ecc} of "
             "the fundamental (an assumption: the spiral's offset from the spindle is once per revolution).",
             f"- **Tracking accuracy** ±{tol * 1e3:g} nm (the DVD requirement on the tracking error).",
             "- **Controllers**: the focus chain as is, on the radial plant q⁻ᵈ k_TE B/A (`[radial.standard]`, "
             "`[radial.designed]`): " + f"{ctrls[a]['description']}; {ctrls[b]['description']}.", "",
             "| | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for label, cell in (("modulus margin", lambda c: f"{c['margins']['modulus']:.3f}"),
                        ("phase margin", lambda c: f"{c['margins']['phase_deg']:.1f}°"),
                        ("gain margin", lambda c: f"{c['margins']['gain_db']:.1f} dB"),
                        ("delay margin", lambda c: f"{c['margins']['delay_s'] * 1e6:.1f} µs")):
        lines.append(f"| {label} | " + " | ".join(cell(ctrls[n]) for n in names) + " |")
    tables, lower = _psd_tables(ctrls, a, b, scale=1e3, unit="nm", digits=2)
    lines += ["", "TE PSD of the nonlinear loop with the eccentric disc (Welch, as for focus):", "", *tables]
    rob = psd["robustness"]
    lines += ["", f"Over the {rob['n_plants']} plants of the uncertainty box: " + "; ".join(
        f"{x['name']} {'all stable' if x['all_stable'] else 'UNSTABLE somewhere'}, min modulus margin "
        f"{x['min_modulus']:.3f}, worst |S_yp| at the harmonics "
        f"{max(h['worst_db'] for h in x['performance']):.1f} dB" for x in rob["controllers"]) + ".",
              "", f"![radial |S_yp| and TE PSD]({fig('fig_radial_psd.png')})"]
    if r.get("fair_fight"):
        lines += ["", "### The radial fair fight", ""] + _fair_fight(r["fair_fight"], "TE")
    cap, jump = r["capture"], r["jump"]
    st = cap["settings"]
    lines += ["", "### Track capture and multi-track jump", "",
              f"- **Capture** ({cap['controller']}, f_rot {st['f_rot_hz']:g} Hz, eccentricity "
              f"{st['eccentricity_um']:g} µm): the loop is open and the lens at rest while the tracks pass; it closes "
              "at an on-track TE zero crossing (a comparator with hysteresis) once the last half-track took long "
              f"enough for a crossing speed ≤ {st['max_crossing_speed_um_per_s'] / 1e3:g} mm/s. "
              + (f"Closed at {cap['close_time_s'] * 1e3:.2f} ms at {cap['crossing_speed_um_per_s'] / 1e3:.2f} mm/s, "
                 f"{cap['slipped_tracks']} track(s) slipped, locked within ±{st['lock_tolerance_um'] * 1e3:g} nm at "
                 f"{cap['lock_time_s'] * 1e3:.2f} ms; tracking error rms {cap['residual_rms_um'] * 1e3:.2f} nm, max "
                 f"{cap['max_abs_error_um'] * 1e3:.2f} nm." if cap["locked"] else f"NOT locked: {cap['failure']}"),
              f"- **{jump['tracks']}-track jump** ({jump['controller']}): the actuator is driven by the eccentricity "
              "table (the locked loop's output over the revolution before, replayed by angle) and holds its spring "
              "at the counted distance; a kick to half-way (counted on TE zero crossings) or to the speed limit, a "
              "speed-held coast, a brake stopping it on the target (its length and strength from the half-way "
              "instant, delay removed), then the capture controller. "
              + (f"Re-locked on track {jump['landed']:+d} in {jump['jump_time_s'] * 1e3:.2f} ms after the command (the "
                 "loop closed on the target track within the tolerance of its centre to the end, the figure's dashed "
                 "red line; the sequencer's mode turns `locked`, the main controller on, later: dash-dotted green; kick "
                 f"{jump['kick_samples']}, coast {jump['coast_samples']}, brake {jump['brake_samples']} samples at "
                 f"{abs(jump['kick_V']):g} V); tracking error after it rms {jump['residual_rms_um'] * 1e3:.2f} nm."
                 if jump["relocked"] else f"NOT re-locked: {jump['failure']}"),
              "", f"![track capture]({fig('fig_radial_capture.png')})", "",
              f"![track jump]({fig('fig_radial_jump.png')})"]
    checks = [(f"radial {b} has a lower TE PSD than {a} at f_rot and harmonics 2–4, for every f_rot", lower),
              (f"radial {a} and {b} keep the tracking error within ±{tol * 1e3:g} nm",
               all(c["within_tracking_tolerance"] for c in psd["controllers"])),
              (f"radial {b} stable over the whole uncertainty set",
               next(x for x in rob["controllers"] if x["name"] == b)["all_stable"]),
              ("the track capture locks without a slip", cap["locked"] and cap["slipped_tracks"] == 0),
              (f"the {jump['tracks']}-track jump lands on its target", jump["relocked"])]
    return lines, checks


def case_study_markdown(data: dict, *, figure_dir: str = ".") -> str:
    """The report of the case study (``docs/dvd_case_study.md``), written from the numbers in ``data``.

    Parameters
    ----------
    data : dict
        The JSON of the case study (:meth:`greybox.dvd.case_study.CaseStudy.to_dict`).
    figure_dir : str
        The figures' folder relative to the report.

    Returns
    -------
    str
        Markdown text.
    """
    rs = data["designed"]
    psd = data["psd"]
    ctrls = {c["name"]: c for c in psd["controllers"]}
    names = list(ctrls)
    a, b = names[0], names[-1]
    act = data["actuator"]
    fig = lambda name: name if figure_dir in ("", ".") else f"{figure_dir}/{name}"  # noqa: E731
    lines = [
        "# DVD focus and radial loops: designed K_RS3 against the standard K_act",
        "",
        f"Generated by `greybox case-study dvd {data['config']}` in {data['elapsed_s']:.0f} s. Every number below is read "
        "from that run (`case_study.json` holds them all); the assumptions behind the set-up are stated where they "
        "enter.",
        "",
        "## Set-up",
        "",
        f"- **Actuator** (`data/dvd_focus_actuator.toml`): f0 = {act['f0_hz']:g} Hz, ζ = {act['zeta']:g}, "
        f"{act['sens_mm_per_V']:g} mm/V, coil R = {act['R_ohm']:g} Ω, L = {act['L_uH']:g} µH (electrical pole "
        f"{act['R_ohm'] / (2 * math.pi * act['L_uH'] * 1e-6) / 1e3:.0f} kHz)."
        + (" Mid-range of the typical DVD values (40–60 Hz, 0.05–0.2, 0.5–1.5 mm/V), so the uncertainty box around "
           "it spans most of the typical range." if 40 <= act["f0_hz"] <= 60 and 0.05 <= act["zeta"] <= 0.2
           and 0.5 <= act["sens_mm_per_V"] <= 1.5 else " (Outside the typical DVD ranges 40–60 Hz, 0.05–0.2, "
                                                     "0.5–1.5 mm/V.)"),
        f"- **Sampling** fs = {data['fs_hz'] / 1e3:g} kHz (twice the CD audio rate, usual in drive DSPs), with "
        f"{data['computation_delay']} sample of computation delay and a ZOH DAC. At a 2 kHz crossover the ZOH and the "
        f"delay cost 1.5·360°·f_c/fs = {1.5 * 360 * 2000 / data['fs_hz']:.1f}° of phase; at 50 kHz they would cost 22°, "
        "at 20 kHz 54°, which a 40° phase margin cannot afford.",
        f"- **S-curve** {data['scurve']}; slope {data['slope_V_per_um']:.4f} V/µm at the zero crossing "
        f"({data['zero_crossing_um']:+.3f} µm). The simulated loop uses the nonlinear model, not its slope. The loop "
        "locks where e_F = 0, so the S-curve's electrical offset leaves a static defocus of "
        f"{abs(data['zero_crossing_um']):.3f} µm; drives null it by focus-offset calibration, and the residual errors "
        "below are measured from the lock point.",
        "- **Disc**: worst case z_d,max = 0.5 mm at f_rot = 15 and 33 Hz, harmonics 2–4 at 10 %, 5 %, 2.5 % of the "
        "fundamental (an assumption: run-out is dominated by the once-per-revolution warp), white FE noise.",
        f"- **Focus accuracy**: ±{psd['depth_of_focus_um']:g} µm (`[focus] depth_of_focus_um`, an assumed "
        "requirement). For reference, the optical (Rayleigh) depth of focus of a DVD pick-up is ±λ/(2 NA²) = "
        "±0.65/(2·0.6²) = ±0.90 µm; drives keep the residual focus error to a fraction of it. The DVD-ROM standard "
        "(ECMA-267) sets the drive's axial tracking-error limit; its value is not restated here.",
        "",
        "## Controllers",
        "",
        f"- **K_act** (standard): {ctrls[a]['description']}.",
        f"- **{b}** (designed): {ctrls[b]['description']}.",
    ]
    if rs:
        lines.append(f"  Youla solver {rs['solve_time_s']:.2f} s in all (clarabel), {rs['iterations']} "
                     f"iteration(s) on the Youla modulus margin; full order {rs['full_order']}; weighted-reduction "
                     f"stability measure {_fmt(rs['stability_measure'])} (< 1 guarantees closed-loop stability).")
    lines += ["", "| | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    rows = [("order (nR = nS)", lambda c: str(c["order"])),
            ("modulus margin", lambda c: f"{c['margins']['modulus']:.3f}"),
            ("phase margin", lambda c: f"{c['margins']['phase_deg']:.1f}°"),
            ("gain margin", lambda c: f"{c['margins']['gain_db']:.1f} dB"),
            ("delay margin", lambda c: f"{c['margins']['delay_s'] * 1e6:.1f} µs"),
            ("crossover", lambda c: ", ".join(f"{f:.0f}" for f in c["margins"]["gain_crossovers_hz"]) + " Hz")]
    for label, cell in rows:
        lines.append(f"| {label} | " + " | ".join(cell(ctrls[n]) for n in names) + " |")
    lines += ["", f"![|S_yp|]({fig('fig_4_2_syp.png')})", "", f"![|S_up|]({fig('fig_sup.png')})", "",
              "## e_F PSD with the worst-case disc (Figs. 4.3, 4.4)", ""]
    tables, all_lower = _psd_tables(ctrls, a, b, scale=1.0, unit="µm", digits=4)
    lines += tables
    for k, case in enumerate(ctrls[a]["cases"]):
        name = f"fig_4_{3 + k}_psd_{case['f_rot_hz']:g}hz.png"
        lines.append(f"\n![PSD at {case['f_rot_hz']:g} Hz]({fig(name)})")
    if data.get("fair_fight"):
        lines += ["", "## The fair fight: the best lead-lag against the best RS3", ""] + _fair_fight(data["fair_fight"],
                                                                                                "e_F")
    meas = data.get("measured_syp") or []
    if meas:
        m0 = meas[0]
        lines += ["", "## |S_yp| measured on the running loop", "",
                  "As a drive engineer measures it: a disturbance is added to the disc's vertical position while the "
                  f"nonlinear loop runs locked ({m0['duration_s']:g} s, FE noise on; white noise of {m0['rms_um']:g} "
                  f"µm rms plus {m0['low_rms_um']:g} µm rms low-passed at {m0['low_corner_hz']:g} Hz, third order, so "
                  "that the rejected low band stands above the noise), and H = P_pe/P_pp from Welch cross-spectra of "
                  "the disturbance and e_F (divided by the S-curve's slope) is compared with the model's S_yp where "
                  "the coherence exceeds 0.9 (`greybox.dvd.study.measured_syp`).", "",
                  "| controller | coherent bins | band (Hz) | max / median \\|measured − model\\| (dB) | max defocus (µm) |",
                  "|---|---|---|---|---|"]
        for m in meas:
            band = "—" if m["band_hz"] is None else f"{m['band_hz'][0]:.0f}–{m['band_hz'][1]:.0f}"
            lines.append(f"| {m['controller']} | {m['bins']} of {m['of_bins']} | {band} | "
                         f"{_fmt(m['max_abs_error_db'], '.2f')} / {_fmt(m['median_abs_error_db'], '.3f')} | "
                         f"{m['max_abs_defocus_um']:.2f} |")
        lines.append(f"\n![measured S_yp]({fig('fig_4_2_measured_syp.png')})")
    rob = data["robustness"]
    lines += ["", "## Robustness over the actuator's uncertainty", "",
              f"{rob['n_plants']} plants: a grid of {rob['points_per_parameter']} values per parameter over "
              + ", ".join(f"{k} ±{v[1] * 100:g} %" for k, v in rob["ranges"].items()) + ".", "",
              "| | all stable | min modulus margin | min phase margin | min gain margin | worst modulus at |",
              "|---|---|---|---|---|---|"]
    for r in rob["controllers"]:
        theta = ", ".join(f"{k} = {v:.3g}" for k, v in r["worst_modulus_theta"].items())
        lines.append(f"| {r['name']} | {'yes' if r['all_stable'] else 'NO'} | {r['min_modulus']:.3f} | "
                     f"{_fmt(r['min_phase_deg'], '.1f')}° | {_fmt(r['min_gain_db'], '.1f')} dB | {theta} |")
    perf = [r for r in rob["controllers"] if r.get("performance")]
    if perf:
        lines += ["", "### Robust performance", "",
                  "|S_yp| of the linearised loop at each harmonic on the nominal plant and at worst over the "
                  f"{rob['n_plants']} plants (dB; the e_F PSD at a harmonic moves by the same amount):", "",
                  "| f (Hz) | " + " | ".join(f"{r['name']} nominal | {r['name']} worst" for r in perf) + " |",
                  "|---|" + "---|---|" * len(perf)]
        for k, h in enumerate(perf[0]["performance"]):
            cells = " | ".join(f"{r['performance'][k]['nominal_db']:.1f} | {r['performance'][k]['worst_db']:.1f}"
                               for r in perf)
            lines.append(f"| {h['f_hz']:g} | {cells} |")
        if len(perf) == 2:
            gaps = [a["worst_db"] - b["worst_db"] for a, b in zip(perf[0]["performance"], perf[1]["performance"])]
            lines += ["", f"At worst over the box {perf[1]['name']} is {min(gaps):.1f} to {max(gaps):.1f} dB below "
                      f"{perf[0]['name']} at the harmonics."]
    fixed = data.get("fixed_point") or []
    if fixed:
        bits = fixed[0]["bits"]
        lines += ["", f"## On a {bits}-bit fixed-point DSP", "",
                  f"`greybox.control_design.quantisation` on each controller as `greybox codegen --numeric q15` writes it (e_F "
                  f"full scale {fixed[0]['e_full_scale_V']:g} V, u full scale the DAC's ±{fixed[0]['u_full_scale_V']:g} V;"
                  " one Q format per section, "
                  "64-bit accumulators, the integrator kept exact). \"implementable\": the coefficients fit, the "
                  "loop is stable on the nominal plant and on every plant of the uncertainty grid, and every nominal "
                  "margin stays within 5 % of the float design.", "",
                  "| controller | order | form | fits | stable on the grid | margins within 5 % | implementable | "
                  "shortest word (margins within 5 %) |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in fixed:
            ok = r["fits"] and r["stable_on_box"] and r["nominal_within_5_percent"]
            word = "—" if r["word_length"] is None else f"{r['word_length']} bits"
            lines.append(f"| {r['name']} | {r['order']} | {r['form']} | {'yes' if r['fits'] else 'no'} | "
                         f"{'yes' if r['stable_on_box'] else 'no'} | {'yes' if r['nominal_within_5_percent'] else 'no'}"
                         f" | {'**yes**' if ok else 'no'} | {word} |")
    su, nd, fr, fl, jp = (data[k] for k in ("startup", "startup_no_disc", "startup_fast_ramp",
                                             "startup_fast_ramp_linear_scurve", "jump"))
    lines += ["", "## Start-up (Fig. 3.4) and focus jump", "",
              f"- Nominal start-up ({su['controller']}, ramp {su['settings']['ramp_rate_V_per_s']:g} V/s): "
              + (f"locked (settled within ±{su['settings'].get('lock_tolerance_um', 1.0):g} µm, loop closed) "
                 f"{su['lock_time_s'] * 1e3:.2f} ms after the ramp started{_main_on(su, 2)}; residual rms "
                 f"{su['residual_rms_um']:.4f} µm, max {su['max_abs_error_um']:.4f} µm." if su["locked"]
                 else f"NOT locked: {su['failure']}"),
              f"- No disc: {'locked (wrong!)' if nd['locked'] else 'no lock'} — {nd['failure']}",
              f"- Ramp {fr['settings']['ramp_rate_V_per_s']:g} V/s (6 times faster): "
              f"{'locked' if fr['locked'] else 'no lock'} — {fr['failure']}",
              f"- The same fast ramp with the S-curve replaced by its slope (a linear gain): "
              f"{'locked' if fl['locked'] else 'no lock'}. The linear model cannot lose focus, so it cannot reproduce "
              "the overshoot: the nonlinearity decides the start-up.",
              f"- Focus jump of {jp['distance_um']:g} µm (kick {jp['kick_V']:g} V for {jp['kick_s'] * 1e3:.3f} ms, brake "
              f"{jp['brake_s'] * 1e3:.3f} ms): "
              + (f"re-locked (settled within ±{jp.get('tolerance_um', 1.0):g} µm of layer 1, loop closed) "
                 f"{jp['jump_time_s'] * 1e3:.2f} ms after the jump command{_main_on(jp, 2)}."
                 if jp["relocked"] else f"NOT re-locked: {jp['failure']}"),
              "- One definition of the lock time for the text and the traces: the first sample from which the loop is "
              "closed (capture or main controller) and the defocus stays within the tolerance to the end; the "
              "traces mark it (dashed red), and the later moment the sequencer's mode turns `locked` (main "
              "controller and integrator on, dash-dotted green).",
              "", f"![start-up]({fig('fig_3_4_startup.png')})", "", f"![fast ramp]({fig('fig_3_4_startup_fast_ramp.png')})",
              "", f"![jump]({fig('fig_jump.png')})"]
    radial_checks = []
    if data.get("radial"):
        radial_lines, radial_checks = _radial(data["radial"], fig)
        lines += radial_lines
    lines += ["", "## Checks behind the claims", ""]
    b_rob = next(r for r in rob["controllers"] if r["name"] == b)
    checks = [
        (f"{b} has a lower e_F PSD than {a} at f_rot and harmonics 2–4, for every f_rot", all_lower),
        (f"{b} modulus margin ≥ 0.5 ({ctrls[b]['margins']['modulus']:.3f})", ctrls[b]["margins"]["modulus"] >= 0.5),
        (f"{b} stable over the whole uncertainty set", b_rob["all_stable"]),
        ("start-up locks on the nominal system", su["locked"]),
        ("no lock without a disc", not nd["locked"]),
        ("the linear-gain S-curve locks where the nonlinear one overshoots", fl["locked"] and bool(fr["attempts"]) and
         any(x["outcome"] != "held" for x in fr["attempts"])),
        *radial_checks,
        (f"the case study runs in under 2 minutes ({data['elapsed_s']:.0f} s)", data["elapsed_s"] < 120),
    ]
    lines += [f"- [{'x' if ok else ' '}] {text}" for text, ok in checks]
    return "\n".join(lines) + "\n"


def _bound_lines(bound: dict, best_row: dict, harmonics: int) -> list[str]:
    """The LTI bound of the matched problem's convex relaxation next to the curve's best order."""
    relaxed, discs = bound["relaxed"], bound.get("with_discs", {})
    values = lambda b: " and ".join(f"{v:+.1f} dB at M = {k}" for k, v in b["by_order_db"].items())  # noqa: E731
    M = max(int(k) for k in relaxed["by_order_db"])
    top = relaxed["by_order_db"][str(M)]
    moving = relaxed["converged_db"] > 1.0
    text = ("The LTI bound (`greybox.control_design.lti_bound`): every stable Youla parameter around the matched "
            f"controller in a Laguerre basis (pole {bound['pole']:g}), the fixed parts 1 + q⁻¹ and 1 − q⁻¹ kept, on "
            "the nominal plant alone (the objective is there only). Held to the nominal modulus margin and the "
            "|S_up| bound only, a relaxation of the matched problem (no controller that meets it does better), the "
            f"worst harmonic vs K_act reaches {values(relaxed)}")
    if discs.get("tau_db") is not None:
        text += (f"; with the gain and phase margins as an exclusion disc and the delay margin as its |S_yr| template "
                 f"as well (conservative sets), {values(discs)}")
    text += (f". Order {best_row['order']} reaches {best_row['tau_db']:+.2f} dB of the bound's {top:+.1f} dB at "
             f"M = {M}")
    if moving:
        text += (f", and the bound has not converged (it fell {relaxed['converged_db']:.1f} dB from M = {M // 2} to "
                 f"M = {M}): the objective is |S_yp| at {harmonics} single frequencies, which an LTI controller "
                 "of high enough order can notch (an internal model of each harmonic) without giving up these "
                 "margins, so the bound keeps falling with the basis and gives no finite number to measure the "
                 "fixed orders against; the curve measures the fixed-order classes only.")
    else:
        text += "."
    return [text]
