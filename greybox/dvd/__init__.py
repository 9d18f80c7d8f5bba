"""greybox.dvd: the DVD pick-up application, built on the core and the methods.

- optics and S-curves: :mod:`.optics` (two thin-lens systems in orthogonal planes, a finite quadrant detector, the
  focus-error S-curve), :mod:`.scurve_features`, :mod:`.scurve_io` (measured CSV files), :mod:`.scurve_fit` (IPOPT;
  ``fit_scurve(dz, e, unit="um")`` on arrays, ``fit_scurve(read_scurve_csv(path))`` on a file) and :mod:`.batch`
  (many files in parallel);
- the loops: :mod:`.loop_engine` (what both loops share: the compiled step run in chunks, the actuator side, the
  judging of a run, the PSD helpers), :mod:`.actuator` (the voice coils), :mod:`.disc`, :mod:`.focus_loop` (the focus
  step with its start-up/jump sequencer), :mod:`.radial_loop` (the tracking step: push-pull TE, track counting,
  capture and multi-track jumps), :mod:`.procedures` (start-up, focus jump, track capture, track jump, and how they
  are judged) and :mod:`.config` (the configuration file);
- controllers and the studies: :mod:`.controllers` (K_act, K_RS3), :mod:`.study` (PSD, robustness, figures),
  :mod:`.case_study` (one set-up for either loop, ``setup(config, loop="focus" | "radial")``, and the whole case study),
  :mod:`.radial_study` (the radial loop's set-up, procedures and PSD study) and :mod:`.report` (the Markdown report).
"""

from .actuator import load_actuator, uncertainty_set
from .batch import BatchResult, collect_inputs, fit_files, summary_csv
from .case_study import LOOPS, CaseStudy, FocusSetup, PSDStudy, run_case_study, setup
from .config import PickupConfig, load_pickup_config
from .controllers import RSDesign, StandardDesign, designed_controller, standard_controller
from .disc import Disc
from .focus_loop import FocusLoop, Sequence, SimulationResult
from .loop_engine import ActuatorLoop, LoopSignals
from .optics import SCurveModel, default_parameters
from .procedures import (
    JumpResult,
    StartupResult,
    TrackCaptureResult,
    TrackJumpResult,
    run_jump,
    run_startup,
    run_track_capture,
    run_track_jump,
)
from .radial_loop import PushPull, RadialLoop, RadialResult, RadialSequence
from .radial_study import RadialCaseStudy, RadialPSDStudy, RadialSetup
from .report import case_study_markdown
from .scurve_features import SCurveFeatures, scurve_features
from .scurve_fit import FittedParameter, FittedParameters, SCurveFit, StructureSelection, fit_scurve
from .scurve_io import SCurveData, read_scurve_csv
from .study import ControllerComparison, compare_psd, robustness_over_actuator

__all__ = [
    "LOOPS", "ActuatorLoop", "BatchResult", "CaseStudy", "ControllerComparison", "Disc", "FittedParameter",
    "FittedParameters", "PickupConfig", "FocusLoop", "FocusSetup", "JumpResult", "LoopSignals", "PSDStudy", "PushPull",
    "RSDesign", "RadialCaseStudy", "RadialLoop", "RadialPSDStudy", "RadialResult", "RadialSequence", "RadialSetup",
    "SCurveData", "SCurveFeatures", "SCurveFit", "SCurveModel", "Sequence", "SimulationResult", "StandardDesign",
    "StartupResult", "StructureSelection", "TrackCaptureResult", "TrackJumpResult", "case_study_markdown",
    "collect_inputs", "compare_psd", "default_parameters", "designed_controller", "fit_files", "fit_scurve",
    "load_actuator", "load_pickup_config", "read_scurve_csv", "robustness_over_actuator", "run_case_study", "run_jump",
    "run_startup", "run_track_capture", "run_track_jump", "scurve_features", "setup", "standard_controller",
    "summary_csv", "uncertainty_set",
]
