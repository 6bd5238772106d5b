"""Buttons: device bit layouts to libsurvive's button ids, and press/release/touch detection.

libsurvive's ids (``SurviveButton``): 0 trigger, 1 trackpad, 2 thumbstick, 3 system, 4 A, 5 B,
6 menu, 7 grip.  ``InputState.buttons`` / ``touches`` are bit masks over these ids.
"""

from __future__ import annotations

from decoder.events import ButtonEvent

TRIGGER, TRACKPAD, THUMBSTICK, SYSTEM, A, B, MENU, GRIP = range(8)
BUTTON_NAMES = ("trigger", "trackpad", "thumbstick", "system", "a", "b", "menu", "grip")

# wire bit -> (button id, is_touch)
WIRED_WAND = {0: (TRIGGER, False), 2: (GRIP, False), 12: (MENU, False), 13: (SYSTEM, False),
              18: (TRACKPAD, False), 20: (TRACKPAD, True)}
WIRED_TRACKER = {13: (SYSTEM, False)}
RF_WAND = {0: (TRIGGER, False), 1: (TRACKPAD, True), 2: (TRACKPAD, False), 3: (SYSTEM, False),
           4: (GRIP, False), 5: (MENU, False)}
RF_KNUCKLES = {0: (TRIGGER, False), 1: (TRACKPAD, True), 2: (THUMBSTICK, False), 3: (SYSTEM, False),
               4: (A, False), 5: (B, False), 6: (MENU, False)}
# Knuckles touch byte (0xA1 event): 0x01 trigger, 0x08 the menu/system button, 0x10 A, 0x20 B,
# 0x40 thumbstick.  libsurvive reports the 0x08 touch as the system button (id 3): the Index
# controller has no separate menu button.
KNUCKLES_TOUCH = {0: TRIGGER, 3: SYSTEM, 4: A, 5: B, 6: THUMBSTICK}


def map_bits(raw: int, mapping: dict[int, tuple[int, bool]]) -> tuple[int, int]:
    """A wire bit field to (button mask, touch mask) over libsurvive ids; unknown bits are dropped."""
    buttons = touches = 0
    for bit, (bid, touch) in mapping.items():
        if raw >> bit & 1:
            if touch:
                touches |= 1 << bid
            else:
                buttons |= 1 << bid
    return buttons, touches


class ButtonTracker:
    """Remembers a device's button and touch masks and turns new masks into ``ButtonEvent``s."""

    __slots__ = ("buttons", "touches")

    def __init__(self) -> None:
        self.buttons = 0
        self.touches = 0

    def update(self, device: str, timecode: int, buttons: int | None, touches: int | None) -> list[ButtonEvent]:
        out: list[ButtonEvent] = []
        if buttons is not None and buttons != self.buttons:
            ch = buttons ^ self.buttons
            for i in range(32):
                if ch >> i & 1:
                    out.append(ButtonEvent(device, timecode, i, "down" if buttons >> i & 1 else "up"))
            self.buttons = buttons
        if touches is not None and touches != self.touches:
            ch = touches ^ self.touches
            for i in range(32):
                if ch >> i & 1:
                    out.append(ButtonEvent(device, timecode, i, "touch" if touches >> i & 1 else "untouch"))
            self.touches = touches
        return out
