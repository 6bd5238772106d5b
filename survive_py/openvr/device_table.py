"""OpenVR device indices, classes and properties over a tracking session's devices and stations.

* **Indices**: index 0 (``k_unTrackedDeviceIndex_Hmd``) is the first HMD; other devices and the
  base stations take the next free index from 1 in the order they appear (devices when their
  configuration arrives, stations when they get a pose).  An index never changes hands: a device
  that goes away and comes back keeps it, and its class stays known while it is away, as OpenVR
  says of ``getTrackedDeviceClass``.
* **Classes** from the configuration's ``device_class`` (``hmd``, ``controller``,
  ``generic_tracker``), base stations ``TrackedDeviceClass_TrackingReference``.
* **Buttons**: the decoder's button ids (0 trigger, 1 trackpad, 2 thumbstick, 3 system, 4 A, 5 B,
  6 menu, 7 grip) as ``EVRButtonId`` (:data:`BUTTON_IDS`).
"""

from __future__ import annotations

from dataclasses import dataclass

from survive_py.openvr import constants as C
from survive_py.openvr import error_code as E

BUTTON_IDS = {0: C.k_EButton_SteamVR_Trigger, 1: C.k_EButton_SteamVR_Touchpad,
              2: C.k_EButton_IndexController_JoyStick, 3: C.k_EButton_System, 4: C.k_EButton_IndexController_A,
              5: C.k_EButton_IndexController_B, 6: C.k_EButton_ApplicationMenu, 7: C.k_EButton_Grip}
"""Decoder button id -> ``EVRButtonId``."""

BUTTON_ACTIONS = {"down": C.VREvent_ButtonPress, "up": C.VREvent_ButtonUnpress,
                  "touch": C.VREvent_ButtonTouch, "untouch": C.VREvent_ButtonUntouch}

RF_PREFIXES = ("WM", "KN")  # devices reached through an RF dongle (codename prefixes)


def button_mask(decoder_mask: int) -> int:
    """A decoder button (or touch) bit mask as an OpenVR ``ulButtonPressed`` mask."""
    out = 0
    for bit, vr in BUTTON_IDS.items():
        if decoder_mask >> bit & 1:
            out |= 1 << vr
    return out


def device_class_of(name: str, config) -> int:
    """The ``ETrackedDeviceClass`` of a configured device."""
    cls = str(getattr(config, "device_class", "")).lower()
    model = str(getattr(config, "model", "")).lower()
    if cls == "hmd" or (not cls and name == "HMD"):
        return C.TrackedDeviceClass_HMD
    if cls == "controller" or "controller" in model or "knuckles" in model:
        return C.TrackedDeviceClass_Controller
    return C.TrackedDeviceClass_GenericTracker


class PropertyString(str):
    """A string property.  pyopenvr returns ``str``; older pyopenvr returned ``bytes``, and code
    written for it calls ``.decode('utf-8')``: that returns the string itself, so both run."""

    def decode(self, encoding: str = "utf-8", errors: str = "strict") -> str:
        return str(self)


@dataclass
class Slot:
    """What sits at one index: a device (``name``: its codename) or a station (``lighthouse``)."""

    index: int
    device_class: int
    name: str | None = None
    lighthouse: int | None = None


class DeviceTable:
    """Index assignment (see the module docstring)."""

    def __init__(self) -> None:
        self.slots: dict[int, Slot] = {}
        self._by_device: dict[str, int] = {}
        self._by_station: dict[int, int] = {}

    def _free(self, want_zero: bool) -> int | None:
        if want_zero and 0 not in self.slots:
            return 0
        for i in range(1, C.k_unMaxTrackedDeviceCount):
            if i not in self.slots:
                return i
        return None

    def device_index(self, name: str, config) -> int | None:
        """The index of device ``name``, given one if new (None: all 64 taken)."""
        i = self._by_device.get(name)
        if i is None:
            cls = device_class_of(name, config)
            i = self._free(cls == C.TrackedDeviceClass_HMD)
            if i is None:
                return None
            self.slots[i] = Slot(i, cls, name=name)
            self._by_device[name] = i
        return i

    def station_index(self, lighthouse: int) -> int | None:
        i = self._by_station.get(lighthouse)
        if i is None:
            i = self._free(False)
            if i is None:
                return None
            self.slots[i] = Slot(i, C.TrackedDeviceClass_TrackingReference, lighthouse=lighthouse)
            self._by_station[lighthouse] = i
        return i

    def index_of_device(self, name: str) -> int | None:
        return self._by_device.get(name)

    def slot(self, index: int) -> Slot | None:
        try:
            return self.slots.get(int(index))
        except (TypeError, ValueError):
            return None


# ---------------------------------------------------------------------------- properties
_STRING_PROPS = frozenset({C.Prop_TrackingSystemName_String, C.Prop_ModelNumber_String, C.Prop_SerialNumber_String,
                           C.Prop_RenderModelName_String, C.Prop_ManufacturerName_String,
                           C.Prop_TrackingFirmwareVersion_String, C.Prop_HardwareRevision_String,
                           C.Prop_RegisteredDeviceType_String, C.Prop_ModeLabel_String, C.Prop_ControllerType_String})
_BOOL_PROPS = frozenset({C.Prop_DeviceIsWireless_Bool, C.Prop_DeviceIsCharging_Bool,
                         C.Prop_DeviceProvidesBatteryStatus_Bool})
_FLOAT_PROPS = frozenset({C.Prop_DeviceBatteryPercentage_Float})
_INT_PROPS = frozenset({C.Prop_DeviceClass_Int32, C.Prop_ControllerRoleHint_Int32})
PROPERTY_TYPES = {**{p: "String" for p in _STRING_PROPS}, **{p: "Bool" for p in _BOOL_PROPS},
                  **{p: "Float" for p in _FLOAT_PROPS}, **{p: "Int32" for p in _INT_PROPS}}


def check_property_type(prop: int, wanted: str) -> None:
    have = PROPERTY_TYPES.get(int(prop))
    if have is None:
        raise E.TrackedProp_UnknownProperty(f"property {prop} is not provided by survive-py")
    if have != wanted:
        raise E.TrackedProp_WrongDataType(f"property {prop} is a {have} property, not {wanted}")


def station_property(slot: Slot, station, prop: int):
    """A base station's property (``station``: a ``StationState`` or None while it has no pose)."""
    key = slot.lighthouse if slot.lighthouse is not None else -1
    gen = getattr(station, "generation", None)
    sid = getattr(station, "station_id", None)
    if prop == C.Prop_SerialNumber_String:
        return PropertyString(f"LHB-{sid:08X}" if sid is not None else f"LHB-lighthouse{key}")
    if prop == C.Prop_ModelNumber_String:
        return PropertyString(f"Lighthouse {gen}.0 base station" if gen else "Lighthouse base station")
    if prop == C.Prop_ModeLabel_String:
        return PropertyString(str(key + 1) if gen == 2 else str(key))
    if prop == C.Prop_TrackingSystemName_String:
        return PropertyString("lighthouse")
    if prop == C.Prop_DeviceClass_Int32:
        return C.TrackedDeviceClass_TrackingReference
    if prop in (C.Prop_DeviceIsWireless_Bool, C.Prop_DeviceProvidesBatteryStatus_Bool, C.Prop_DeviceIsCharging_Bool):
        return False
    raise E.TrackedProp_ValueNotProvidedByDevice(f"base station {key} does not provide property {prop}")


def device_property(slot: Slot, state, prop: int):
    """A device's property from its ``DeviceState`` (configuration, battery)."""
    cfg = state.config
    raw = getattr(cfg, "raw", None) or {}
    name = slot.name or ""
    wireless = name.startswith(RF_PREFIXES)
    if prop == C.Prop_SerialNumber_String:
        return PropertyString(cfg.serial or name)
    if prop == C.Prop_ModelNumber_String:
        return PropertyString(cfg.model or str(raw.get("model_name") or "") or str(raw.get("render_model") or "")
                              or name)
    if prop == C.Prop_ManufacturerName_String:
        m = raw.get("manufacturer")
        if not m:
            raise E.TrackedProp_ValueNotProvidedByDevice(f"{name}'s configuration names no manufacturer")
        return PropertyString(str(m))
    if prop == C.Prop_RenderModelName_String:
        m = raw.get("render_model")
        if not m:
            raise E.TrackedProp_ValueNotProvidedByDevice(f"{name}'s configuration names no render model")
        return PropertyString(str(m))
    if prop == C.Prop_TrackingSystemName_String:
        return PropertyString("lighthouse")
    if prop == C.Prop_DeviceClass_Int32:
        return slot.device_class
    if prop == C.Prop_DeviceIsWireless_Bool:
        return wireless
    if prop == C.Prop_DeviceProvidesBatteryStatus_Bool:
        return wireless or state.battery is not None
    if prop in (C.Prop_DeviceBatteryPercentage_Float, C.Prop_DeviceIsCharging_Bool):
        b = state.battery
        if b is None:
            cls = E.TrackedProp_NotYetAvailable if wireless else E.TrackedProp_ValueNotProvidedByDevice
            raise cls(f"{name} has sent no battery report")
        return float(b.percent) / 100.0 if prop == C.Prop_DeviceBatteryPercentage_Float else bool(b.charging)
    if prop == C.Prop_ControllerRoleHint_Int32:
        model = (cfg.model or "").lower()
        if "left" in model:
            return C.TrackedControllerRole_LeftHand
        if "right" in model:
            return C.TrackedControllerRole_RightHand
        return C.TrackedControllerRole_Invalid
    raise E.TrackedProp_ValueNotProvidedByDevice(f"{name} does not provide property {prop}")
