"""DVD pick-up configuration files (TOML) → a validated :class:`PickupConfig`.

One file configures the pick-up's two loops. The sections both loops share stay at the top level: ``[sampling]``
(one DSP samples both loops: fs and the computation delay), ``[disc]`` (the focus loop rejects its run-out, the radial
loop its eccentricity), ``[psd]`` (the PSD study of either loop) and ``[robustness]`` (the relative uncertainty box of
either actuator). Each loop has its own section and subsections: ``[focus]`` (actuator, DAC limit, depth of focus)
with ``[focus.scurve]``, ``[focus.standard]``, ``[focus.designed]``, ``[focus.startup]`` and ``[focus.jump]``;
``[radial]`` (actuator, push-pull detector, DAC limit, tracking tolerance) with ``[radial.standard]``,
``[radial.designed]``, ``[radial.capture]`` and ``[radial.jump]``. The old focus-named layout (``data/dvd_focus.toml``:
unprefixed focus sections, ``[radial_*]`` and ``[track_*]``) is refused naming the sections that replace its own.

Every section and key is optional except ``[focus] actuator`` and the S-curve source; defaults are the values of
``data/dvd_pickup.toml``, which documents each key. Unknown keys, wrong types, out-of-range values and missing files
are :class:`~greybox.errors.InputError`\\ s naming the file and the key. The S-curve is either measured data to fit
(``[focus.scurve] csv``, fitted by the caller with :mod:`fitting`) or given parameters (``[focus.scurve]
parameters``).

Physical values are also held to the ranges of :data:`RANGES` (section → key → (low, high)), wide bounds around any
optical drive (a DVD spins below 170 Hz, ±0.3 mm axial run-out and ±50 µm eccentricity are its worst case): a value
outside them is a typing error, not a drive, and is refused naming the key and the accepted range. A fade-in
(``fade_s``) must also be shorter than its run (``duration_s``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from greybox.errors import InputError
from greybox.inputs import read_toml
from greybox.limits import (
    MAX_COEFFICIENTS,
    MAX_DELAY,
    MAX_MULTIPLICITY,
    MAX_PLANTS,
    MAX_SIMULATION_SAMPLES,
    MAX_YOULA_ORDER,
    check_cap,
    check_psd_work,
)
from greybox.validate import check_keys, flag, real, table

from .disc import Disc
from .focus_loop import Sequence
from .loop_engine import segment_length
from .radial_loop import MAX_TRACKS

__all__ = ["PickupConfig", "load_pickup_config", "pickup_config_from_dict", "SCHEMA", "RANGES", "SUBSECTIONS",
           "OLD_SECTIONS"]

# section → key → (default, kind); kinds: pos, nonneg, num, int, frac, str, bool, list (of numbers), pair, choice:a|b
SCHEMA: dict[str, dict[str, tuple]] = {
    # shared by both loops: one DSP samples them, they see the same disc, their PSD studies and uncertainty boxes
    # follow the same settings
    "sampling": {"fs_hz": (88200.0, "pos"), "computation_delay": (1, "int")},
    "disc": {"deviation_um": (500.0, "nonneg"), "harmonics": ([1.0, 0.10, 0.05, 0.025], "list"),
             "noise_rms_V": (0.002, "nonneg"), "eccentricity_um": (50.0, "nonneg"), "layer_spacing_um": (55.0, "pos"),
             "reflectivity": ([1.0, 1.0], "pair"), "seed": (0, "int"),
             "eccentricity_harmonics": ([1.0, 0.05, 0.02, 0.01], "list")},
    "psd": {"f_rot_hz": ([15.0, 33.0], "list"), "duration_s": (1.0, "pos"), "settle_s": (0.1, "nonneg"),
            "fade_s": (0.05, "nonneg"), "segment_samples": (32768, "int")},
    "robustness": {"f0_hz": (0.2, "frac"), "zeta": (0.5, "frac"), "sens_mm_per_V": (0.3, "frac"), "points": (3, "int")},
    # the focus loop: voice coil, S-curve, its controllers and procedures
    "focus": {"actuator": (None, "str"), "actuator_theta": ({}, "table"), "dac_limit_V": (2.0, "pos"),
              "depth_of_focus_um": (0.2, "pos")},
    "focus.scurve": {"csv": (None, "str"), "dz_unit": (None, "str"), "model": ("gaussian", "choice:gaussian|analytical"),
                     "parameters": ({}, "table"), "evaluation": ("table", "choice:table|exact")},
    "focus.standard": {"crossover_hz": (2000.0, "pos"), "phase_margin_deg": (40.0, "pos"),
                       "integrator_ratio": (10.0, "pos"), "rolloff_ratio": (10.0, "pos")},
    "focus.designed": {"band_hz": ([12.0, 140.0], "pair"), "modulus_margin": (0.5, "frac"), "sup_max_db": (36.0, "num"),
                       "youla_order": (60, "int"), "order": (3, "int"), "fast_pole": (0.3, "frac"),
                       "robust_modulus_margin": (0.29, "nonneg"), "youla_method": ("cutting", "choice:cutting|dense")},
    "focus.startup": {"controller": ("designed", "choice:designed|standard"), "f_rot_hz": (5.0, "nonneg"),
                      "deviation_um": (100.0, "nonneg"), "focus_offset_um": (300.0, "num"),
                      "ramp_V": ([0.0, 0.6], "pair"), "ramp_rate_V_per_s": (10.0, "pos"),
                      "integrator_delay_s": (0.002, "nonneg"), "sigma_fraction": (0.3, "frac"),
                      "peak_fraction": (0.5, "frac"), "duration_s": (0.08, "pos"), "lock_tolerance_um": (1.0, "pos"),
                      "disc_present": (True, "bool")},
    "focus.jump": {"controller": ("designed", "choice:designed|standard"), "f_rot_hz": (15.0, "nonneg"),
                   "deviation_um": (500.0, "nonneg"), "distance_um": (55.0, "num"), "kick_V": (1.0, "pos"),
                   "jump_at_s": (0.03, "pos"), "duration_s": (0.05, "pos"), "fade_s": (0.02, "nonneg"),
                   "lock_tolerance_um": (1.0, "pos")},
    # the radial (tracking) loop: same actuator form, push-pull TE, the same design chain
    "radial": {"actuator": (None, "str"), "actuator_theta": ({}, "table"), "track_pitch_um": (0.74, "pos"),
               "te_amplitude_V": (0.5, "pos"), "on_track_modulation": (0.3, "frac"), "te_noise_rms_V": (0.005, "nonneg"),
               "dac_limit_V": (2.0, "pos"), "tracking_tolerance_um": (0.022, "pos")},
    "radial.standard": {"crossover_hz": (2000.0, "pos"), "phase_margin_deg": (40.0, "pos"),
                        "integrator_ratio": (10.0, "pos"), "rolloff_ratio": (10.0, "pos")},
    "radial.designed": {"band_hz": ([12.0, 140.0], "pair"), "modulus_margin": (0.5, "frac"), "sup_max_db": (14.0, "num"),
                        "youla_order": (60, "int"), "order": (3, "int"), "fast_pole": (0.3, "frac"),
                        "robust_modulus_margin": (0.29, "nonneg"),
                        "youla_method": ("cutting", "choice:cutting|dense")},
    "radial.capture": {"controller": ("designed", "choice:designed|standard"), "f_rot_hz": (15.0, "nonneg"),
                       "max_crossing_speed_um_per_s": (1000.0, "pos"), "integrator_delay_s": (0.002, "nonneg"),
                       "duration_s": (0.06, "pos"), "lock_tolerance_um": (0.05, "pos")},
    "radial.jump": {"controller": ("designed", "choice:designed|standard"), "f_rot_hz": (15.0, "nonneg"),
                    "tracks": (10, "num"), "kick_V": (0.5, "pos"), "jump_at_s": (0.08, "pos"),
                    "duration_s": (0.11, "pos"), "fade_s": (0.01, "nonneg"),
                    "max_crossing_speed_um_per_s": (1000.0, "pos"), "lock_tolerance_um": (0.05, "pos"),
                    "max_jump_speed_um_per_s": (8000.0, "pos"), "eccentricity_feedforward": (True, "bool")},
}

#: The subsections of a loop's section: ``[focus.scurve]`` is the table ``scurve`` inside ``[focus]``.
SUBSECTIONS = {"focus": ("scurve", "standard", "designed", "startup", "jump"),
               "radial": ("standard", "designed", "capture", "jump")}
#: The sections of the old focus-named layout (data/dvd_focus.toml), refused with the new names.
OLD_SECTIONS = {"loop": "[sampling] and [focus]", "scurve": "[focus.scurve]", "standard": "[focus.standard]",
                "designed": "[focus.designed]", "startup": "[focus.startup]", "jump": "[focus.jump]",
                "accuracy": "[focus] depth_of_focus_um", "radial_standard": "[radial.standard]",
                "radial_designed": "[radial.designed]", "track_capture": "[radial.capture]",
                "track_jump": "[radial.jump]"}

#: section → key → (low, high), inclusive: the physically meaningful range of a value (see the module docstring).
_ROTATION = (0.0, 250.0)  # Hz: 15 000 rpm, above any optical drive
_RUN_OUT = (0.0, 5000.0)  # µm: 5 mm, ten times a DVD's worst case
RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "sampling": {"fs_hz": (1000.0, 10e6)},
    "disc": {"deviation_um": _RUN_OUT, "eccentricity_um": (0.0, 1000.0), "layer_spacing_um": (1.0, 2000.0),
             "noise_rms_V": (0.0, 10.0)},
    "psd": {"duration_s": (1e-4, 1e5)},
    "focus": {"dac_limit_V": (1e-3, 1000.0)},
    "focus.startup": {"f_rot_hz": _ROTATION, "deviation_um": _RUN_OUT, "focus_offset_um": (-5000.0, 5000.0),
                      "ramp_rate_V_per_s": (1e-3, 1e6), "duration_s": (1e-4, 1e4)},
    "focus.jump": {"f_rot_hz": _ROTATION, "deviation_um": _RUN_OUT, "distance_um": (-2000.0, 2000.0),
                   "kick_V": (1e-6, 1000.0)},
    "radial": {"track_pitch_um": (0.1, 20.0), "te_amplitude_V": (1e-6, 1000.0), "te_noise_rms_V": (0.0, 10.0),
               "dac_limit_V": (1e-3, 1000.0), "tracking_tolerance_um": (1e-4, 100.0)},
    "radial.capture": {"f_rot_hz": _ROTATION, "max_crossing_speed_um_per_s": (1e-3, 1e7)},
    "radial.jump": {"f_rot_hz": _ROTATION, "kick_V": (1e-6, 1000.0), "max_crossing_speed_um_per_s": (1e-3, 1e7),
                    "max_jump_speed_um_per_s": (1e-3, 1e7)},
}


def _check_ranges(sections: dict, source: str) -> None:
    """Every value of :data:`RANGES` in its range, each fade-in shorter than its run; else InputError naming the key."""
    for section, keys in RANGES.items():
        for key, (low, high) in keys.items():
            value = sections[section][key]
            values = value if isinstance(value, list) else [value]
            if any(not low <= v <= high for v in values):
                raise InputError(f"{source}: [{section}] {key} = {value!r} is outside the accepted range [{low:g}, "
                                 f"{high:g}] (greybox.dvd.config.RANGES: the values of an optical drive)")
    for f in sections["psd"]["f_rot_hz"]:
        if not _ROTATION[0] <= f <= _ROTATION[1]:
            raise InputError(f"{source}: [psd] f_rot_hz = {f!r} is outside the accepted range [{_ROTATION[0]:g}, "
                             f"{_ROTATION[1]:g}] (greybox.dvd.config.RANGES: the values of an optical drive)")
    for section in ("focus.jump", "psd", "radial.jump"):
        fade, duration = sections[section]["fade_s"], sections[section]["duration_s"]
        if fade >= duration:
            raise InputError(f"{source}: [{section}] fade_s = {fade:g} must be shorter than duration_s = "
                             f"{duration:g} (the disc's run-out fades in over fade_s)")


@dataclass(frozen=True)
class PickupConfig:
    """A parsed pick-up configuration (both loops): every section with its defaults filled in.

    Attributes
    ----------
    source : str
        The file.
    base : Path
        The folder that the actuator and CSV paths are relative to.
    sections : dict
        Section → key → value.
    """
    source: str
    base: Path
    sections: dict

    def __getitem__(self, section: str) -> dict:
        return self.sections[section]

    @property
    def actuator_path(self) -> Path:
        """The actuator model file.

        """
        return _resolve(self.base, self["focus"]["actuator"])

    @property
    def radial_actuator_path(self) -> Path:
        """The radial actuator model file ([radial] actuator).

        Raises
        ------
        InputError
            When the configuration names none.
        """
        name = self["radial"]["actuator"]
        if name is None:
            raise InputError(f"{self.source}: [radial] actuator is missing (the tracking actuator's model file, e.g. "
                             "dvd_radial_actuator.toml)")
        return _resolve(self.base, name)

    @property
    def scurve_csv(self) -> Path | None:
        """The measured S-curve to fit, or None when parameters are given.

        """
        csv = self["focus.scurve"]["csv"]
        return None if csv is None else _resolve(self.base, csv)

    @property
    def Ts(self) -> float:
        """1/fs.

        """
        return 1.0 / self["sampling"]["fs_hz"]

    @property
    def uncertainty_box(self) -> dict[str, float]:
        """Relative half-ranges of either actuator's uncertainty, by parameter name ([robustness])."""
        return {k: v for k, v in self["robustness"].items() if k != "points"}

    def disc(self, *, f_rot_hz: float, deviation_um: float | None = None, layers: int = 1, present: bool = True) -> Disc:
        """A disc with the configured run-out, harmonics, layers and noise at ``f_rot_hz``.

        """
        d = self["disc"]
        return Disc(f_rot_hz=f_rot_hz, deviation_um=d["deviation_um"] if deviation_um is None else deviation_um,
                    harmonics=tuple(d["harmonics"]), eccentricity_um=d["eccentricity_um"],
                    eccentricity_harmonics=tuple(d["eccentricity_harmonics"]), layers=layers,
                    layer_spacing_um=d["layer_spacing_um"], reflectivity=tuple(d["reflectivity"]),
                    noise_rms_V=d["noise_rms_V"], present=present)

    def sequence(self) -> Sequence:
        """The sequencer settings of ``[focus.startup]``.

        """
        s = self["focus.startup"]
        return Sequence(sigma_fraction=s["sigma_fraction"], peak_fraction=s["peak_fraction"],
                        ramp_low_V=s["ramp_V"][0], ramp_high_V=s["ramp_V"][1],
                        ramp_rate_V_per_s=s["ramp_rate_V_per_s"], integrator_delay_s=s["integrator_delay_s"])


def _resolve(base: Path, name: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() else base / p


def load_pickup_config(path: str | Path) -> PickupConfig:
    """Read and validate a pick-up configuration (TOML; ``data/dvd_pickup.toml`` documents every key).

    Parameters
    ----------
    path : str or Path
        The configuration file.

    Returns
    -------
    PickupConfig

    Raises
    ------
    InputError
        Naming the section and key that is wrong.
    """
    path = Path(path)
    doc = read_toml(path, what="TOML pick-up configuration")
    return pickup_config_from_dict(doc, source=str(path), base=path.parent)


def _value(value, kind: str, where: str):
    number = real
    if kind == "str":
        if not isinstance(value, str) or not value:
            raise InputError(f"{where} must be a non-empty string, got {value!r}")
        return value
    if kind == "bool":
        return flag(value, where)
    if kind == "table":
        return {str(k): number(v, f"{where}.{k}") for k, v in table(value, where).items()}
    if kind.startswith("choice:"):
        options = kind[7:].split("|")
        if value not in options:
            raise InputError(f"{where} must be one of {', '.join(options)}, got {value!r}")
        return value
    if kind in ("list", "pair"):
        if not isinstance(value, list) or not value or (kind == "pair" and len(value) != 2):
            raise InputError(f"{where} must be a list of {'two ' if kind == 'pair' else ''}numbers, got {value!r}")
        return [number(v, f"{where}[{i}]") for i, v in enumerate(value)]
    v = number(value, where)
    if kind == "int":
        if v != int(v) or v < 0:
            raise InputError(f"{where} must be a non-negative whole number, got {value!r}")
        return int(v)
    if kind == "pos" and v <= 0:
        raise InputError(f"{where} must be positive, got {value!r}")
    if kind == "nonneg" and v < 0:
        raise InputError(f"{where} must be non-negative, got {value!r}")
    if kind == "frac" and not 0 < v < 1:
        raise InputError(f"{where} must be between 0 and 1, got {value!r}")
    return v


def _flat_sections(doc: Mapping, source: str) -> dict:
    """Section name → table, ``[focus.scurve]`` as "focus.scurve"; the old layout refused naming the new sections."""
    old = [name for name in doc if name in OLD_SECTIONS]
    if old:
        moves = ", ".join(f"[{name}] → {OLD_SECTIONS[name]}" for name in old)
        raise InputError(f"{source}: the old dvd_focus.toml layout is not read any more; a pick-up configuration (see "
                         f"data/dvd_pickup.toml) has [focus.*] and [radial.*] sections: {moves}")
    top = [name for name in SCHEMA if "." not in name]
    check_keys(doc, top, f"{source}: top level", kind="section")
    flat = {}
    for name, value in doc.items():
        subsections = SUBSECTIONS.get(name, ())
        if subsections and isinstance(value, Mapping):
            flat[name] = {k: v for k, v in value.items() if k not in subsections}
            flat.update({f"{name}.{sub}": value[sub] for sub in subsections if sub in value})
        else:
            flat[name] = value
    return flat


def pickup_config_from_dict(doc: Mapping, *, source: str = "<pick-up config>",
                            base: Path = Path(".")) -> PickupConfig:
    """Validate a parsed pick-up configuration (:func:`load_pickup_config` on a file).

    Parameters
    ----------
    doc : Mapping
        The parsed TOML: ``[sampling]``, ``[disc]``, ``[psd]``, ``[robustness]``, ``[focus]`` with its subsections
        ``[focus.scurve|standard|designed|startup|jump]`` and ``[radial]`` with ``[radial.standard|designed|capture|
        jump]``.
    source : str
        The file, for the messages.
    base : Path
        The folder that the actuator and CSV paths are relative to.

    Returns
    -------
    PickupConfig
        Every section, defaults filled in.

    Raises
    ------
    InputError
        For the first wrong section or key, named; for the old focus-named layout, with the sections that replace
        its own.
    """
    doc = _flat_sections(doc, source)
    sections = {}
    for name, keys in SCHEMA.items():
        section = check_keys(doc.get(name, {}), keys, f"{source}: [{name}]")
        sections[name] = {k: (_value(section[k], kind, f"{source}: [{name}] {k}") if k in section else default)
                          for k, (default, kind) in keys.items()}
    sampling, sc = sections["sampling"], sections["focus.scurve"]
    if sections["focus"]["actuator"] is None:
        raise InputError(f"{source}: [focus] actuator is missing (the focus actuator's model file, e.g. "
                         "dvd_focus_actuator.toml)")
    if (sc["csv"] is None) == (not sc["parameters"]):
        raise InputError(f"{source}: [focus.scurve] needs exactly one of csv (measured data to fit) or parameters")
    checks = [
        ("focus.designed", "band_hz", lambda b: 0 < b[0] < b[1] < 0.5 * sampling["fs_hz"], "must be 0 < f1 < f2 < fs/2"),
        ("focus.designed", "order", lambda v: v >= 2, "must be at least 2 (the fixed parts H_S, H_R take one degree each)"),
        ("focus.designed", "youla_order", lambda v: v >= 1, "must be at least 1"),
        ("focus.startup", "ramp_V", lambda r: r[0] < r[1], "must be [low, high] with low < high"),
        ("psd", "f_rot_hz", lambda fs: all(0 < f < 0.05 * sampling["fs_hz"] for f in fs), "must be positive and well below fs"),
        ("psd", "segment_samples", lambda v: v >= 256, "must be at least 256"),
        ("focus.jump", "distance_um", lambda v: v != 0, "must be non-zero (> 0: layer 0 → 1, < 0: layer 1 → 0)"),
        ("robustness", "points", lambda v: v >= 2, "must be at least 2"),
        ("focus.standard", "phase_margin_deg", lambda v: v < 80, "must be below 80°"),
        ("radial.designed", "band_hz", lambda b: 0 < b[0] < b[1] < 0.5 * sampling["fs_hz"], "must be 0 < f1 < f2 < fs/2"),
        ("radial.designed", "order", lambda v: v >= 2, "must be at least 2 (H_S and H_R take one degree each)"),
        ("radial.designed", "youla_order", lambda v: v >= 1, "must be at least 1"),
        ("radial.standard", "phase_margin_deg", lambda v: v < 80, "must be below 80°"),
        ("radial.jump", "tracks", lambda v: v == int(v) and v != 0, "must be a non-zero whole number (< 0: inwards)"),
    ]
    _check_ranges(sections, source)
    for section, key, ok, text in checks:
        if not ok(sections[section][key]):
            raise InputError(f"{source}: [{section}] {key} = {sections[section][key]!r} {text}")
    fs = sampling["fs_hz"]
    caps = [("sampling", "computation_delay", sampling["computation_delay"], MAX_DELAY, "delay registers in the compiled step"),
            ("focus.designed", "youla_order", sections["focus.designed"]["youla_order"], MAX_YOULA_ORDER, "a dense cone program"),
            ("focus.designed", "order", sections["focus.designed"]["order"], MAX_COEFFICIENTS, "controller coefficients"),
            ("disc", "harmonics", len(sections["disc"]["harmonics"]), MAX_MULTIPLICITY, "harmonics of the run-out"),
            ("disc", "eccentricity_harmonics", len(sections["disc"]["eccentricity_harmonics"]), MAX_MULTIPLICITY,
             "harmonics of the eccentricity"),
            ("radial.designed", "youla_order", sections["radial.designed"]["youla_order"], MAX_YOULA_ORDER,
             "a dense cone program"),
            ("radial.designed", "order", sections["radial.designed"]["order"], MAX_COEFFICIENTS,
             "controller coefficients"),
            ("radial.jump", "tracks", abs(sections["radial.jump"]["tracks"]), MAX_TRACKS,
             "tracks (a longer seek moves the sled)"),
            ("psd", "f_rot_hz", len(sections["psd"]["f_rot_hz"]), MAX_MULTIPLICITY, "one simulation each"),
            ("psd", "segment_samples", sections["psd"]["segment_samples"], MAX_SIMULATION_SAMPLES, "samples"),
            ("robustness", "points", sections["robustness"]["points"] ** (len(sections["robustness"]) - 1), MAX_PLANTS,
             "plants: points to the power of the uncertain parameters")]
    for section in ("focus.startup", "focus.jump", "psd", "radial.capture", "radial.jump"):
        samples = sections[section]["duration_s"] * fs
        caps.append((section, "duration_s", samples, MAX_SIMULATION_SAMPLES, f"{samples:.3g} samples at fs = {fs:g} Hz"))
    for section, key, value, cap, cost in caps:
        check_cap(value, cap, f"{source}: [{section}] {key}" + (" × fs_hz" if key == "duration_s" else ""), cost=cost)
    check_psd_work(f"{source}: [psd]", len(sections["psd"]["f_rot_hz"]), sections["psd"]["duration_s"], fs)
    limit = sections["radial"]["track_pitch_um"] / 6 * fs  # three samples per half-track
    speed = sections["radial.jump"]["max_jump_speed_um_per_s"]
    if speed > limit:  # name both causes: a sampling rate too low for the seek speed (fs_hz is the usual one)
        need = speed * 6 / sections["radial"]["track_pitch_um"]
        raise InputError(f"{source}: [sampling] fs_hz = {fs:g} is too slow for [radial.jump] max_jump_speed_um_per_s = "
                         f"{speed:g}: a half-track would pass in fewer than 3 samples, too fast to count the tracks; "
                         f"raise fs_hz to at least {need:.0f} Hz or lower the speed to at most {limit:.0f} µm/s")
    psd = sections["psd"]
    if psd["settle_s"] >= psd["duration_s"]:
        raise InputError(f"{source}: [psd] settle_s must be shorter than duration_s")
    window = int(round((psd["duration_s"] - psd["settle_s"]) * sampling["fs_hz"]))
    for f in psd["f_rot_hz"]:
        segment = segment_length(sampling["fs_hz"], f, psd["segment_samples"])
        if window < segment:
            raise InputError(f"{source}: [psd] duration_s − settle_s gives {window} samples, fewer than one Welch "
                             f"segment at f_rot = {f:g} Hz ({segment}); lengthen duration_s or shorten segment_samples")
    return PickupConfig(source=source, base=base, sections=sections)
