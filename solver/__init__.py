"""Pose solving: lighthouse measurement models, initialisation, geometry, tracking."""
