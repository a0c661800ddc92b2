"""Airframe calibration from flown logs (``rtdpd calibrate``): the samples a log gives, the
least-squares fit of the planner's model to them, and the overlay file that carries the result."""

from rtdpd.calibration.fit import DRAG_MODES, FitResult, Parameter, fit_airframe
from rtdpd.calibration.samples import MIN_SAMPLES, FlightSamples, load_flight

__all__ = ["DRAG_MODES", "MIN_SAMPLES", "FitResult", "FlightSamples", "Parameter", "fit_airframe", "load_flight"]
