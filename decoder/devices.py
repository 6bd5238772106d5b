"""Known lighthouse USB devices: what each VID:PID is, its codename prefix (as libsurvive names
devices: ``HMD``, ``T20``, ``WM0``, ``WW0``, ``TR0``, ``KN0``) and what each IN endpoint carries."""

from __future__ import annotations

from enum import Enum
from typing import NamedTuple


class EndpointRole(Enum):
    IMU = "imu"
    LIGHT = "light"
    BUTTONS = "buttons"
    RF = "rf"  # a Watchman RF dongle: IMU, light and buttons of the paired device in one stream
    MAINBOARD = "mainboard"


class DeviceClass(NamedTuple):
    vid: int
    pid: int
    name: str
    prefix: str  # codename without the index; "HMD" has no index
    endpoints: dict[int, EndpointRole]  # endpoint number (without the direction bit) -> role
    is_hmd: bool = False
    is_rf: bool = False
    indexed: bool = True
    needs_config: bool = True  # the HMD mainboard sends no configuration: decode it at once


_E = EndpointRole
KNOWN_DEVICES: dict[tuple[int, int], DeviceClass] = {
    (0x0BB4, 0x2C87): DeviceClass(0x0BB4, 0x2C87, "Vive HMD mainboard", "HMD_MB", {1: _E.MAINBOARD}, indexed=False,
                                  needs_config=False),
    (0x0BB4, 0x030E): DeviceClass(0x0BB4, 0x030E, "Vive Pro mainboard", "HMD_MB", {1: _E.MAINBOARD}, indexed=False,
                                  needs_config=False),
    (0x28DE, 0x2000): DeviceClass(0x28DE, 0x2000, "Vive HMD IMU & LH", "HMD", {1: _E.IMU, 2: _E.LIGHT},
                                  is_hmd=True, indexed=False),
    (0x28DE, 0x2101): DeviceClass(0x28DE, 0x2101, "Watchman RF dongle", "WM", {1: _E.RF}, is_rf=True),
    (0x28DE, 0x2102): DeviceClass(0x28DE, 0x2102, "Knuckles RF dongle", "KN", {1: _E.RF}, is_rf=True),
    (0x28DE, 0x2022): DeviceClass(0x28DE, 0x2022, "Tracker (2017), wired", "TR", {1: _E.IMU, 2: _E.LIGHT, 3: _E.BUTTONS}),
    (0x28DE, 0x2300): DeviceClass(0x28DE, 0x2300, "Tracker (2018) / Index / Vive Pro / Tracker 3.0, wired", "T2",
                                  {1: _E.IMU, 3: _E.LIGHT, 4: _E.BUTTONS}),
    (0x28DE, 0x2012): DeviceClass(0x28DE, 0x2012, "Wired watchman (wand)", "WW", {1: _E.IMU, 2: _E.LIGHT, 3: _E.BUTTONS}),
}
_BY_PREFIX = {d.prefix: d for d in KNOWN_DEVICES.values()}


def device_class(vid: int, pid: int) -> DeviceClass | None:
    return KNOWN_DEVICES.get((vid, pid))


def device_class_for_codename(codename: str) -> DeviceClass | None:
    """A ``.usbdevs`` codename (``WM``, ``T2``, ``HMD``...) to its device class."""
    return _BY_PREFIX.get(codename)


class DeviceNamer:
    """Gives devices libsurvive's names: the prefix plus an index per prefix in order of first
    appearance (``WM0``, ``WM1``, ``T20``...); the HMD keeps ``HMD``."""

    def __init__(self) -> None:
        self._counts: dict[str, int] = {}
        self._names: dict[object, str] = {}

    def name(self, key: object, cls: DeviceClass) -> str:
        n = self._names.get(key)
        if n is None:
            if cls.indexed:
                i = self._counts.get(cls.prefix, 0)
                self._counts[cls.prefix] = i + 1
                n = f"{cls.prefix}{i}"
            else:
                n = cls.prefix
            self._names[key] = n
        return n
