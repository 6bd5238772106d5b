"""What an unnamed USB device is, told from its own traffic (a capture without its ``.usbdevs``).

Evidence, strongest first:

1. a device descriptor the capture holds (GET_DESCRIPTOR(DEVICE) reply: VID:PID at bytes 8..11),
   when the capture began before the device enumerated;
2. the configuration JSON the device sends through feature reports 0x10/0x11 (serial, model,
   ``device_class``, ``device_pid``) together with what its interrupt endpoints carry: Watchman
   RF reports (0x23, 0x24, 0x26) mean an RF dongle (``KN`` when the paired device is a Knuckles /
   Index controller, else ``WM``); light reports (0x21, 0x25, 0x27, 0x28) on endpoint 3 or any
   report on endpoint 4 mean the 2018 layout (``T2``: 2018 tracker, Index HMD and controllers,
   Vive Pro); light on endpoint 2 means the 2016/2017 layout (``HMD``, ``TR`` or ``WW``), told
   apart by the configuration's ``device_pid`` or else its class.

A wired device whose configuration has arrived but whose light has not yet shown its layout is
decided after ``WAIT_REPORTS`` further interrupt reports from the configuration alone (a Knuckles
is ``T2``; otherwise the ``device_pid`` it names if that is a known wired device, else ``T2``).
Devices that never send a configuration (the Vive HMD's mainboard) stay unidentified: only the
``.usbdevs`` companion can name them.
"""

from __future__ import annotations

from decoder.config import ConfigAssembler, DeviceConfig
from decoder.devices import DeviceClass, device_class
from decoder.errors import ConfigError
from decoder.frames import Direction, RawFrame, TransferType

VALVE_VID = 0x28DE
RF_REPORTS = frozenset({0x23, 0x24, 0x26})
LIGHT_REPORTS = frozenset({0x21, 0x25, 0x27, 0x28})
WAIT_REPORTS = 200
_LAYOUT_2018_PID = 0x2300
_LAYOUT_2016_PIDS = {"hmd": 0x2000, "tracker": 0x2022, "controller": 0x2012}
_RF_PID = {True: 0x2102, False: 0x2101}  # knuckles?


def _is_knuckles(cfg: DeviceConfig) -> bool:
    model = cfg.model.lower()
    return "knuckles" in model or ("index" in model and "controller" in model)


class DeviceIdentifier:
    """Collects one unnamed device's evidence; ``decide()`` gives its ``DeviceClass`` or None.

    ``controls`` keeps the control frames seen so far (to be replayed into the decoder once the
    device is known: the IMU range modes and the configuration come before the data);
    ``reports_before`` counts the interrupt reports seen before the decision."""

    def __init__(self) -> None:
        self.config: DeviceConfig | None = None
        self.descriptor: tuple[int, int] | None = None
        self.controls: list[tuple[int, RawFrame]] = []
        self.reports_before = 0
        self._assembler = ConfigAssembler()
        self._rf = False
        self._layout: str | None = None  # "2018" or "2016" once light or buttons showed it
        self._after_config = 0

    def see_control(self, item: tuple[int, RawFrame]) -> None:
        frame = item[1]
        self.controls.append(item)
        if frame.status < 0 or frame.transfer != TransferType.CONTROL or frame.direction != Direction.IN:
            return
        setup, data = frame.setup or b"", frame.data
        if len(setup) >= 4 and setup[1] == 0x06 and setup[3] == 0x01 and len(data) >= 12 and data[1] == 0x01:
            self.descriptor = (data[8] | data[9] << 8, data[10] | data[11] << 8)
        elif len(setup) >= 4 and setup[3] == 0x03 and data and data[0] in (0x10, 0x11) and self.config is None:
            try:
                self.config = self._assembler.feed(data)
            except ConfigError:
                self._assembler.reset()

    def see_report(self, endpoint: int, report_id: int, count: int = 1) -> None:
        """``count`` interrupt IN reports on ``endpoint`` (without the direction bit) starting with
        ``report_id`` (after the control frames of the same stretch)."""
        self.reports_before += count
        if self.config is not None:
            self._after_config += count
        if endpoint == 1 and report_id in RF_REPORTS:
            self._rf = True
        elif (endpoint == 3 and report_id in LIGHT_REPORTS) or endpoint == 4:
            self._layout = self._layout or "2018"
        elif endpoint == 2 and report_id in LIGHT_REPORTS:
            self._layout = self._layout or "2016"

    def decide(self) -> DeviceClass | None:
        if self.descriptor is not None:
            cls = device_class(*self.descriptor)
            if cls is not None:
                return cls
        cfg = self.config
        if cfg is None:
            return None
        if self._rf:
            return device_class(VALVE_VID, _RF_PID[_is_knuckles(cfg)])
        if self._layout == "2018":
            return device_class(VALVE_VID, _LAYOUT_2018_PID)
        if self._layout == "2016":
            named = device_class(VALVE_VID, cfg.pid)
            if named is not None and named.pid in _LAYOUT_2016_PIDS.values():
                return named
            cls_name = cfg.device_class.lower()
            key = "hmd" if cls_name == "hmd" else "tracker" if "tracker" in cls_name else "controller"
            return device_class(VALVE_VID, _LAYOUT_2016_PIDS[key])
        if self._after_config < WAIT_REPORTS:
            return None
        if _is_knuckles(cfg):
            return device_class(VALVE_VID, _LAYOUT_2018_PID)
        named = device_class(VALVE_VID, cfg.pid)
        if named is not None and not named.is_rf and named.needs_config:
            return named
        return device_class(VALVE_VID, _LAYOUT_2018_PID)
