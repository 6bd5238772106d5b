"""The ``survive-py`` command line. Each subcommand lives in ``survive_py.commands.<name>``."""

from __future__ import annotations

import importlib

import click

from survive_py import __version__

# (module in survive_py.commands, attribute holding the click command or group)
_COMMANDS = [
    ("info", "info"),
    ("decode", "decode"),
    ("calibrate", "calibrate"),
    ("scene", "scene"),
    ("simulate", "simulate"),
    ("track", "track"),
]


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="survive-py")
def main() -> None:
    """survive-py: read, decode, solve and calibrate lighthouse tracking data."""


for _module, _attr in _COMMANDS:
    try:
        _mod = importlib.import_module(f"survive_py.commands.{_module}")
    except ModuleNotFoundError as exc:  # a subcommand not written yet
        if exc.name != f"survive_py.commands.{_module}":
            raise
        continue
    main.add_command(getattr(_mod, _attr))


if __name__ == "__main__":
    main()
