"""Sensor calibration: fitters (one module per sensor) and the ``Calibration`` result file."""

from navtool.calib.calfile import Calibration

__all__ = ["Calibration"]
