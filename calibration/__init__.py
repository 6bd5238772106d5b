"""Robot-cell calibration on pose lists: averaging, sample poses, hand-eye, cell transform, obstacles."""
