"""What every command shares on its command line: the help format, one-line errors, argument
types that check their value, and path checks made before any flight or training starts.

A bad value ends the command with exit status 2 and one line naming the flag, e.g.
``uav-eval: argument --episodes: must be >= 1, got 0`` — never a traceback.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn

from companion.core.errors import ConfigError

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Keeps the description's line breaks and appends ``(default: X)`` to an option's help,
    except where there is no default to show (``None``, ``False``, a flag) or the help already
    says it (``%(default)s`` or the word "default")."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if default is None or default is False or default == argparse.SUPPRESS or "default" in text:
            return text
        return super()._get_help_string(action)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with :class:`HelpFormatter` and a one-line error (``prog: message``, exit 2)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """A finite number (NaN and ±inf refused)."""
    return _number(text)


def non_negative_float(text: str) -> float:
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def fraction(text: str) -> float:
    """A finite number in [0, 1]."""
    value = _number(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must lie in [0, 1], got {text}")
    return value


def horizon_s(text: str) -> float:
    """A finite number of seconds in [0, 2]: the shield's closing horizon (``ShieldParams``)."""
    value = _number(text)
    if not 0.0 <= value <= 2.0:
        raise argparse.ArgumentTypeError(f"must lie in [0, 2] s, got {text}")
    return value


def _integer(text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    return _integer(text, 1)


def non_negative_int(text: str) -> int:
    """An integer >= 0."""
    return _integer(text, 0)


def log_level(text: str) -> str:
    """A logging level name, case-insensitive."""
    level = text.upper()
    if level not in LOG_LEVELS:
        raise argparse.ArgumentTypeError(f"expected one of {', '.join(LOG_LEVELS)}, got {text!r}")
    return level


def input_file(path: str | os.PathLike[str], flag: str) -> Path:
    """``path`` as a readable regular file, or ConfigError naming ``flag``."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{flag}: no such file: {p}")
    if not p.is_file():
        raise ConfigError(f"{flag}: not a regular file: {p}")
    if not os.access(p, os.R_OK):
        raise ConfigError(f"{flag}: not readable: {p}")
    return p


def output_file(path: str | os.PathLike[str], flag: str) -> Path:
    """``path`` as a file that can be written: not a directory, in a directory that exists
    (or can be made) and is writable. Checked before the work that produces it starts."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{flag}: is a directory, expected a file path: {p}")
    output_dir(p.parent if str(p.parent) else Path("."), flag)
    if p.exists() and not os.access(p, os.W_OK):
        raise ConfigError(f"{flag}: not writable: {p}")
    return p


def output_dir(path: str | os.PathLike[str], flag: str) -> Path:
    """``path`` as a directory that exists or is made now, and is writable."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{flag}: exists and is not a directory: {p}")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{flag}: cannot create directory {p}: {exc.strerror or exc}") from exc
    if not os.access(p, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag}: directory not writable: {p}")
    return p


class DirectoryHold:
    """This process's hold on an output directory (an exclusive ``flock`` on the directory
    itself, so nothing is written into it): a second command pointed at the same directory is
    refused instead of overwriting the first one's files as both finish. Released by
    :meth:`release`, when the object is collected (the end of the command's ``main``) or when the
    process ends, however it ends."""

    def __init__(self, path: Path, flag: str) -> None:
        import fcntl

        self.fd: int | None = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            self.release()
            raise ConfigError(f"{flag}: {path} is being written by another command now; give this one "
                              f"another directory or wait for that one to end") from exc

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    def __del__(self) -> None:
        self.release()


def host_port(text: str, lowest_port: int = 1) -> tuple[str, int] | None:
    """``HOST:PORT`` → (host, port); None unless the host is not empty and the port is a number
    in ``lowest_port``-65535 (0 lets a listening socket bind any free port). The one parser of
    addresses: each caller words its own error."""
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not lowest_port <= int(port) <= 65535:
        return None
    return host, int(port)


#: pymavlink's network schemes: the ones that listen may bind port 0 (any free port)
_LISTEN_SCHEMES = ("udp", "udpin", "tcpin")
_SEND_SCHEMES = ("udpout", "udpbcast", "tcp")


def mavlink_url(url: str, flag: str) -> str:
    """``url`` as a pymavlink connection string, or ConfigError naming ``flag``:
    ``udp:``/``udpin:``/``tcpin:HOST:PORT`` (port 0-65535), ``udpout:``/``udpbcast:``/``tcp:HOST:PORT``
    (port 1-65535), or a serial device ``/dev/NAME[,BAUD]`` (``COMn[,BAUD]`` on Windows)."""
    text = url.strip()
    device, sep, baud = text.partition(",")
    if text.startswith("/") or text.upper().startswith("COM"):
        if not device or (sep and not (baud.isdigit() and int(baud) > 0)):
            raise ConfigError(f"{flag}: expected a serial device DEVICE[,BAUD] with a positive baud rate, "
                              f"got {url!r}")
        return url
    scheme, colon, rest = text.partition(":")
    if not colon or scheme not in (*_LISTEN_SCHEMES, *_SEND_SCHEMES):
        raise ConfigError(f"{flag}: unknown link {url!r}; expected udp:, udpin:, udpout:, udpbcast:, tcp: or "
                          f"tcpin:HOST:PORT, or a serial device /dev/NAME,BAUD")
    lowest = 0 if scheme in _LISTEN_SCHEMES else 1
    if host_port(rest, lowest) is None:
        raise ConfigError(f"{flag}: expected {scheme}:HOST:PORT with a port in {lowest}-65535, got {url!r}")
    return url


def flag_overrides(args: argparse.Namespace, fields: dict[str, tuple[str | None, str]],
                   ) -> tuple[dict[str, Any], dict[tuple[str | None, str], str]]:
    """The config overrides of the flags given on this command line, and which flag set which
    field. ``fields`` maps an argparse dest to (config section, field), section None for a
    top-level field; a flag left at None keeps the config's value (store_true flags therefore
    default to None). Returns (section → {field: value} or field → value, as
    :func:`companion.core.config_file.load_config` takes them; (section, field) → ``--flag``)."""
    overrides: dict[str, Any] = {}
    given: dict[tuple[str | None, str], str] = {}
    for dest, (section, field) in fields.items():
        value = getattr(args, dest)
        if value is None:
            continue
        (overrides if section is None else overrides.setdefault(section, {}))[field] = value
        given[(section, field)] = "--" + dest.replace("_", "-")
    return overrides, given


def config_error_names_flags(message: str, root: str, flags: dict[tuple[str | None, str], str]) -> str:
    """A config error's message with each field a flag set named by that flag too:
    ``companion.mission.goal_ned_m: …`` → ``--goal (companion.mission.goal_ned_m): …``.
    ``flags`` maps (section, field) to the flag that set it (section None: a top-level field)."""
    for (section, field), flag in flags.items():
        name = f"{root}.{field}" if section is None else f"{root}.{section}.{field}"
        message = message.replace(f"{name}:", f"{flag} ({name}):").replace(f"{name}.", f"{flag} ({name}).")
    return message


@contextmanager
def stop_on_sigterm() -> Iterator[None]:
    """Within the block, SIGTERM (``kill``, a service manager, a CI timeout) stops a command the
    way Ctrl-C does: as ``KeyboardInterrupt`` in the main thread, so the command's own interrupt
    handling keeps what it has finished. Outside the main thread it changes nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


class ProgressLine:
    """A long command's progress on stderr, one line at a time (never stdout, which may carry
    ``--json -``): ``uav-soak: flying 120/1800 s (7 %, ~28 min left)``, the first at once and
    then at most one every ``interval_s``. ``done`` and ``total`` count ``unit``; the time left
    is the elapsed time scaled by what remains (a rough figure, and said to be one), given once
    a thousandth is done (before that it would scale a few milliseconds' noise)."""

    def __init__(self, prog: str, what: str, total: float, unit: str = "", interval_s: float = 15.0,
                 stream: Any = None, clock: Any = None) -> None:
        import time

        self.prog, self.what, self.total, self.unit = prog, what, float(total), unit
        self._stream = stream
        self._clock = clock or time.monotonic
        self._t0 = self._clock()
        self._interval_s = float(interval_s)
        self._last: float | None = None

    def update(self, done: float, note: str = "", force: bool = False) -> bool:
        """Print the line if ``interval_s`` has passed since the last one (or ``force``);
        returns whether it printed."""
        now = self._clock()
        if not force and self._last is not None and now - self._last < self._interval_s:
            return False
        self._last = now
        elapsed = now - self._t0
        unit = f" {self.unit}" if self.unit else ""
        text = f"{self.prog}: {self.what} {done:,.0f}/{self.total:,.0f}{unit}"
        if self.total > 0:
            text += f" ({100.0 * min(done, self.total) / self.total:.0f} %"
            if self.total / 1000.0 <= done < self.total and done > 0 and elapsed > 0:
                text += f", ~{_duration(elapsed * (self.total - done) / done)} left"
            text += ")"
        if note:
            text += f" {note}"
        print(text, file=self._stream or sys.stderr, flush=True)
        return True
