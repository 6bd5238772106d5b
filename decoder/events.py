"""The decoder's output: small typed events, one class per kind.

Units are in the field names or stated here:

* ``timecode``: device clock in **48 MHz ticks**, extended to one monotonic 64-bit count per device
  (see ``decoder.timecode``).  For LH1 pulses and LH2 sweeps it is the start of the hit.
* ``accel_g``: acceleration in standard gravities (g); ``gyro_rad_s``: angular rate in rad/s;
  both in the device's IMU frame, after the configuration's bias and scale.
* ``angle``: radians.
* ``sensor``: the model sensor index (position in the device configuration's ``modelPoints``),
  i.e. the hardware id mapped through the configuration's ``channelMap``; ``hw_sensor`` is the id
  the hardware reported (libsurvive's ``C`` lines carry that one).

Each class has a ``kind`` class attribute: the ``kind`` field of the CLI's JSON lines.
"""

from __future__ import annotations

from typing import Any, NamedTuple


class ImuSample(NamedTuple):
    """One IMU sample: accelerometer and gyroscope, calibrated, plus the raw counts."""

    device: str
    timecode: int
    accel_g: tuple[float, float, float]
    gyro_rad_s: tuple[float, float, float]
    raw: tuple[int, int, int, int, int, int]  # ax ay az gx gy gz, sensor counts
    seq: int = -1
    kind = "imu"


class LightPulse(NamedTuple):
    """An LH1 light pulse (raw lightcap): start time and length, in 48 MHz ticks."""

    device: str
    timecode: int
    sensor: int
    hw_sensor: int
    length: int
    kind = "pulse"


class Lh2Sync(NamedTuple):
    """An LH2 sync word of the raw1 stream: the rotor of ``channel`` passed its index.

    ``ootx`` is the OOTX data bit this sync carries; ``gen`` the stream's generation bit.
    """

    device: str
    timecode: int
    channel: int
    ootx: int
    gen: int
    kind = "sync"


class Lh2Sweep(NamedTuple):
    """An LH2 sweep hit of one sensor by the base station on ``channel``.

    ``half_clock`` set means the true time is ``timecode + 0.5`` ticks.
    """

    device: str
    timecode: int
    channel: int
    sensor: int
    hw_sensor: int
    half_clock: int
    kind = "sweep"


class Lh2LfsrWord(NamedTuple):
    """A raw LH2 LFSR capture (report 0x27): demodulator bits that libsurvive only debugs with."""

    device: str
    timecode: int
    sensor: int
    hw_sensor: int
    flag: int
    data: int
    mask: int
    kind = "lfsr"


class ButtonEvent(NamedTuple):
    """A button or touch changed: ``button`` is libsurvive's id (0 trigger, 1 trackpad,
    2 thumbstick, 3 system, 4 A, 5 B, 6 menu, 7 grip); ``action`` one of down/up/touch/untouch."""

    device: str
    timecode: int
    button: int
    action: str
    kind = "button"


class InputState(NamedTuple):
    """The full input state in one report: button and touch bit masks (libsurvive button ids as
    bits), analog values in [0, 1] (trigger, grip force, fingers) or [-1, 1] (pad / stick)."""

    device: str
    timecode: int
    buttons: int
    touches: int
    trigger: float | None = None
    pad_x: float | None = None
    pad_y: float | None = None
    fingers: tuple[float, ...] | None = None  # Knuckles: middle, ring, pinky, index
    grip_force: float | None = None
    pad_force: float | None = None
    kind = "input"


class Battery(NamedTuple):
    device: str
    timecode: int
    percent: int
    charging: bool
    kind = "battery"


class HeadsetStatus(NamedTuple):
    """A headset's mainboard state: raw sensor values as the device reports them (their scale is
    not documented): ``lens`` and ``button`` bytes, ``lens_separation``, ``proximity`` (below ~80:
    not on a face) and ``ipd`` (u16 counts; the wired 0x0800 report gives IPD / 65536), ``on_face``.
    The mainboard has no device clock: ``host_time_s`` is the capture's clock."""

    device: str
    host_time_s: float
    button: int | None = None
    lens: int | None = None
    lens_separation: int | None = None
    proximity: int | None = None
    ipd: float | None = None
    on_face: int | None = None
    kind = "headset"


class DeviceInfo(NamedTuple):
    """Firmware version report (feature report 0x05 / 0x13)."""

    device: str
    revision: int
    board: int
    name: str
    hardware_id: int
    fpga_version: str
    kind = "version"


class ImuScaleModes(NamedTuple):
    """Feature report 0x01: the gyro and accelerometer range modes (index into the range tables)."""

    device: str
    gyro_mode: int
    acc_mode: int
    kind = "imu_scales"


class DeviceConfigEvent(NamedTuple):
    """The device configuration arrived (``config`` is a ``decoder.config.DeviceConfig``)."""

    device: str
    config: Any
    kind = "config"


class Disconnect(NamedTuple):
    device: str
    timecode: int
    kind = "disconnect"


class SweepAngle(NamedTuple):
    """A calibrated-model input: the angle (radians) at which ``lighthouse`` saw ``sensor``.

    LH1: ``lighthouse`` 0/1 as libsurvive numbers them, ``axis`` 0 = x sweep, 1 = y sweep,
    angle 0 straight ahead.  LH2: ``lighthouse`` = channel, ``axis`` = plane 0/1.
    ``timecode`` is the hit's start, as in libsurvive's ``A`` and ``B`` lines.
    """

    device: str
    gen: int
    lighthouse: int
    sensor: int
    axis: int
    timecode: int
    angle: float
    length: int = 0
    kind = "angle"


class OotxEvent(NamedTuple):
    """A base station's factory calibration, decoded from its OOTX stream with a valid CRC
    (``calibration`` is a ``decoder.ootx.BaseStationCalibration``)."""

    device: str
    gen: int
    lighthouse: int
    calibration: Any
    kind = "ootx"


EVENT_TYPES: tuple[type, ...] = (
    ImuSample, LightPulse, Lh2Sync, Lh2Sweep, Lh2LfsrWord, ButtonEvent, InputState, Battery,
    HeadsetStatus, DeviceInfo, ImuScaleModes, DeviceConfigEvent, Disconnect, SweepAngle, OotxEvent,
)
EVENT_KINDS: dict[str, type] = {cls.kind: cls for cls in EVENT_TYPES}
