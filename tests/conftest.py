"""Suite-wide fixtures: every test must close the ports and processes it opened; one
test runs on every backend (the in-process bus, the pty bus, hardware)."""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import dynamixel_sdk as sdk
import pytest
import serial

from boresight import config
from boresight.sim import VirtualBus
from boresight.sim.inprocess import FakeClock, InProcessBus


def _open_ttys() -> set[str]:
    """Targets of this process's open file descriptors that are ttys or ptys."""
    found = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith(("/dev/pts", "/dev/ptmx", "/dev/tty")):
            found.add(f"{fd}->{target}")
    return found


def _children() -> set[int]:
    """PIDs of live child processes of this process."""
    pid = os.getpid()
    kids = set()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as file:
                fields = file.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            kids.add(int(entry))
    return kids


# -- units (imported here, not at the top: the block stays apart from the port fixtures) --


@pytest.fixture(scope="session")
def default_unit():
    """The default config's pan-tilt unit (offsets, +-170 deg pan, -60..85 deg tilt)."""
    from boresight import config
    from boresight.unit import pantilt_from_settings

    return pantilt_from_settings(config.load(None))


@pytest.fixture(scope="session")
def wide_unit():
    """A general unit: tilted and moved mount, all three offsets, tilt up to 89.5 deg
    (where the pan speed per unit boresight speed reaches 1/sin(0.5 deg))."""
    import math

    import numpy as np

    from boresight import geometry
    from boresight.kinematics import PanTilt

    return PanTilt(
        world_from_mount=geometry.transform_from(geometry.matrix_from_rpy([0.1, -0.2, 0.7]),
                                                 [0.3, -0.1, 1.2]),
        tilt_axis_in_pan=np.array([0.01, 0.0, 0.05]),
        boresight_in_tilt=np.array([0.04, 0.01, 0.02]),
        pan_limits=(-3.1, 3.1), tilt_limits=(-1.2, math.radians(89.5)))


@pytest.fixture(autouse=True)
def no_leaked_ports_or_processes():
    """Fail a test that leaves a pty/serial fd or a child process behind."""
    ttys_before, kids_before = _open_ttys(), _children()
    yield
    deadline = time.monotonic() + 2.0
    while True:
        multiprocessing.active_children()  # reap finished multiprocessing children
        leaked_ttys = _open_ttys() - ttys_before
        leaked_kids = _children() - kids_before
        if not (leaked_ttys or leaked_kids) or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert not leaked_ttys, f"test left ports open: {sorted(leaked_ttys)}"
    assert not leaked_kids, f"test left child processes running: {sorted(leaked_kids)}"


# -- one test, every backend (python-can's Back2BackTestCase pattern) ---------------------

class HookedPortHandler(sdk.PortHandler):
    """The SDK's port handler with the driver's two hooks: ``open_serial`` opens the
    port (default ``serial.Serial``), ``clock_s`` is its clock (default the SDK's);
    a reply may take ``reply_margin_ms`` past its wire time."""

    def __init__(self, port_name: str, reply_margin_ms: float, *,
                 open_serial: Callable[..., serial.SerialBase] | None = None,
                 clock_s: Callable[[], float] | None = None):
        super().__init__(port_name)
        self.reply_margin_ms = reply_margin_ms
        self.open_serial = open_serial or serial.Serial
        self.clock_s = clock_s

    def setupPort(self, cflag_baud: int) -> bool:  # noqa: N802 - the SDK's names
        if self.is_open:
            self.closePort()
        self.ser = self.open_serial(port=self.port_name, baudrate=self.baudrate, bytesize=8,
                                    timeout=0)
        self.is_open = True
        self.ser.reset_input_buffer()
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True

    def getCurrentTime(self) -> float:  # noqa: N802
        return super().getCurrentTime() if self.clock_s is None else self.clock_s() * 1000.0

    def setPacketTimeout(self, packet_length: int) -> None:  # noqa: N802
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * packet_length + self.reply_margin_ms


#: Reply allowance of the SDK ports tests open, ms: generous, so a descheduled client
#: on a loaded machine never misses a reply that is there (a lost one costs this long).
TEST_REPLY_MARGIN_MS = 100.0


@pytest.fixture
def open_sdk_port() -> Iterator[Callable[..., HookedPortHandler]]:
    """``open_sdk_port(port_name, baud=1_000_000, *, open_serial=None, clock_s=None,
    reply_margin_ms=TEST_REPLY_MARGIN_MS)``: an SDK port handler, open; the fixture
    closes whatever the test left open."""
    opened: list[HookedPortHandler] = []

    def open_port(port_name: str, baud: int = 1_000_000, *,
                  reply_margin_ms: float = TEST_REPLY_MARGIN_MS, **hooks) -> HookedPortHandler:
        port = HookedPortHandler(port_name, reply_margin_ms, **hooks)
        port.baudrate = baud
        assert port.openPort()
        opened.append(port)
        return port

    yield open_port
    for port in opened:
        if port.is_open:
            port.closePort()


@dataclass
class Backend:
    """One wire a test runs over.

    Attributes
    ----------
    name : str
        ``"inprocess"``, ``"pty"`` or ``"hardware"``.
    settings : config.Settings
        The unit: the test's (``backend_settings``) on a simulator, the config's
        (``BORESIGHT_CONFIG``) on hardware.
    port : str
        The port name to open.
    bus : InProcessBus or VirtualBus or None
        The simulator's control API (spy logs, registers, faults); None on hardware.
    open_serial : callable or None
        The port handler's hook that opens the port (None: ``serial.Serial``).
    clock_s : callable () -> float
        The backend's clock, s (virtual time in process), the port handler's other hook.
    sleep : callable (float) -> None
        Sleeps on that clock, s.
    tolerance_ticks : int
        How far a servo may stop from its goal (a loaded servo stops short).
    """

    name: str
    settings: config.Settings
    port: str
    bus: InProcessBus | VirtualBus | None
    open_serial: Callable[..., serial.SerialBase] | None = None
    clock_s: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] = time.sleep
    tolerance_ticks: int = 0

    @property
    def hooks(self) -> dict:
        """The keyword arguments that plug a port handler into this backend."""
        return {"open_serial": self.open_serial, "clock_s": self.clock_s}


@pytest.fixture
def backend_settings() -> config.Settings:
    """The unit the simulated backends emulate (a module overrides it for another)."""
    return config.from_dict({
        "joints": {"pan": {"id": 1, "min_deg": -170.0, "max_deg": 170.0},
                   "tilt": {"id": 2, "min_deg": -60.0, "max_deg": 85.0}},
        "sim": {"timing": "instant"}}, "test.toml")


@pytest.fixture(params=["inprocess", "pty", pytest.param("hardware", marks=pytest.mark.hardware)])
def backend(request, backend_settings) -> Iterator[Backend]:
    """Each backend in turn: the in-process bus on a fake clock, the pty bus in its own
    process, and the adapter ``BORESIGHT_PORT`` names (skipped without it)."""
    settings = backend_settings
    if request.param == "inprocess":
        clock = FakeClock()
        with InProcessBus(settings.sim, settings.bus.baud, clock) as bus:
            yield Backend("inprocess", settings, bus.port, bus, bus.open_serial, bus.clock_s,
                          clock.sleep)
    elif request.param == "pty":
        with VirtualBus(settings.sim, settings.bus.baud) as bus:
            yield Backend("pty", settings, bus.port, bus)
    else:
        port = os.environ.get("BORESIGHT_PORT")
        if not port:
            pytest.skip("set BORESIGHT_PORT to a Dynamixel adapter to run on hardware")
        yield Backend("hardware", config.load(), port, None, tolerance_ticks=8)

# -- the loop: shared factories of the ticker, controller, tracking and script tests


class SteppingClock:
    """A monotonic clock that moves only when slept on, worked on or read.

    ``overshoot_s`` models time.sleep waking late; every read costs ``read_cost_s``
    so a spin loop on it terminates.
    """

    def __init__(self, overshoot_s: float = 0.0, read_cost_s: float = 1e-7):
        self.now = 1000.0
        self.overshoot_s = overshoot_s
        self.read_cost_s = read_cost_s
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        self.now += self.read_cost_s
        return self.now

    def sleep(self, duration_s: float) -> None:
        self.sleeps.append(duration_s)
        self.now += duration_s + self.overshoot_s

    def work(self, duration_s: float) -> None:
        self.now += duration_s


class TickRecorder:
    """An ``on_tick`` hook that keeps every record (and can interrupt at a tick)."""

    def __init__(self, interrupt_at: int | None = None):
        self.records = []
        self.interrupt_at = interrupt_at

    def __call__(self, record):
        self.records.append(record)
        if len(self.records) == self.interrupt_at:
            raise KeyboardInterrupt

    @property
    def sent(self):
        """The goal ticks of every tick that wrote, shape (writes, 2)."""
        import numpy as np

        return np.array([r.goal_ticks for r in self.records if r.wrote]).reshape(-1, 2)


def _instant_settings(**sections):
    """The packaged unit with ``instant`` bus timing and section overrides
    (``controller={"rate_hz": 200.0}``)."""
    from pathlib import Path

    from boresight import config

    packaged = Path(config.__file__).parent / "data" / "pantilt.toml"
    data = config.tomllib.loads(packaged.read_text())
    data["sim"]["timing"] = "instant"
    for section, values in sections.items():
        data.setdefault(section, {}).update(values)
    return config.from_dict(data, "test")


def _make_controller(settings, driver, pantilt, **loop_options):
    """A Controller on ``settings``' options; ``loop_options`` as Controller takes them
    (``clock``, ``sleep``, ``log``, ``on_tick``)."""
    from boresight.controller import Controller
    from boresight.unit import controller_options_from_settings

    return Controller(controller_options_from_settings(settings), driver, pantilt,
                      **loop_options)


@pytest.fixture
def stepping_clock():
    """The :class:`SteppingClock` class: call it for a clock
    (``stepping_clock(overshoot_s=3e-4)``)."""
    return SteppingClock


@pytest.fixture
def tick_recorder():
    """The :class:`TickRecorder` class: call it for an ``on_tick`` hook."""
    return TickRecorder


@pytest.fixture
def instant_settings():
    """A factory of the packaged unit's settings with instant bus timing and overrides."""
    return _instant_settings


@pytest.fixture
def make_controller():
    """A factory of controllers: ``make_controller(settings, driver, pantilt, **options)``."""
    return _make_controller


@pytest.fixture
def write_script(tmp_path):
    """A factory: write dedented TOML ``text`` to ``folder / name`` (default the test's
    tmp_path, ``s.toml``) and return the path."""
    import textwrap

    def write(text: str, name: str = "s.toml", folder=None):
        path = (tmp_path if folder is None else folder) / name
        path.write_text(textwrap.dedent(text))
        return path

    return write
