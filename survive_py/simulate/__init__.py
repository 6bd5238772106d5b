"""A physically faithful simulator of lighthouse-tracked devices that writes raw USB captures.

``survive-py simulate SCENE.toml -o OUT.pcap.gz`` turns a scene (base stations, a tracked device,
a trajectory and faults; :mod:`survive_py.simulate.scene`) into a usbmon capture with its
``.usbdevs`` -- the same bytes a wired 2018 tracker or a Watchman RF dongle puts on the wire --
and the ground truth beside it (``OUT.truth.csv``, ``OUT.truth.json``).

Modules (one job each):

* ``scene``        TOML -> typed scene; calibration drawn from the shared ``.json`` ranges
* ``device_model`` the device configuration (sensors, normals, IMU frame) the capture carries
* ``trajectory``   static, waypoints, smooth random, robot move-and-settle (analytic derivatives)
* ``imu_model``    specific force and angular rate in the IMU frame, noise, bias, counts
* ``visibility``   normal/incidence cut-off, station field of view, self-occlusion by the body
* ``lh1_timing``   LH1 sync/sweep schedule, hit centres and pulse lengths
* ``lh2_timing``   LH2 rotor turns, sync words and plane hits
* ``ootx_encode``  OOTX payloads (v6 / v15) and their bit streams
* ``raw0_encode``  the Watchman raw0 light block (exact inverse of ``decoder.raw0``)
* ``watchman_encode`` RF packets and reports 0x23 / 0x24, v1 and v2 framing
* ``reports``      wired reports 0x20 / 0x25 / 0x28 and the configuration feature reports
* ``faults``       reflections, spurious hits, occlusion, tracking loss, moving / late stations,
  dropped USB packets
* ``engine``       runs the physics and produces device events with their truth
* ``capture_writer`` host-side USB traffic and the pcap / ``.usbdevs`` files
* ``truth``        ``OUT.truth.csv`` / ``OUT.truth.json``
* ``stats``        capture statistics (rates, hits per sweep, pulse lengths) for realism checks
"""

__all__ = ["simulate", "SimulationResult"]


def __getattr__(name: str):  # lazy: the submodules stay importable on their own
    if name in __all__:
        from survive_py.simulate import engine

        return getattr(engine, name)
    raise AttributeError(name)
