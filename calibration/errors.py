"""Typed errors of the calibration package. All derive from ``CalibrationError`` (a ``ValueError``)."""

from __future__ import annotations


class CalibrationError(ValueError):
    """Base class: the input cannot give a calibration; the message says why and what to change."""


class PoseFileError(CalibrationError):
    """A pose-list file (CSV/JSON) has the wrong structure: header, columns, JSON shape, unparsable value."""


class InvalidPoseError(CalibrationError):
    """A pose value is unusable: NaN/inf, a non-unit quaternion, a rotation matrix that is not in SO(3)."""


class InsufficientDataError(CalibrationError):
    """Too few poses, pairs or points for the requested estimate."""


class DegenerateMotionError(CalibrationError):
    """The motions do not constrain the unknown: e.g. all rotation axes (nearly) parallel."""


class DegenerateGeometryError(CalibrationError):
    """Points do not define the shape: e.g. coincident or collinear points for a plane or box."""


class InconsistentDataError(CalibrationError):
    """Inputs that cannot belong together: e.g. a tracker whose motions between stops are not the robot's."""
