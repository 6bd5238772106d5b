"""``survive-py udev-rules [-o FILE]``: a Linux udev rules file that lets the logged-in user read
lighthouse devices (``TAG+="uaccess"``: systemd-logind grants the seat's user access, nobody else;
never a world-writable ``MODE="0666"``)."""

from __future__ import annotations

import click

RULES_NAME = "70-survive-py.rules"  # uaccess tags must be set before 73-seat-late.rules applies them


def rules_text() -> str:
    """The rules: the USB device node (libusb) and the hidraw nodes (hidapi) of every known device."""
    from decoder.devices import KNOWN_DEVICES

    lines = [
        "# survive-py: access to HTC Vive / Valve Index lighthouse devices for the logged-in user.",
        f"# Install: survive-py udev-rules | sudo tee /etc/udev/rules.d/{RULES_NAME}",
        "#          sudo udevadm control --reload-rules && sudo udevadm trigger   (then re-plug the devices)",
        "# TAG+=\"uaccess\" lets systemd-logind give the user at the seat access (no world-writable mode).",
    ]
    for (vid, pid), cls in KNOWN_DEVICES.items():
        lines.append(f"# {cls.name}")
        lines.append(f'SUBSYSTEM=="usb", ATTRS{{idVendor}}=="{vid:04x}", ATTRS{{idProduct}}=="{pid:04x}", '
                     'TAG+="uaccess"')
        lines.append(f'KERNEL=="hidraw*", SUBSYSTEM=="hidraw", ATTRS{{idVendor}}=="{vid:04x}", '
                     f'ATTRS{{idProduct}}=="{pid:04x}", TAG+="uaccess"')
    return "\n".join(lines) + "\n"


@click.command("udev-rules")
@click.option("-o", "--output", type=click.File("w"), default="-", help="Write the rules here (default: stdout).")
def udev_rules(output) -> None:
    """Print a udev rules file granting the logged-in user access to lighthouse devices (uaccess)."""
    output.write(rules_text())
