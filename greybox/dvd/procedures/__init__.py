"""The procedures of both DVD loops, and how their outcome is judged: one home for capture, start-up and jumps.

- :mod:`.focus`: the focus start-up (ramp search, capture at the FE zero crossing) and the focus jump between the
  layers of a dual-layer disc (:func:`run_startup`, :func:`run_jump`, :func:`plot_trace`);
- :mod:`.radial`: the track capture and the multi-track jump of the radial loop (:func:`run_track_capture`,
  :func:`run_track_jump`, :func:`eccentricity_table`, :func:`plot_radial_trace`).

Both judge a run with the same definitions of "settled" and of the residual error
(:class:`greybox.dvd.loop_engine.LoopSignals`).
"""

from .focus import JumpResult, StartupResult, closings, kick_brake_samples, plot_trace, run_jump, run_startup
from .radial import (
    TrackCaptureResult,
    TrackJumpResult,
    eccentricity_table,
    plot_radial_trace,
    run_track_capture,
    run_track_jump,
)

__all__ = ["StartupResult", "JumpResult", "run_startup", "run_jump", "kick_brake_samples", "closings", "plot_trace",
           "TrackCaptureResult", "TrackJumpResult", "run_track_capture", "run_track_jump", "eccentricity_table",
           "plot_radial_trace"]
