"""Tracking: decoded events -> solve windows -> station geometry -> per-solve device poses.

See ``docs/tracking.md``.  Modules: :mod:`.sweep_grouping` (angles to solve windows),
:mod:`.station_setup` (calibrations and poses from OOTX, ``.json`` companions, stations files),
:mod:`.geometry_setup` (when and how the station geometry is solved), :mod:`.device_tracker`
(warm-started, motion-compensated per-window solves), :mod:`.tracker_pipeline` (the whole flow),
:mod:`.pose_output` (CSV / JSONL writers).
"""
