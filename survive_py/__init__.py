"""survive-py: an open lighthouse-tracking stack (HTC Vive / Valve Index) in Python.

Packages: ``survive_py`` (sources, pipeline, CLI), ``decoder`` (USB reports to typed events),
``solver`` (models and poses), ``calibration`` (robot-cell calibration on pose lists).
"""

__version__ = "0.1.0"
