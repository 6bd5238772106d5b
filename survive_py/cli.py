"""The ``survive-py`` command line. Each subcommand lives in ``survive_py.commands.<name>``.

Subcommand modules import numpy, numba kernels, GTSAM, SciPy, OpenCV and the pipeline; importing
them all costs about a second.  So the group knows each subcommand by name and one-line help only,
and imports its module when that subcommand runs (or its own ``--help`` is asked for):
``survive-py --help`` imports click and nothing heavy.  A subcommand whose module (or a module it
needs) cannot be imported is an error naming it, never skipped.  Run as the process entry point, a
subcommand that runs numba kernels is imported with the garbage collector held, sets numba up
without SciPy (both :mod:`survive_py.startup`) and says once on stderr when they are being compiled (a cold cache).
"""

from __future__ import annotations

import functools
import importlib
import logging
import os
import sys
from collections.abc import Callable
from typing import Any, NamedTuple, NoReturn

import click

from survive_py import __version__


class LazyCommand(NamedTuple):
    module: str  # in survive_py.commands
    attr: str  # the click command or group in it
    short_help: str  # shown by ``survive-py --help`` without importing the module
    kernels: bool = False  # runs numba kernels: say so once when they compile (a cold cache)
    fast_exit: bool = False  # closes whatever it writes itself: skip the interpreter's teardown at exit (_exit_now)


COMMANDS: dict[str, LazyCommand] = {
    "info": LazyCommand("info", "info", "Summarise CAPTURE (usbmon pcap[.gz] or libsurvive .rec[.gz]; default: the "
                        "bundled capture).", kernels=True, fast_exit=True),
    "decode": LazyCommand("decode", "decode", "Decode CAPTURE into one event per line (JSON objects, or CSV: one "
                          "header of the union of the kinds' columns).", kernels=True, fast_exit=True),
    "calibrate": LazyCommand("calibrate", "calibrate", "Robot-cell calibration: sample poses, hand-eye (AX=XB, AX=YB), "
                             "evaluation, probe."),
    "scene": LazyCommand("scene", "scene", "Build cell obstacles from probed points and write them as SDF."),
    "simulate": LazyCommand("simulate", "simulate", "Simulate SCENE (a TOML file, see docs/simulator.md) into a usbmon "
                            "capture with ground truth.", kernels=True),
    "export": LazyCommand("export", "export", "Write the poses of POSES (survive-py track's CSV or JSONL) as a ROS 2 "
                          "MCAP: /tf (TFMessage), one transform per pose."),
    "devices": LazyCommand("devices", "devices", "List the lighthouse devices connected now (serial, model, codename, "
                           "USB id, how reached)."),
    "udev-rules": LazyCommand("udev_rules", "udev_rules", "Print a udev rules file granting the logged-in user "
                              "access to lighthouse devices (uaccess)."),
    "record": LazyCommand("record", "record", "Record live devices' USB traffic as a usbmon capture (.pcap.gz with "
                          "its .usbdevs).", kernels=True),
    "health": LazyCommand("health", "health", "Tracking health of CAPTURE: flagged hits and reflection maps per "
                          "station, OOTX, pose stability, per-device IMU bias and gravity tilt, events (lost/regained, "
                          "station moved).", kernels=True),
    "track": LazyCommand("track", "track", "Track every device of CAPTURE (default: the bundled capture): one pose per "
                         "keyframe (fusion) or per solve window (sweep).", kernels=True, fast_exit=True),
}
"""Each subcommand: its module, its command object and the one-line help ``--help`` lists (the command's
own short help, kept equal to it by ``tests/test_packaging.py``)."""


def _announcing_compiles(callback: Callable[..., Any]) -> Callable[..., Any]:
    """``callback`` that first sets up numba without SciPy (:func:`survive_py.startup.skip_blas_probe`),
    listens for numba compiles (:func:`survive_py.progress.announce_kernel_compiles`) and lets the
    garbage collector, held while the command's module was imported, run again
    (:func:`survive_py.startup.settle_gc`): when the command runs, not when its ``--help`` is shown."""

    @functools.wraps(callback)
    def run(*args: Any, **kwargs: Any) -> Any:
        from survive_py.progress import announce_kernel_compiles
        from survive_py.startup import settle_gc, skip_blas_probe

        skip_blas_probe()
        announce_kernel_compiles()
        settle_gc()  # (held while the command's module was imported)
        return callback(*args, **kwargs)

    return run


def _exit_now(code: object) -> NoReturn:
    """Leave the process at once with ``code`` (as ``sys.exit`` reads it), after flushing stdout,
    stderr and the logging handlers, without the interpreter's teardown: with numba, SciPy and numpy
    loaded that teardown (clearing some 800 modules) costs 0.15-0.35 s, a third of a warm ``info``.
    Only for commands that write nothing but stdout, stderr and files they (or click) have closed by
    now, and whose child processes have ended (``LazyCommand.fast_exit``: ``info``, ``decode`` and
    ``track``, 0.2 s of a 2.8 s 60 s replay); the atexit handlers it skips (llvmlite's and numba's
    shutdown flags, weakref finalizers) keep no data."""
    logging.shutdown()
    if code is None:
        status = 0
    elif isinstance(code, int):
        status = code
    else:
        print(code, file=sys.stderr)
        status = 1
    try:
        sys.stdout.flush()
    except (OSError, ValueError):  # a closed pipe (``| head``): what CPython's own exit says with 120
        status = status or 120
    try:
        sys.stderr.flush()
    except (OSError, ValueError):
        pass
    os._exit(status)


class LazyGroup(click.Group):
    """A group whose subcommands are imported on first use (see the module docstring)."""

    def __init__(self, *args, lazy: dict[str, LazyCommand], **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.lazy = lazy
        self.announce_compiles = False  # set while called as the process entry point (__call__)
        self.fast_exit = False  # the command that ran allows _exit_now (entry point only)

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*super().list_commands(ctx), *self.lazy})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.commands or cmd_name not in self.lazy:
            return super().get_command(ctx, cmd_name)
        spec = self.lazy[cmd_name]
        modname = f"survive_py.commands.{spec.module}"
        if spec.kernels and self.announce_compiles:
            from survive_py.startup import hold_gc

            hold_gc()  # (until the command runs: survive_py.startup)
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            what = "its module" if exc.name == modname else f"the module {exc.name!r} it needs"
            raise click.ClickException(f"the {cmd_name!r} command cannot be loaded: {what} is missing "
                                       f"({exc}); reinstall survive-py") from None
        cmd = getattr(mod, spec.attr, None)
        if not isinstance(cmd, click.Command):
            raise click.ClickException(f"the {cmd_name!r} command cannot be loaded: {modname} has no "
                                       f"click command {spec.attr!r}")
        if spec.kernels and self.announce_compiles and cmd.callback is not None:
            cmd.callback = _announcing_compiles(cmd.callback)
        self.fast_exit = spec.fast_exit and self.announce_compiles
        self.add_command(cmd, cmd_name)
        return cmd

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The command list from the lazy table, without importing any subcommand module."""
        names = self.list_commands(ctx)
        if not names:
            return
        limit = formatter.width - 6 - max(len(n) for n in names)
        rows = []
        for name in names:
            if name in self.commands:
                cmd = self.commands[name]
                if cmd.hidden:
                    continue
                help_text = cmd.get_short_help_str(limit)
            else:  # click's own shortening, on a stand-in that carries the one-line help
                help_text = click.Command(name, help=self.lazy[name].short_help).get_short_help_str(limit)
            rows.append((name, help_text))
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def __call__(self, *args, **kwargs):
        # the process entry point (console script, ``python -m``); click's CliRunner calls main()
        # directly, so tests that parse the output never see the one-time compile notice
        self.announce_compiles = True
        try:
            return super().__call__(*args, **kwargs)
        except SystemExit as exc:  # click's standalone mode always ends so, errors included
            if self.fast_exit:
                _exit_now(exc.code)
            raise
        finally:
            self.announce_compiles = self.fast_exit = False
            from survive_py.startup import settle_gc

            settle_gc()  # (a command that did not run: the collector is not left held)


@click.group(cls=LazyGroup, lazy=COMMANDS, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="survive-py")
def main() -> None:
    """survive-py: read, decode, solve and calibrate lighthouse tracking data."""
    _print_diagnostics_as_lines()


LIBRARY_LOGGERS = ("survive_py", "decoder", "solver", "calibration")


class _LineHandler(logging.Handler):
    """Library log records as ``survive-py: [warning: ]message`` lines on (the current) stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        level = "" if record.levelno < logging.WARNING else f"{record.levelname.lower()}: "
        click.echo(f"survive-py: {level}{record.getMessage()}", err=True)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A library warning as one line (``survive-py: warning: <text>``), without Python's source line."""
    click.echo(f"survive-py: warning: {message}", err=True)


def _print_diagnostics_as_lines() -> None:
    """The library reports through ``logging`` (and typed ``warnings``); the command line prints
    both, one line each, on stderr."""
    import warnings

    warnings.showwarning = _show_warning
    for name in LIBRARY_LOGGERS:
        lg = logging.getLogger(name)
        if not any(isinstance(h, _LineHandler) for h in lg.handlers):
            lg.addHandler(_LineHandler())
        lg.setLevel(logging.INFO)
        lg.propagate = False


if __name__ == "__main__":
    main()
