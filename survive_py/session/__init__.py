"""A running tracking session: an event source (a live device or a capture replayed in real time)
fed through the tracker pipeline's low-latency path in a background thread, with the latest pose,
input state and connection of every device kept for the Python APIs (:mod:`survive_py.openvr`,
:mod:`survive_py.context`).

* :mod:`survive_py.session.sources`: where decoded events come from (the small interface a live
  reader plugs into), chosen from ``SURVIVE_PY_SOURCE`` by :func:`~survive_py.session.sources.source_from_env`.
* :mod:`survive_py.session.tracking_session`: the background thread and the state it keeps.
"""
