"""One virtual unit that outlives the command that started it (``boresight sim --detach``).

The detached ``boresight sim`` records its process ID and pty in a runtime file
of the user (``$XDG_RUNTIME_DIR/boresight/sim.json``, else
``<tempdir>/boresight-<uid>/sim.json``) and removes it when it stops. While the
file names a live bus, :func:`running_port` returns its pty, and port
``"sim"`` attaches to it instead of starting a fresh bus, so the unit keeps its
state from one command to the next. ``BORESIGHT_SIM_ATTACH=0`` turns the
attaching off (the test suite sets it: every test gets a fresh bus).
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

#: Environment variable: "0" makes port "sim" always start a fresh bus.
ATTACH_ENV = "BORESIGHT_SIM_ATTACH"


@dataclass(frozen=True)
class DetachedBus:
    """What the runtime file records about a detached virtual bus.

    Attributes
    ----------
    pid : int
        The serving ``boresight sim`` process (SIGTERM stops it).
    port : str
        Its pty, ``/dev/pts/N``.
    baud : int
        Baud rate of its servos that do not set their own, bit/s.
    """

    pid: int
    port: str
    baud: int


def runtime_path() -> Path:
    """The runtime file of this user (its folder is private to the user)."""
    base = os.environ.get("XDG_RUNTIME_DIR")
    if base and os.path.isdir(base):
        folder = Path(base) / "boresight"
    else:
        folder = Path(tempfile.gettempdir()) / f"boresight-{os.getuid()}"
    return folder / "sim.json"


def record(bus: DetachedBus) -> Path:
    """Write the runtime file for ``bus`` (atomically); its path."""
    path = runtime_path()
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.{os.getpid()}")
    partial.write_text(json.dumps(asdict(bus)))
    os.replace(partial, path)
    return path


def forget(pid: int) -> None:
    """Remove the runtime file if it names process ``pid``."""
    found = _read()
    if found is not None and found.pid == pid:
        with contextlib.suppress(FileNotFoundError):
            runtime_path().unlink()


def running() -> DetachedBus | None:
    """The detached bus the runtime file names, if that process and its pty still exist."""
    found = _read()
    if found is None or not _alive(found.pid) or not os.path.exists(found.port):
        return None
    return found


def running_port() -> str | None:
    """The pty port ``"sim"`` should attach to: the running detached bus's, unless
    ``BORESIGHT_SIM_ATTACH=0``; None means start a fresh bus."""
    if os.environ.get(ATTACH_ENV, "1") == "0":
        return None
    found = running()
    return found.port if found else None


def _read() -> DetachedBus | None:
    try:
        data = json.loads(runtime_path().read_text())
        return DetachedBus(int(data["pid"]), str(data["port"]), int(data["baud"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (its pty may be reused)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    if not os.path.exists("/proc/self/stat"):
        return True  # no /proc: the signal test is all there is
    try:
        with open(f"/proc/{pid}/stat") as file:
            return file.read().rsplit(")", 1)[1].split()[0] not in "ZX"
    except OSError:
        return False
