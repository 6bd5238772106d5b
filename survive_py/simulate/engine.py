"""The simulation run: scene in; device events, USB reports and truth out.

Timeline (capture time ``t`` in seconds, device clock ``tick = tick0 + t * 48e6``):

* ``t = 0``: the first IMU sample (``tick0`` = the scene's ``clock_start_ticks`` rounded down to a
  multiple of 256); IMU samples every ``period_ticks`` from there, sent from the start (the
  decoder, like libsurvive, drops the ones before the configuration has arrived);
* ``t = 0.01 s``: the host's start-up exchange (configuration, magics, light mode);
* ``t = 0.2 s`` (:data:`LIGHT_START_S`): light is reported from here on;
* host time = ``HOST_EPOCH_S + t`` plus the transfer latency.

Randomness: one ``numpy.random.SeedSequence(seed)`` spawns independent generators for the
trajectory, the IMU, the light and the USB faults, so the same seed gives the same bytes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from decoder.timecode import TICKS_PER_SECOND
from solver.calibration_model import LighthouseCalibration
from solver.se3 import matrix_to_quat_batch
from survive_py.simulate import reports as rep
from survive_py.simulate import watchman_encode as wm
from survive_py.simulate.capture_writer import (
    RF_VID_PID,
    WIRED_VID_PID,
    CaptureWriter,
    startup_exchange,
)
from survive_py.simulate.device_model import DeviceModel, load_device
from survive_py.simulate.faults import FLAG_USB_DROPPED, Faults
from survive_py.simulate.imu_model import ImuReadings, measure
from survive_py.simulate.lh1_timing import Lh1Pulse, simulate_lh1, spurious_lh1
from survive_py.simulate.lh2_timing import (
    Lh2Word,
    rotor_period_ticks,
    simulate_lh2,
    spurious_lh2,
)
from survive_py.simulate.ootx_encode import OotxFields, OotxStream, ootx_fields, payload
from survive_py.simulate.raw0_encode import block_size, encodable, encode_raw0
from survive_py.simulate.scene import Scene, StationSpec
from survive_py.simulate.sweeps import DeviceGeometry
from survive_py.simulate.trajectory import build_trajectory
from survive_py.simulate.truth import (
    HIT_COLUMNS,
    JSON_OMITTED,
    KIND_SYNC_WORD,
    HitRows,
    truth_paths,
    write_csv,
    write_json,
)
from survive_py.simulate.visibility import Body

HOST_EPOCH_S = 1_700_000_000.0
EXCHANGE_START_S = 0.01
LIGHT_START_S = 0.2
USB_FRAME_TICKS = 48_000  # 1 ms
RF_SLOT_TICKS = 96_000  # 2 ms between RF packets
LATENCY_S = 0.0004
SENSOR_GAIN_SIGMA = 0.3  # per-sensor sensitivity spread (log-normal)
OOTX_LEAD_S = {1: 0.55, 2: 0.3}
"""The first OOTX preamble starts this long after the light does (seconds; LH1 decoders lock only
after 200 pulses and a dozen syncs, an RF device's sparser syncs take ~0.45 s)."""


@dataclass
class SimStation:
    spec: StationSpec
    fields: OotxFields
    cal: LighthouseCalibration  # effective (binary16) calibration, model form
    stream: OotxStream
    stream_offset: int = 0


@dataclass
class SimulationResult:
    scene: Scene
    device: DeviceModel
    codename: str
    stations: list[SimStation]
    tick0: int
    light_start_tick: int
    imu_ticks: np.ndarray
    imu: ImuReadings
    p: np.ndarray
    q: np.ndarray
    v: np.ndarray
    rows: HitRows
    imu_dropped: list[int]
    writer: CaptureWriter
    out_path: Path | None = None


def _stations(scene: Scene) -> list[SimStation]:
    out = []
    for st in scene.stations:
        mode = st.channel if st.generation == 2 else st.mode
        f = ootx_fields(st.generation, st.calibration, ident=st.id, fw_version=st.fw_version, hw_version=st.hw_version,
                        mode=mode, accel_dir=st.accel_dir, nonce=(st.id * 2654435761) & 0xFFFF if st.generation == 2 else 0)
        bits_per_s = 120.0 if st.generation == 1 else TICKS_PER_SECOND / rotor_period_ticks(st.channel)
        if st.generation == 1 and len(scene.stations) == 1:
            bits_per_s = 120.0
        lead = int(round(OOTX_LEAD_S[st.generation] * bits_per_s))
        out.append(SimStation(st, f, f.model_calibration(), OotxStream(payload(f), lead)))
    return out


def simulate(scene: Scene, out_path: str | Path | None = None) -> SimulationResult:
    """Run ``scene``; when ``out_path`` is given write ``OUT.pcap.gz`` (+ ``.usbdevs``) and the truth."""
    ss = np.random.SeedSequence(scene.seed)
    rng_traj, rng_imu, rng_light, rng_usb = (np.random.default_rng(s) for s in ss.spawn(4))
    device = load_device(scene.device, scene.device_kind)
    rf = scene.device_kind == "tracker-rf"
    codename = "WM0" if rf else "T20"
    gen = scene.generation
    tick0 = scene.clock_start_ticks & ~0xFF
    n_ticks = int(round(scene.duration_s * TICKS_PER_SECOND))
    t_end = tick0 + n_ticks
    light_start = tick0 + int(LIGHT_START_S * TICKS_PER_SECOND)
    sims = _stations(scene)
    faults = Faults(scene.faults, scene.stations)
    traj = build_trajectory(scene.trajectory, rng_traj)

    # --- IMU and the truth at its samples ----------------------------------------------------
    per = scene.device.imu.period_ticks
    imu_ticks = tick0 + per * np.arange(n_ticks // per + 1, dtype=np.int64)
    t_imu = (imu_ticks - tick0) / TICKS_PER_SECOND
    state = traj.state(t_imu)
    cfg = device.config
    imu = measure(state, cfg.T_trackref_imu, scene.device.imu, per / TICKS_PER_SECOND, rng_imu, scene.noise,
                  cfg.imu.acc_scale, cfg.imu.gyro_scale)
    q = matrix_to_quat_batch(state.R)

    # --- light ---------------------------------------------------------------------------------
    geo = DeviceGeometry(device.points_trackref, device.normals_trackref,
                         Body(device.points_trackref) if scene.light.self_occlusion else None,
                         math.cos(math.radians(scene.light.incidence_cutoff_deg)), tick0,
                         np.exp(rng_light.normal(0.0, SENSOR_GAIN_SIGMA, device.sensor_count)))
    hw_of = np.asarray(device.channel_map, dtype=np.int64)
    rows = HitRows()
    sigma = scene.light.timing_noise_rad if scene.noise else 0.0
    if gen == 1:
        cycle0 = light_start + int(rng_light.integers(0, 1_600_000))
        pulses = simulate_lh1(geo, traj, sims, faults, rows, rng_light, light_start, t_end, cycle0, rf=rf,
                              noise=scene.noise, sigma_rad=sigma, hw_of=hw_of)
        pulses += spurious_lh1(faults.spurious_rate_hz, rows, rng_light, light_start, t_end - 100_000,
                               device.sensor_count, hw_of)
        pulses.sort(key=lambda p: (p.start + p.length, p.row))
        words: list[Lh2Word] = []
    else:
        words = simulate_lh2(geo, traj, sims, faults, rows, rng_light, light_start, t_end, noise=scene.noise,
                             sigma_rad=sigma, hw_of=hw_of)
        words += spurious_lh2(faults.spurious_rate_hz, sims, rows, rng_light, light_start, t_end - 100_000,
                              device.sensor_count, hw_of)
        words.sort(key=lambda w: (w.emit, w.order))
        pulses = []

    # --- USB -------------------------------------------------------------------------------------
    writer = CaptureWriter(1, 7 if not rf else 9)

    def host(tick: float) -> float:
        return HOST_EPOCH_S + (tick - tick0) / TICKS_PER_SECOND

    t_ready = startup_exchange(writer, HOST_EPOCH_S + EXCHANGE_START_S, device.config_blob(), rf=rf, raw1=gen == 2)
    if t_ready > host(light_start):
        raise RuntimeError("start-up exchange overruns the light start")
    imu_delivered = np.zeros(len(imu_ticks), bool)
    raw = imu.raw
    if not rf:
        ring = rep.ImuRing()
        for k, tk in enumerate(imu_ticks):
            seq = (k + 1) & 0xFF
            data = ring.report(tuple(raw[k]), int(tk), seq)
            t_cap = (tk - tick0) / TICKS_PER_SECOND
            if faults.drop(t_cap, "imu", rng_usb):
                continue
            imu_delivered[max(0, k - 2):k + 1] = True
            writer.interrupt(host(tk) + LATENCY_S, 1, data)
        _wired_light(writer, gen, pulses, words, rows, faults, rng_usb, light_start, t_end, host, tick0)
    else:
        switch_tick = tick0 + int((t_ready - HOST_EPOCH_S) * TICKS_PER_SECOND) + 1
        _rf(writer, gen, imu_ticks, raw, imu_delivered, pulses, words, rows, faults, rng_usb, light_start, t_end,
            host, tick0, switch_tick)
    imu_dropped = [int(t) for t, d in zip(imu_ticks, imu_delivered) if not d]
    res = SimulationResult(scene, device, codename, sims, tick0, light_start, imu_ticks, imu, state.p, q, state.v,
                           rows, imu_dropped, writer)
    if out_path is not None:
        write_outputs(res, Path(out_path), faults)
    return res


def _wired_light(writer: CaptureWriter, gen: int, pulses: list[Lh1Pulse], words: list[Lh2Word], rows: HitRows,
                 faults: Faults, rng, t0: int, t_end: int, host, tick0: int) -> None:
    """Light endpoint 3: one report per 1 ms USB frame, with what the FPGA finished before it."""
    i = 0
    frame = t0
    n = len(pulses) if gen == 1 else len(words)
    while i < n and frame < t_end + 10 * USB_FRAME_TICKS:
        frame += USB_FRAME_TICKS
        batch_rows = []
        if gen == 1:
            batch = []
            while i < n and len(batch) < rep.LH1_SLOTS and pulses[i].start + pulses[i].length <= frame:
                batch.append(pulses[i])
                i += 1
            if not batch:
                continue
            data = rep.lightcap_0x25([(p.hw, p.start, p.length) for p in batch])
            batch_rows = [p.row for p in batch]
        else:
            items: list[tuple[int, bytes]] = []
            size = 0
            ch = -1
            while i < n and words[i].emit <= frame:
                w = words[i]
                need = 4 + (1 if w.channel != ch else 0)
                if size + need > rep.RAW1_MAX:
                    break
                word = rep.raw1_sync_word(w.tick, w.value) if w.kind == KIND_SYNC_WORD else rep.raw1_sweep_word(w.tick, w.value)
                items.append((w.channel, word))
                batch_rows.append(w.row)
                size += need
                ch = w.channel
                i += 1
            if not items:
                continue
            data = rep.raw1_report(rep.raw1_stream(items))
        if faults.drop((frame - tick0) / TICKS_PER_SECOND, "light", rng):
            for r in batch_rows:
                rows.set_flag(r, FLAG_USB_DROPPED)
            continue
        writer.interrupt(host(frame) + LATENCY_S / 2, 3, data)


def _raw0_fill(pulses: list[Lh1Pulse], i: int, n: int, ready: int, capacity: int) -> tuple[list[Lh1Pulse], int]:
    batch: list[Lh1Pulse] = []
    while i < n and pulses[i].start + pulses[i].length <= ready:
        trial = batch + [pulses[i]]
        pl = [(p.hw, p.start, p.length) for p in trial]
        if not encodable(pl) or block_size(pl) > capacity:
            break
        batch = trial
        i += 1
    return batch, i


def _raw1_fill(words: list[Lh2Word], i: int, n: int, ready: float, capacity: int) -> tuple[list[Lh2Word], int]:
    batch: list[Lh2Word] = []
    size = 0
    ch = -1
    while i < n and words[i].emit <= ready:
        need = 4 + (1 if words[i].channel != ch else 0)
        if size + need > capacity:
            break
        batch.append(words[i])
        size += need
        ch = words[i].channel
        i += 1
    return batch, i


def _raw1_block(batch: list[Lh2Word]) -> bytes:
    return rep.raw1_stream([(w.channel, rep.raw1_sync_word(w.tick, w.value) if w.kind == KIND_SYNC_WORD
                             else rep.raw1_sweep_word(w.tick, w.value)) for w in batch])


def _rf(writer: CaptureWriter, gen: int, imu_ticks: np.ndarray, raw: np.ndarray, imu_delivered: np.ndarray,
        pulses: list[Lh1Pulse], words: list[Lh2Word], rows: HitRows, faults: Faults, rng, t0: int, t_end: int,
        host, tick0: int, switch_tick: int) -> None:
    """RF dongle: a packet every 2 ms (the IMU sample in every other one), a second packet in the
    same report (0x24) while light is queued."""
    buf = wm.PacketBuffer()
    i = 0
    n = len(pulses) if gen == 1 else len(words)
    n_slots = int((imu_ticks[-1] - tick0) // RF_SLOT_TICKS) + 1
    for j in range(n_slots + 10):
        slot = tick0 + j * RF_SLOT_TICKS
        k = j // 2 if j % 2 == 0 and j // 2 < len(imu_ticks) else -1
        imu_b = wm.imu_block(int(imu_ticks[k]), tuple(raw[k])) if k >= 0 else None
        v2 = gen == 2 and slot >= switch_tick  # the host switched the dongle to raw1
        packets = []
        batch_rows: list[int] = []
        for pk in range(2):
            cap = wm.PAYLOAD_MAX - (1 if v2 else 0) - (14 if (pk == 0 and imu_b is not None) else 0)
            if v2 and pk == 0 and imu_b is not None:
                cap += 1  # v2 has no event byte for the IMU: flags (1) + block (13)
            light = b""
            if slot >= t0:
                if gen == 1:
                    batch, i = _raw0_fill(pulses, i, n, slot, cap)
                    if batch:
                        light = encode_raw0([(p.hw, p.start, p.length) for p in batch])
                        batch_rows += [p.row for p in batch]
                else:
                    batch2, i = _raw1_fill(words, i, n, slot, cap)
                    if batch2:
                        light = _raw1_block(batch2)
                        batch_rows += [w.row for w in batch2]
            imu_here = imu_b if pk == 0 else None
            if imu_here is None and not light:
                break
            pay = wm.v2_payload(imu_here, light) if v2 else wm.v1_payload(imu_here, light)
            packets.append(buf.packet(slot, pay))
            if pk == 0 and i >= n:
                break
            if pk == 0:
                nxt_ready = (pulses[i].start + pulses[i].length <= slot) if gen == 1 else (words[i].emit <= slot)
                if not nxt_ready:
                    break
        if not packets:
            continue
        endpoint = "light" if batch_rows else "imu"
        if faults.drop((slot - tick0) / TICKS_PER_SECOND, endpoint, rng):
            for r in batch_rows:
                rows.set_flag(r, FLAG_USB_DROPPED)
            continue
        if k >= 0:
            imu_delivered[k] = True
        writer.interrupt(host(slot) + LATENCY_S * 2, 1, wm.report(packets))


def write_outputs(res: SimulationResult, out: Path, faults: Faults) -> None:
    scene = res.scene
    rf = scene.device_kind == "tracker-rf"
    res.writer.write(out, RF_VID_PID if rf else WIRED_VID_PID, "WM" if rf else "T2")
    csv_path, json_path = truth_paths(out)
    write_csv(csv_path, res.codename, res.imu_ticks, res.p, res.q, res.v)
    cfg = res.device.config
    stations = []
    for sim in res.stations:
        st = sim.spec
        hist = [{"at_s": 0.0, "T_world_station": st.T_world_station.as_xyz_qwxyz().round(9).tolist()}]
        for m in faults.moves:
            if m.station == st.index:
                hist.append({"at_s": m.at_s, "duration_s": m.duration_s,
                             "T_world_station": m.T_new.as_xyz_qwxyz().round(9).tolist()})
        d = {"index": st.index, "generation": st.generation, "key": st.key, "lighthouse": st.lighthouse,
             "channel": st.channel if st.generation == 2 else None, "mode": st.mode,
             "T_world_station": st.T_world_station.as_xyz_qwxyz().round(9).tolist(), "pose_history": hist,
             "power_on_s": faults.power_on_s.get(st.index, 0.0),
             "calibration": sim.cal.to_dict(), "ootx": sim.fields.to_dict(),
             "ootx_payload_hex": payload(sim.fields).hex()}
        if st.generation == 2:
            d["rotor_period_ticks"] = rotor_period_ticks(st.channel)
        stations.append(d)
    spec = scene.device.imu
    doc = {
        "format": "survive-py simulator truth v1",
        "scene": scene.name, "seed": scene.seed, "duration_s": scene.duration_s, "noise": scene.noise,
        "device_kind": scene.device_kind, "generation": scene.generation,
        "clock": {"ticks_per_second": TICKS_PER_SECOND, "tick0": res.tick0, "light_start_tick": res.light_start_tick,
                  "host_epoch_s": HOST_EPOCH_S, "wraps_at_tick": 1 << 32},
        "device": {"codename": res.codename, "serial": cfg.serial, "model": cfg.model, "sensor_count": cfg.sensor_count,
                   "channel_map": list(cfg.channel_map), "T_trackref_imu": cfg.T_trackref_imu.as_xyz_qwxyz().round(12).tolist(),
                   "T_trackref_head": cfg.T_trackref_head.as_xyz_qwxyz().round(12).tolist(),
                   "imu": {"period_ticks": spec.period_ticks, "acc_noise_density_g_rthz": spec.acc_noise_density if scene.noise else 0.0,
                           "gyro_noise_density_rad_s_rthz": spec.gyro_noise_density if scene.noise else 0.0,
                           "acc_bias_g_first": res.imu.acc_bias_g[0].round(12).tolist(),
                           "gyro_bias_rad_s_first": res.imu.gyro_bias_rad_s[0].round(12).tolist(),
                           "acc_bias_g_last": res.imu.acc_bias_g[-1].round(12).tolist(),
                           "gyro_bias_rad_s_last": res.imu.gyro_bias_rad_s[-1].round(12).tolist(),
                           "acc_bias_walk_g_s_rthz": spec.acc_bias_walk if scene.noise else 0.0,
                           "gyro_bias_walk_rad_s2_rthz": spec.gyro_bias_walk if scene.noise else 0.0}},
        "light": {"timing_noise_rad": scene.light.timing_noise_rad if scene.noise else 0.0,
                  "incidence_cutoff_deg": scene.light.incidence_cutoff_deg, "self_occlusion": scene.light.self_occlusion},
        "stations": stations,
        "faults": faults.to_json(scene.faults),
        "imu_samples_dropped_ticks": res.imu_dropped,
    }
    if scene.truth_hits:
        doc["hit_columns"] = {k: v for k, v in HIT_COLUMNS.items() if k not in JSON_OMITTED}
        doc["hits"] = res.rows.to_json()
    write_json(json_path, doc)
    cell = scene.trajectory.cell
    if cell is not None:
        from survive_py.simulate.robot_cell import cell_stops, write_cell_outputs

        tr = scene.trajectory
        write_cell_outputs(out, cell, cell_stops(cell, scene.seed), HOST_EPOCH_S - res.writer.first_time_s(),
                           {"settle_hz": tr.settle_hz, "settle_damping": tr.settle_damping,
                            "settle_amplitude_m": tr.settle_amplitude_m})
    res.out_path = out
