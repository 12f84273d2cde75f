"""Adversity monitoring (paper §III-A, §IV-B): signals ν(t), calibration → θ, breach
detector with onset/offset, and the ring buffer of frames kept around events.

Typical use::

    signal = make_signal("tracking_error")
    calib = calibrate(signal.evaluate(x_obs=calib_obs, x_ref=calib_ref))
    detector = BreachDetector(DetectorConfig(threshold=calib))
    for t, xo, xr in stream:
        nu = float(signal.evaluate(x_obs=xo, x_ref=xr)[0])
        for event in detector.update(t, nu, x_obs=xo, x_ref=xr):
            frames = buffer.frames_for_event(event)
    detector.flush()
"""

from dfm2.monitor.base import Signal, evaluate_signal
from dfm2.monitor.buffer import BufferConfig, Frame, FrameRingBuffer
from dfm2.monitor.calibration import MAD_TO_SIGMA, Calibration, CalibrationConfig, calibrate
from dfm2.monitor.detector import BreachDetector, DetectorConfig
from dfm2.monitor.events import AdversityEvent, BreachSamples
from dfm2.monitor.signals import (
    SIGNALS,
    CovarianceTraceSignal,
    TrackingErrorSignal,
    make_signal,
    register_signal,
)

__all__ = [
    "MAD_TO_SIGMA",
    "SIGNALS",
    "AdversityEvent",
    "BreachDetector",
    "BreachSamples",
    "BufferConfig",
    "Calibration",
    "CalibrationConfig",
    "CovarianceTraceSignal",
    "DetectorConfig",
    "Frame",
    "FrameRingBuffer",
    "Signal",
    "TrackingErrorSignal",
    "calibrate",
    "evaluate_signal",
    "make_signal",
    "register_signal",
]
