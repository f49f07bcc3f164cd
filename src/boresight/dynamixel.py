"""The Dynamixel driver: goals out, present state back, through ``dynamixel-sdk``.

This is the only module that imports ``dynamixel_sdk``. It speaks to a real
adapter (``/dev/ttyUSB0``, ``COM3``) or, with the port ``"sim"``, to a
:class:`boresight.sim.VirtualBus` it starts on a pseudo-terminal: the same code
either way.

Layers:

- :class:`Bus`: one open port and the SDK's packet handler. :meth:`Bus.call` is
  the one place where the SDK's ``(result, error)`` codes become exceptions of
  :mod:`boresight.errors`, with bounded retries of transient faults and the
  SDK's ``port.is_using`` flag reset whatever happens.
- :class:`Driver`: the configured pan-tilt pair: identify, configure, rad <->
  ticks, one Sync Write of goals and one (Fast) Sync Read of present state per
  tick, the torque policy on exit.
- :func:`scan` and :meth:`Bus.reboot` for the ``scan`` and ``reboot`` verbs.

Every address comes from :mod:`boresight.servo_models` (the SDK's control
tables). A joint's ``direction`` is applied here, in software, so ticks in
configs and in ``boresight status`` are always the servo's own (Drive Mode's
reverse bit is kept clear).
"""

from __future__ import annotations

import errno
import logging
import math
import os
import select
import struct
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
from dynamixel_sdk.port_handler import LATENCY_TIMER, PortHandler
from dynamixel_sdk.protocol2_packet_handler import (
    ERRBIT_ALERT,
    ERRNUM_CRC,
    PKT_ID,
    PKT_LENGTH_H,
    PKT_LENGTH_L,
    PKT_PARAMETER0,
    Protocol2PacketHandler,
)
from dynamixel_sdk.robotis_def import (
    BROADCAST_ID,
    COMM_NOT_AVAILABLE,
    COMM_PORT_BUSY,
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    COMM_TX_ERROR,
    COMM_TX_FAIL,
    MAX_ID,
)

from boresight import config
from boresight.errors import BusError, BusTimeout, ConfigError, ServoError, UnreachableTarget
from boresight.servo_models import (
    ACCELERATION_UNIT_RAD_S2,
    VELOCITY_UNIT_RAD_S,
    ServoModel,
    model_by_number,
)

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows has no advisory locks
    fcntl = None

if TYPE_CHECKING:
    from boresight.sim import VirtualBus

T = TypeVar("T")
log = logging.getLogger(__name__)

POSITION_MODE = 3
EXTENDED_POSITION_MODE = 4
#: Extended Position Control Mode range, ticks (e-Manual: -256 .. 256 rev).
EXTENDED_RANGE_TICKS = 1_048_575
#: Drive Mode bits the driver owns: Normal/Reverse (bit 0), time-based profile (bit 2).
DRIVE_MODE_REVERSE = 0x01
DRIVE_MODE_TIME_BASED = 0x04
#: Largest Profile Acceleration the X series accepts.
MAX_PROFILE_ACCELERATION = 32767
#: Status Return Level at which every instruction gets a reply.
STATUS_RETURN_ALL = 2
#: How long a rebooted servo may take to answer a ping again, s.
REBOOT_TIMEOUT_S = 3.0
#: Factory baud of the X series; ``scan`` tries it besides the configured one.
FACTORY_BAUD = 57600
#: How long before a reply can first be complete the driver stops sleeping and lets
#: the SDK poll for it (a sleep may wake this late), s.
REPLY_WAKE_MARGIN_S = 200e-6
#: Allowance past a reply's wire time on a virtual bus this driver started, ms: a
#: servo never answers late, so only a dropped reply (a fault) waits this long.
SIM_REPLY_MARGIN_MS = 250.0
#: Where Linux shows a USB serial adapter's latency timer (FTDI).
SYSFS_USB_SERIAL = "/sys/bus/usb-serial/devices"

# The status packet's error numbers (e-Manual, Protocol 2.0), bits 0..6.
STATUS_ERRORS = {1: "result fail", 2: "instruction error", 3: "CRC error",
                 4: "data range error", 5: "data length error", 6: "data limit error",
                 7: "access error"}
# Hardware Error Status bits (e-Manual, X series).
HARDWARE_ERRORS = {0: "input voltage", 1: "motor hall sensor", 2: "overheating",
                   3: "motor encoder", 4: "electrical shock", 5: "overload"}

_TRANSIENT = frozenset({COMM_RX_TIMEOUT, COMM_RX_CORRUPT, COMM_TX_FAIL})
_COMM_TEXT = {COMM_RX_TIMEOUT: "no reply", COMM_RX_CORRUPT: "corrupt or incomplete reply",
              COMM_TX_FAIL: "failed to send the instruction",
              COMM_TX_ERROR: "instruction packet too long",
              COMM_PORT_BUSY: "port in use by another call",
              COMM_NOT_AVAILABLE: "instruction not available"}
_SDK_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600,
              1_000_000, 1_152_000, 2_000_000, 2_500_000, 3_000_000, 3_500_000, 4_000_000)
_latency_warned: set[str] = set()


def hardware_error_names(bits: int) -> list[str]:
    """The Hardware Error Status ``bits`` by name (``["overheating", "overload"]``)."""
    names = [name for bit, name in HARDWARE_ERRORS.items() if bits >> bit & 1]
    unknown = bits & ~sum(1 << bit for bit in HARDWARE_ERRORS)
    if unknown:
        names.append(f"unknown bits 0x{unknown:02x}")
    return names


def describe_hardware_error(bits: int) -> str:
    """``"overheating, overload"`` for Hardware Error Status ``bits``; ``"none"`` for 0."""
    return ", ".join(hardware_error_names(bits)) or "none"


def describe_status_error(error: int) -> str:
    """The status packet's error byte in words (``"data limit error, alert"``)."""
    parts = []
    number = error & ~ERRBIT_ALERT
    if number:
        parts.append(STATUS_ERRORS.get(number, f"unknown error {number}"))
    if error & ERRBIT_ALERT:
        parts.append("alert (hardware error latched)")
    return ", ".join(parts) or "none"


def latency_timer_ms(port: str, sysfs_root: str = SYSFS_USB_SERIAL) -> int | None:
    """The USB latency timer of a Linux FTDI adapter behind ``port``, ms; None if unknown.

    ``port`` may be a symlink (``/dev/serial/by-id/...``); only the tty name matters.
    """
    tty = os.path.basename(os.path.realpath(port))
    try:
        with open(os.path.join(sysfs_root, tty, "latency_timer"), encoding="ascii") as file:
            return int(file.read().strip())
    except (OSError, ValueError):
        return None


def warn_latency_timer(port: str, sysfs_root: str = SYSFS_USB_SERIAL) -> bool:
    """Warn once per port if its FTDI latency timer is above 1 ms; True if it warned."""
    latency_ms = latency_timer_ms(port, sysfs_root)
    if latency_ms is None or latency_ms <= 1 or port in _latency_warned:
        return False
    _latency_warned.add(port)
    tty = os.path.basename(os.path.realpath(port))
    log.warning("%s: USB latency timer is %d ms, so every reply waits up to that long; fix: "
                "echo 1 | sudo tee %s/%s/latency_timer", port, latency_ms, sysfs_root, tty)
    return True


class _PortHandler(PortHandler):
    """The SDK's port handler, waiting for a reply as long as the port needs.

    The SDK allows the wire time plus ``2 * LATENCY_TIMER + 2`` ms, with the FTDI
    default of 16 ms, so every lost reply costs 34 ms; here the allowance past
    the wire time is ``reply_margin_ms`` (see :meth:`Bus._reply_margin_ms`).
    """

    def __init__(self, port_name: str, reply_margin_ms: float):
        super().__init__(port_name)
        self.reply_margin_ms = reply_margin_ms

    def setPacketTimeout(self, packet_length: int) -> None:  # noqa: N802 - the SDK's name
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * packet_length + self.reply_margin_ms


def _comm_error(result: int, what: str, where: str, bus: str) -> BusError:
    """The exception for an SDK communication result (never COMM_SUCCESS)."""
    text = _COMM_TEXT.get(result, f"SDK result {result}")
    message = f"{what}: {text} from {where} on {bus}"
    return BusTimeout(message) if result == COMM_RX_TIMEOUT else BusError(message)


def _status_error(error: int, what: str, where: str, servo_id: int) -> ServoError:
    """The exception for a status packet whose error number is not 0."""
    return ServoError(f"{what}: {where} answered {describe_status_error(error)} "
                      f"(error byte 0x{error:02x})", servo_id, status_error=error)


def _to_bytes(value: int, size: int) -> bytes:
    return int(value).to_bytes(size, "little", signed=value < 0)


def _from_bytes(data: bytes | Sequence[int], size: int) -> int:
    # 1-byte items are unsigned; 2- and 4-byte ones are read signed (positions,
    # velocities, currents); the unsigned ones this driver reads stay below 2**15.
    return int.from_bytes(bytes(data), "little", signed=size > 1)


@dataclass(frozen=True)
class ScanEntry:
    """One servo found by :func:`scan`.

    Attributes
    ----------
    servo_id : int
        Bus ID.
    model_number : int
        Model Number register.
    model_name : str or None
        The ROBOTIS name if boresight supports the model, else None.
    firmware : int
        Firmware Version register.
    baud : int
        The baud it answered at, bit/s.
    """

    servo_id: int
    model_number: int
    model_name: str | None
    firmware: int
    baud: int


class Bus:
    """One serial port speaking Dynamixel Protocol 2.0 through the SDK.

    Parameters
    ----------
    port : str
        A device (``/dev/ttyUSB0``, ``/dev/serial/by-id/...``, ``COM3``) or
        ``"sim"``: start a :class:`~boresight.sim.VirtualBus` from ``sim_settings``
        and use its pty.
    baud : int
        Baud rate, bit/s.
    retries : int
        Extra attempts of an instruction after a transient fault (no reply,
        corrupt reply, CRC error reported by the servo).
    sim_settings : config.SimSettings or None
        The virtual bus to start for ``port="sim"``.
    sysfs_root : str
        Where to look up a USB adapter's latency timer (Linux).
    """

    def __init__(self, port: str, baud: int, *, retries: int = 0,
                 sim_settings: config.SimSettings | None = None,
                 sysfs_root: str = SYSFS_USB_SERIAL):
        if port == "sim" and sim_settings is None:
            raise ConfigError("port 'sim' needs sim settings")
        self.requested_port = port
        self.baud = baud
        self.retries = retries
        self.sim_settings = sim_settings
        self.sysfs_root = sysfs_root
        self.sim: VirtualBus | None = None
        self.port_name = port
        #: Retries spent so far (every extra attempt of any instruction).
        self.retry_count = 0
        #: Servo IDs whose latest status packet carried the alert bit.
        self.alerts: set[int] = set()
        self.packet_handler = Protocol2PacketHandler()
        self.port_handler: PortHandler | None = None
        self._fileno: int | None = None

    @classmethod
    def from_settings(cls, settings: config.Settings, port: str | None = None) -> Bus:
        """The bus of ``settings`` (``port`` overrides ``settings.bus.port``)."""
        return cls(port or settings.bus.port, settings.bus.baud,
                   retries=settings.bus.retries, sim_settings=settings.sim)

    def __enter__(self) -> Bus:
        self.open()
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()

    def __str__(self) -> str:
        return f"{self.port_name} at {self.baud} bit/s"

    def open(self) -> None:
        """Open the port (starting the virtual bus first for ``"sim"``).

        Raises
        ------
        BusError
            Port missing, permission denied, busy, or the baud unsupported.
        """
        if self.requested_port == "sim":
            from boresight.sim import VirtualBus, detached

            self.port_name = detached.running_port()  # `boresight sim --detach`, if it runs
            if self.port_name is None:
                self.sim = VirtualBus(self.sim_settings, self.baud)
                self.sim.start()
                self.port_name = self.sim.port
        try:
            self.port_handler = _PortHandler(self.port_name, self._reply_margin_ms())
            self.set_baud(self.baud)
        except BaseException:
            self.close()
            raise
        warn_latency_timer(self.port_name, self.sysfs_root)

    def _reply_margin_ms(self) -> float:
        """How long past its wire time a reply may take before it counts as lost, ms.

        On an adapter: twice its latency timer (read from sysfs where Linux shows
        it, else the SDK's FTDI default of 16 ms) plus 2 ms, as the SDK reckons. On
        the virtual bus this driver started: :data:`SIM_REPLY_MARGIN_MS` plus twice
        the bus's simulated USB latency, so that a loaded machine delaying the pty
        (or descheduling the SDK's polling) is never taken for a lost reply.
        """
        if self.sim is not None:
            return SIM_REPLY_MARGIN_MS + 2.0 * self.sim_settings.usb_latency_ms
        latency_ms = latency_timer_ms(self.port_name, self.sysfs_root)
        return 2.0 * (LATENCY_TIMER if latency_ms is None else latency_ms) + 2.0

    def set_baud(self, baud: int) -> None:
        """(Re)open the port at ``baud`` bit/s and lock it against other programs."""
        if baud not in _SDK_BAUDS:
            raise ConfigError(f"dynamixel-sdk cannot open a port at {baud} bit/s; "
                              f"use one of {', '.join(map(str, _SDK_BAUDS))}")
        try:
            self.port_handler.setBaudRate(baud)
        except OSError as error:
            raise self._open_error(error) from None
        self.baud = baud
        # POSIX serial ports can be waited on with select (Windows' cannot).
        self._fileno = self.port_handler.ser.fileno() if os.name == "posix" else None
        if fcntl is not None:
            try:
                fcntl.flock(self._fileno, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                self.port_handler.closePort()
                raise BusError(f"port {self.port_name} is busy: another program has it "
                               f"open (close it, or pick another --port)") from None

    def _open_error(self, error: OSError) -> BusError:
        code = error.errno
        if code == errno.ENOENT:
            return BusError(f"port {self.port_name} not found: is the adapter plugged in? "
                            f"(see ls /dev/serial/by-id/, or use --port sim)")
        if code == errno.EACCES:
            return BusError(f"permission denied on port {self.port_name}: add yourself to "
                            f"the dialout group (sudo usermod -aG dialout $USER), then log "
                            f"in again")
        if code == errno.EBUSY:
            return BusError(f"port {self.port_name} is busy: another program has it open")
        return BusError(f"cannot open port {self.port_name}: {error}")

    def close(self) -> None:
        """Close the port and stop the virtual bus this bus started; idempotent."""
        try:
            if self.port_handler is not None and self.port_handler.is_open:
                self.port_handler.closePort()
        finally:
            self.port_handler = self._fileno = None
            if self.sim is not None:
                sim, self.sim = self.sim, None
                sim.stop()

    def guarded(self, attempt: Callable[[], T]) -> T:
        """Run one SDK call; whatever happens (errors, Ctrl-C), clear ``is_using``.

        The SDK sets ``port.is_using`` on send and clears it only on its normal
        paths, so an exception in between would make every later call fail with
        "Port is in use".
        """
        try:
            return attempt()
        except OSError as error:
            raise BusError(f"port {self.port_name} failed: {error}") from None
        finally:
            if self.port_handler is not None:
                self.port_handler.is_using = False

    def call(self, attempt: Callable[[], tuple[T, int, int]], what: str, where: str,
             servo_id: int | None = None, retries: int | None = None) -> T:
        """Run an SDK exchange, retrying transient faults; the one place SDK codes
        become boresight errors.

        Parameters
        ----------
        attempt : callable
            One exchange: returns ``(value, result, error)`` as the SDK does.
        what : str
            The instruction, for messages (``"read of Present Position"``).
        where : str
            Who it went to, for messages (``"servo 1 (pan)"``).
        servo_id : int or None
            The servo whose status byte ``error`` is (None for group instructions,
            whose callers check each servo with :meth:`check_status`).
        retries : int or None
            Extra attempts (default: the bus's).

        Returns
        -------
        The attempt's value.

        Raises
        ------
        BusTimeout
            No reply, after every retry.
        BusError
            Corrupt reply, send failure or port failure.
        ServoError
            The status packet carried an error number.
        """
        retries = self.retries if retries is None else retries
        for attempt_number in range(retries + 1):
            value, result, error = self.guarded(attempt)
            if result == COMM_SUCCESS:
                if servo_id is None:
                    return value
                try:
                    self.check_status(servo_id, error, what, where)
                    return value
                except ServoError:
                    if error & ~ERRBIT_ALERT != ERRNUM_CRC or attempt_number == retries:
                        raise
            elif result not in _TRANSIENT or attempt_number == retries:
                raise _comm_error(result, what, where, str(self))
            self.retry_count += 1
        raise AssertionError("unreachable")  # pragma: no cover

    def sleep_until_reply(self, wire_bytes: int) -> None:
        """Sleep while a reply cannot be complete yet, then leave the rest to the SDK.

        The SDK busy-waits for a reply (reads with timeout 0). A request and its
        reply of ``wire_bytes`` in all take at least their wire time after the SDK
        sent the request, so until shortly before that the driver sleeps on the
        port instead (waking at once if bytes come sooner), leaving the CPU to
        other work: on two cores, the virtual bus that is producing the reply.

        Parameters
        ----------
        wire_bytes : int
            Bytes of the request just sent plus the reply (stuffing aside).
        """
        if self._fileno is None:
            return
        port = self.port_handler
        sleep_s = (port.tx_time_per_byte * wire_bytes - port.getTimeSinceStart()) / 1000.0 \
            - REPLY_WAKE_MARGIN_S
        if sleep_s > 0:
            select.select([self._fileno], [], [], sleep_s)

    def check_status(self, servo_id: int, error: int, what: str, where: str) -> None:
        """Note the alert bit of a status byte; raise :class:`ServoError` on an error number."""
        if error & ERRBIT_ALERT:
            self.alerts.add(servo_id)
        else:
            self.alerts.discard(servo_id)
        if error & ~ERRBIT_ALERT:
            raise _status_error(error, what, where, servo_id)

    def ping(self, servo_id: int, where: str, retries: int | None = None) -> int:
        """Ping one servo; its Model Number."""
        ph, port = self.packet_handler, self.port_handler
        return self.call(lambda: ph.ping(port, servo_id), "ping", where, servo_id, retries)

    def read_items(self, servo_id: int, model: ServoModel, names: Iterable[str],
                   where: str) -> dict[str, int]:
        """Read control-table items with one Read instruction spanning them all."""
        items = {name: model.item(name) for name in names}
        start = min(item.address for item in items.values())
        length = max(item.address + item.size for item in items.values()) - start
        ph, port = self.packet_handler, self.port_handler

        def attempt() -> tuple[list[int], int, int]:
            data, result, error = ph.readTxRx(port, servo_id, start, length)
            if result == COMM_SUCCESS and len(data) != length and not error & ~ERRBIT_ALERT:
                return data, COMM_RX_CORRUPT, error
            return data, result, error

        data = self.call(attempt, f"read of {', '.join(items)}", where, servo_id)
        return {name: _from_bytes(data[item.address - start:item.address - start + item.size],
                                  item.size) for name, item in items.items()}

    def write_items(self, servo_id: int, model: ServoModel, values: dict[str, int],
                    where: str) -> None:
        """Write adjacent control-table items in one Write instruction, so the servo
        never sees a half-changed pair (Min above Max Position Limit), and wait for
        its status.

        Raises
        ------
        ValueError
            The items leave a gap.
        """
        items = sorted(((model.item(name), name) for name in values), key=lambda i: i[0].address)
        start, data = items[0][0].address, bytearray()
        for item, name in items:
            if item.address != start + len(data):
                raise ValueError(f"{', '.join(values)} are not adjacent in {model.name}")
            data += _to_bytes(values[name], item.size)
        ph, port, text = self.packet_handler, self.port_handler, ", ".join(
            f"{name} = {value}" for name, value in values.items())
        self.call(lambda: (None, *ph.writeTxRx(port, servo_id, start, len(data), list(data))),
                  f"write of {text}", where, servo_id)

    def broadcast_ping(self) -> dict[int, tuple[int, int]]:
        """Broadcast ping at the current baud: ``{id: (model_number, firmware)}``.

        Nobody answering is an empty result, not an error; a corrupt reply keeps
        the servos decoded before it.
        """
        ph, port = self.packet_handler, self.port_handler
        found, result = self.guarded(lambda: ph.broadcastPing(port))
        if result not in (COMM_SUCCESS, COMM_RX_TIMEOUT, COMM_RX_CORRUPT):
            raise _comm_error(result, "broadcast ping", "all servos", str(self))
        if result == COMM_RX_CORRUPT:
            log.warning("%s: broadcast ping got a corrupt reply; listing what decoded", self)
        return {servo_id: (model, firmware) for servo_id, (model, firmware) in found.items()}

    def reboot(self, servo_id: int, where: str, model: ServoModel | None = None,
               timeout_s: float = REBOOT_TIMEOUT_S) -> int:
        """Reboot one servo, wait until it answers a ping again, and return its
        Hardware Error Status afterwards (0 unless the fault persists).

        ``model`` (default: looked up from the ping) gives the register's address.
        """
        ph, port = self.packet_handler, self.port_handler
        self.call(lambda: (None, *ph.reboot(port, servo_id)), "reboot", where, servo_id)
        deadline = time.monotonic() + timeout_s
        while True:
            model_number, result, error = self.guarded(lambda: ph.ping(port, servo_id))
            if result == COMM_SUCCESS:
                break
            if time.monotonic() > deadline:
                raise BusTimeout(f"reboot: {where} did not answer within {timeout_s:g} s "
                                 f"on {self}")
        self.check_status(servo_id, error, "ping after reboot", where)
        model = model or model_by_number(model_number)
        return self.read_items(servo_id, model, ["Hardware Error Status"],
                               where)["Hardware Error Status"]


def scan(bus: Bus, bauds: Iterable[int], ids: Iterable[int] = range(MAX_ID + 1)
         ) -> list[ScanEntry]:
    """Broadcast-ping at each baud; the servos found whose ID is in ``ids``.

    The bus is left at the last baud. Each baud costs one broadcast ping, whose
    reply window is fixed by the SDK (about 0.8 s at 1 Mbps, longer when slower).
    """
    wanted = set(ids)
    found = []
    for baud in bauds:
        bus.set_baud(baud)
        for servo_id, (number, firmware) in sorted(bus.broadcast_ping().items()):
            if servo_id not in wanted:
                continue
            try:
                name = model_by_number(number).name
            except ConfigError:
                name = None
            found.append(ScanEntry(servo_id, number, name, firmware, baud))
    return found


def split_fast_reply(packet: Sequence[int], ids: Sequence[int], length: int
                     ) -> list[tuple[bytes, int]] | None:
    """Split a Fast Sync Read status packet into each servo's ``(data, error byte)``.

    Parameters
    ----------
    packet : sequence of int
        The whole status packet as the SDK's ``rxPacket(port, True)`` returns it
        (CRC already checked): header, ID 0xFE, Length, 0x55, then per servo
        error, ID, ``length`` data bytes and a CRC.
    ids : sequence of int
        The IDs asked for, in order.
    length : int
        Data bytes per servo.

    Returns
    -------
    list of (bytes, int), or None if the packet does not hold exactly those
    servos, in order.

    Notes
    -----
    Unlike other status packets, a Fast Sync Read reply is not byte-stuffed (the
    servos chain their blocks), so data holding ``FF FF FD`` is taken as is.
    """
    stride = length + 4
    size = PKT_PARAMETER0 + stride * len(ids)
    packet = bytes(packet)
    declared = int.from_bytes(packet[PKT_LENGTH_L:PKT_LENGTH_H + 1], "little") + PKT_LENGTH_H + 1
    if len(packet) < size or declared != size or packet[PKT_ID] != BROADCAST_ID:
        return None
    replies = []
    for k, servo_id in enumerate(ids):
        at = PKT_PARAMETER0 + k * stride
        if packet[at + 1] != servo_id:
            return None
        replies.append((packet[at + 2:at + 2 + length], packet[at]))
    return replies


@dataclass(frozen=True)
class PresentState:
    """What one (Fast) Sync Read returned, per joint (pan, tilt).

    Attributes
    ----------
    position_ticks : ndarray, shape (2,), int64
        Present Position, the servo's ticks.
    position_rad : ndarray, shape (2,)
        Joint angles, rad.
    velocity_rad_s : ndarray, shape (2,)
        Joint velocities, rad/s.
    moving : ndarray, shape (2,), bool
        The servo's Moving flag.
    hardware_error : ndarray, shape (2,), int
        Hardware Error Status bits (0 unless the status packet raised the alert).
    """

    position_ticks: np.ndarray
    position_rad: np.ndarray
    velocity_rad_s: np.ndarray
    moving: np.ndarray
    hardware_error: np.ndarray


@dataclass(frozen=True)
class JointStatus:
    """One joint as ``boresight status`` shows it.

    Attributes
    ----------
    joint : config.JointSettings
    firmware : int
        Firmware Version register.
    position_ticks : int
    position_rad : float
    temperature_c : int
        Present Temperature, degrees Celsius.
    voltage_v : float
        Present Input Voltage, V.
    torque_on : bool
    hardware_error : int
        Hardware Error Status bits.
    """

    joint: config.JointSettings
    firmware: int
    position_ticks: int
    position_rad: float
    temperature_c: int
    voltage_v: float
    torque_on: bool
    hardware_error: int


# Items read by one Sync Read per tick: Moving .. Present Position, contiguous on the X series.
_PRESENT_FIRST, _PRESENT_LAST = "Moving", "Present Position"
_EEPROM_ITEMS = ("Return Delay Time", "Drive Mode", "Operating Mode", "Velocity Limit",
                 "Max Position Limit", "Min Position Limit")
_RAM_ITEMS = ("Torque Enable", "Status Return Level", "Hardware Error Status",
              "Profile Acceleration", "Profile Velocity")
# EEPROM items written together (each group adjacent), in this order.
_WRITE_GROUPS = (("Operating Mode",), ("Drive Mode",), ("Return Delay Time",),
                 ("Max Position Limit", "Min Position Limit"))
_STATUS_ITEMS = ("Torque Enable", "Hardware Error Status", "Present Position",
                 "Present Input Voltage", "Present Temperature")


#: Shared by every PresentState without hardware errors (read-only, so safe to share).
_NO_ERRORS = np.zeros(2, dtype=np.int64)
_NO_ERRORS.flags.writeable = False


def _layout(model: ServoModel, start: int, names: Sequence[str]) -> struct.Struct:
    """A little-endian struct that unpacks the ``names`` (in address order) from
    a block read at ``start``: 1-byte items unsigned, 2- and 4-byte signed."""
    fmt, at = "<", start
    for name in names:
        item = model.item(name)
        fmt += "x" * (item.address - at) + {1: "B", 2: "h", 4: "i"}[item.size]
        at = item.address + item.size
    return struct.Struct(fmt)


def _where(joint: config.JointSettings) -> str:
    return f"servo {joint.servo_id} ({joint.name})"


class Driver:
    """The pan-tilt pair on one bus; a context manager.

    Parameters
    ----------
    settings : config.Settings
        Joints (IDs, models, limits, zero ticks, directions) and bus settings.
    port : str or None
        Overrides ``settings.bus.port``; ``"sim"`` starts a virtual bus from
        ``settings.sim`` (see :attr:`sim`).
    configure : bool
        True (default): on enter, configure the servos and turn torque on, and
        apply the torque policy (``settings.bus.on_exit``) on exit. False: open
        and identify only, write nothing, and leave torque alone on exit (for
        ``status``, ``torque`` and inspection).

    Raises
    ------
    ConfigError
        (at construction) A joint's limits do not fit the servo's position range.

    Notes
    -----
    Angles convert as ``ticks = zero_ticks + direction * angle / rad_per_tick``,
    rounded to the nearest tick. Position Control Mode is used unless a joint's
    limits span more than a turn, then Extended Position Control Mode.

    In extended mode the servo counts turns only while powered: after power-up
    it reports its position within its first turn (0 .. 4095 ticks on the X
    series), so the turn the unit is in is taken to be that one. Power the unit
    up with such a joint inside its servo's first turn: for the default
    ``zero_ticks`` (the centre), within half a turn of the joint's zero. At
    connect (and after :meth:`reboot`) a count outside the joint's limits is
    refused before torque goes on; a unit powered up a whole turn away whose
    count still falls inside the limits cannot be told apart.
    """

    def __init__(self, settings: config.Settings, port: str | None = None, *,
                 configure: bool = True):
        self.settings = settings
        self.joints = settings.joints
        self._configure_on_enter = configure
        self.bus = Bus.from_settings(settings, port)
        self._ids = [j.servo_id for j in self.joints]
        self._wheres = [_where(j) for j in self.joints]
        self._group_where = ", ".join(self._wheres)
        self._zero = np.array([j.zero_ticks for j in self.joints], dtype=float)
        self._sign = np.array([j.direction for j in self.joints], dtype=float)
        self._rad_per_tick = np.array([j.model.rad_per_tick for j in self.joints])
        self._ticks_per_rad = self._sign / self._rad_per_tick
        self._rad_per_signed_tick = self._sign * self._rad_per_tick
        self._rad_s_per_unit = self._sign * VELOCITY_UNIT_RAD_S
        self._min_rad = np.array([j.min_rad for j in self.joints])
        self._max_rad = np.array([j.max_rad for j in self.joints])
        #: Operating Mode per joint: 3 (position) or 4 (extended position).
        self.operating_modes = tuple(
            EXTENDED_POSITION_MODE if j.max_rad - j.min_rad > 2.0 * math.pi else POSITION_MODE
            for j in self.joints)
        ends = np.rint(self._zero + np.stack([self._min_rad, self._max_rad])
                       * self._ticks_per_rad).astype(np.int64)
        #: Tick range per joint, shape (2,) each: what any in-limit angle converts to.
        self.min_ticks, self.max_ticks = ends.min(axis=0), ends.max(axis=0)
        for index, joint in enumerate(self.joints):
            self._check_tick_range(index, joint)
        goal, first, last = (self.joints[0].model.item(name)
                             for name in ("Goal Position", _PRESENT_FIRST, _PRESENT_LAST))
        self._goal_address = goal.address
        self._read_start = first.address
        self._read_length = last.address + last.size - first.address
        # Wire bytes of a (Fast) Sync Read request and its (first) reply: the
        # request is 14 + one per ID; a status packet 11 + data; a Fast Sync Read
        # reply 8 + per servo error, ID, data and CRC.
        request = 14 + len(self.joints)
        self._sync_read_wire_bytes = request + 11 + self._read_length
        self._fast_read_wire_bytes = request + 8 + len(self.joints) * (4 + self._read_length)
        self._present_layout = _layout(self.joints[0].model, first.address,
                                       ("Moving", "Present Velocity", "Present Position"))
        self._goals_layout = struct.Struct("<" + "Bi" * len(self.joints))
        for joint in self.joints[1:]:
            if any(joint.model.item(n) != self.joints[0].model.item(n)
                   for n in ("Goal Position", _PRESENT_FIRST, "Present Velocity",
                             _PRESENT_LAST)):
                raise ConfigError(f"{joint.model.name} and {self.joints[0].model.name} lay out "
                                  f"Goal/Present items differently; one Sync Read cannot "
                                  f"serve both", settings.path, f"joints.{joint.name}.model")
        #: The virtual bus this driver started (port "sim"), for tests' spy logs.
        self.sim: VirtualBus | None = None
        #: Firmware Version per joint (after enter).
        self.firmware: tuple[int, ...] = ()
        #: True if reads use Fast Sync Read (every servo's firmware supports it).
        self.fast_read = False
        self._hardware_error = [0, 0]
        #: The ticks of the last goals sent, shape (2,), or None.
        self.last_goal_ticks: np.ndarray | None = None
        self._torque_on = [False, False]

    @property
    def hardware_error(self) -> np.ndarray:
        """Latched Hardware Error Status per joint, as last seen; shape (2,), int64."""
        return np.array(self._hardware_error, dtype=np.int64)

    def _check_tick_range(self, index: int, joint: config.JointSettings) -> None:
        lo, hi = int(self.min_ticks[index]), int(self.max_ticks[index])
        if self.operating_modes[index] == POSITION_MODE:
            top = joint.model.ticks_per_rev - 1
            if lo < 0 or hi > top:
                raise ConfigError(
                    f"limits [{math.degrees(joint.min_rad):g}, {math.degrees(joint.max_rad):g}]"
                    f" deg with zero_ticks {joint.zero_ticks} fall at ticks {lo}..{hi}, outside "
                    f"the servo's 0..{top}; choose zero_ticks so both limits fit (e.g. "
                    f"{joint.model.center_ticks})", self.settings.path,
                    f"joints.{joint.name}.zero_ticks")
        elif max(-lo, hi) > EXTENDED_RANGE_TICKS:
            raise ConfigError(f"limits fall at ticks {lo}..{hi}, beyond the extended position "
                              f"range of +-{EXTENDED_RANGE_TICKS}", self.settings.path,
                              f"joints.{joint.name}.max_deg")

    # -- conversions (pure) ------------------------------------------------------------

    def goal_ticks(self, angles_rad: Any) -> np.ndarray:
        """Joint angles -> goal ticks, after checking the limits.

        Parameters
        ----------
        angles_rad : array_like, shape (..., 2)
            (pan, tilt), rad.

        Returns
        -------
        ndarray, shape (..., 2), int64

        Raises
        ------
        UnreachableTarget
            An angle is outside its joint's limits, or not finite; names the joint
            and the excess.
        """
        angles = np.asarray(angles_rad, dtype=float)
        if angles.shape[-1:] != (2,):
            raise ValueError(f"angles must have shape (..., 2), got {angles.shape}")
        inside = (angles >= self._min_rad) & (angles <= self._max_rad)
        if np.count_nonzero(inside) != inside.size:  # NaN compares False: outside
            raise self._unreachable(angles, inside)
        return np.rint(self._zero + angles * self._ticks_per_rad).astype(np.int64)

    def _unreachable(self, angles: np.ndarray, inside: np.ndarray) -> UnreachableTarget:
        flat, ok = angles.reshape(-1, 2), inside.reshape(-1, 2)
        row, index = (int(i[0]) for i in np.nonzero(~ok))
        joint, angle = self.joints[index], float(flat[row, index])
        if not math.isfinite(angle):
            return UnreachableTarget(f"{joint.name} angle {angle} is not finite", joint.name)
        excess = max(joint.min_rad - angle, angle - joint.max_rad)
        return UnreachableTarget(
            f"{joint.name} angle {math.degrees(angle):.3f} deg is outside the joint limits "
            f"[{math.degrees(joint.min_rad):g}, {math.degrees(joint.max_rad):g}] deg by "
            f"{math.degrees(excess):.3f} deg", joint.name, excess)

    def ticks_to_rad(self, ticks: Any) -> np.ndarray:
        """Servo ticks -> joint angles.

        Parameters
        ----------
        ticks : array_like, shape (..., 2)

        Returns
        -------
        ndarray, shape (..., 2), rad (not limit-checked)
        """
        return (np.asarray(ticks, dtype=float) - self._zero) * self._rad_per_signed_tick

    # -- session -----------------------------------------------------------------------

    @property
    def retries(self) -> int:
        """Communication retries spent so far."""
        return self.bus.retry_count

    def __enter__(self) -> Driver:
        self.bus.open()
        self.sim = self.bus.sim
        try:
            self.identify()
            if self._configure_on_enter:
                self.configure()
                self.torque(True)
        except BaseException:
            self.bus.close()
            raise
        return self

    def __exit__(self, exc_type: Any, exc: Any, traceback: Any) -> None:
        try:
            if self._configure_on_enter:
                self._apply_torque_policy(failed=exc_type is not None)
        finally:
            self.bus.close()

    def _apply_torque_policy(self, failed: bool) -> None:
        """``release``: torque off. ``hold``: stay torqued; after an error or Ctrl-C,
        where the unit is now (a servo-side profile would otherwise run on to the
        last goal). Best effort: a failure here is logged, not raised over the
        original error."""
        try:
            if self.settings.bus.on_exit == "release":
                self.torque(False)
            elif failed and any(self._torque_on) and self.last_goal_ticks is not None:
                present = self.read_present().position_ticks
                self._send_goals(np.clip(present, self.min_ticks, self.max_ticks))
        except (BusError, ServoError) as error:
            log.warning("torque policy %r on exit failed: %s", self.settings.bus.on_exit, error)

    def identify(self) -> None:
        """Ping each joint's servo, check its model against the config, read its
        firmware and any latched hardware error; choose Fast Sync Read or Sync Read.

        Raises
        ------
        BusTimeout
            A servo does not answer (with a hint to run ``boresight scan``).
        ConfigError
            A servo's model differs from the config's, or is not supported.
        """
        firmware = []
        for index, joint in enumerate(self.joints):
            where = self._wheres[index]
            try:
                number = self.bus.ping(joint.servo_id, where)
            except BusTimeout as error:
                raise BusTimeout(f"{error}; check power, wiring, ID and baud "
                                 f"(boresight scan lists what answers)") from None
            key = f"joints.{joint.name}.model"
            if number != joint.model.number:
                try:
                    found = f"a {model_by_number(number).name} ({number})"
                except ConfigError:
                    found = f"model number {number}, which boresight does not support"
                raise ConfigError(f"{where} is {found}, the config says {joint.model.name} "
                                  f"({joint.model.number})", self.settings.path, key)
            values = self.bus.read_items(joint.servo_id, joint.model,
                                         ["Firmware Version", "Torque Enable"], where)
            firmware.append(values["Firmware Version"])
            self._torque_on[index] = values["Torque Enable"] == 1
            self._note_hardware_error(index)
        self.firmware = tuple(firmware)
        self.fast_read = self.settings.bus.fast_read and all(
            fw >= joint.model.fast_read_min_firmware
            for fw, joint in zip(firmware, self.joints, strict=True))

    def _note_hardware_error(self, index: int) -> None:
        """After a status with the alert bit, read and keep Hardware Error Status."""
        joint = self.joints[index]
        if joint.servo_id not in self.bus.alerts:
            self._hardware_error[index] = 0
        elif not self._hardware_error[index]:
            self._hardware_error[index] = self.bus.read_items(
                joint.servo_id, joint.model, ["Hardware Error Status"],
                self._wheres[index])["Hardware Error Status"]

    def check_hardware_errors(self) -> None:
        """Raise :class:`ServoError` (decoded) if a servo has a latched hardware error."""
        for index, bits in enumerate(self._hardware_error):
            if bits:
                joint = self.joints[index]
                raise ServoError(f"{self._wheres[index]}: hardware error latched: "
                                 f"{describe_hardware_error(bits)} (Hardware Error Status "
                                 f"0x{bits:02x}); torque is off; fix the cause, then run "
                                 f"boresight reboot {joint.servo_id}", joint.servo_id,
                                 hardware_error=bits)

    def configure(self) -> None:
        """Bring each servo to the settings, writing only what differs.

        EEPROM items (Operating Mode, Drive Mode, Min/Max Position Limit in
        position mode, Return Delay Time) need torque off: if one must change,
        torque goes off first and back on after. RAM items: Status Return Level 2,
        and Profile Velocity/Acceleration (0 with ``servo_profile = "stream"``,
        from the joint's speed/acceleration limits with ``"servo"``).

        Raises
        ------
        ServoError
            A hardware error is latched, or a servo rejected a write.
        UnreachableTarget
            An extended-mode joint counts a position outside its limits.
        """
        self.check_hardware_errors()
        ph = self.bus.packet_handler
        for index, joint in enumerate(self.joints):
            where, sid, model = self._wheres[index], joint.servo_id, joint.model
            present = self.bus.read_items(sid, model, _EEPROM_ITEMS + _RAM_ITEMS, where)
            if present["Status Return Level"] != STATUS_RETURN_ALL:
                # Below level 2 a write gets no reply, so this one is sent without waiting.
                self.bus.call(lambda s=sid, m=model: (None, ph.write1ByteTxOnly(
                    self.bus.port_handler, s, m.item("Status Return Level").address,
                    STATUS_RETURN_ALL), 0), "write of Status Return Level = 2", where)
            wanted_eeprom, wanted_ram = self._wanted(index, present)
            eeprom = {k: v for k, v in wanted_eeprom.items() if present[k] != v}
            torque_was_on = present["Torque Enable"] == 1
            if eeprom and torque_was_on:
                self.bus.write_items(sid, model, {"Torque Enable": 0}, where)
            for group in _WRITE_GROUPS:
                if any(name in eeprom for name in group):
                    self.bus.write_items(sid, model, {n: wanted_eeprom[n] for n in group
                                                      if n in wanted_eeprom}, where)
            if any(present[name] != value for name, value in wanted_ram.items()):
                self.bus.write_items(sid, model, wanted_ram, where)
            if eeprom and torque_was_on:
                self.bus.write_items(sid, model, {"Torque Enable": 1}, where)
            self._torque_on[index] = torque_was_on
            if self.operating_modes[index] == EXTENDED_POSITION_MODE:
                self._check_turn(index)

    def _check_turn(self, index: int) -> None:
        """Refuse an extended-mode joint whose servo counts a position outside its
        limits (the unit was powered up a turn or more away; see the Notes)."""
        joint, where = self.joints[index], self._wheres[index]
        ticks = self.bus.read_items(joint.servo_id, joint.model, ["Present Position"],
                                    where)["Present Position"]
        if self.min_ticks[index] <= ticks <= self.max_ticks[index]:
            return
        angle = float((ticks - self._zero[index]) * self._rad_per_signed_tick[index])
        excess = max(joint.min_rad - angle, angle - joint.max_rad)
        raise UnreachableTarget(
            f"{where} counts {ticks} ticks ({math.degrees(angle):.1f} deg), outside the "
            f"{joint.name} limits [{math.degrees(joint.min_rad):g}, "
            f"{math.degrees(joint.max_rad):g}] deg by {math.degrees(excess):.1f} deg: in "
            f"extended position mode the turn after power-up is the servo's first "
            f"(0..{joint.model.ticks_per_rev - 1} ticks); power the unit up with the "
            f"{joint.name} inside it", joint.name, excess)

    def _wanted(self, index: int, present: dict[str, int]
                ) -> tuple[dict[str, int], dict[str, int]]:
        """The EEPROM and RAM values joint ``index`` should have."""
        joint, mode = self.joints[index], self.operating_modes[index]
        eeprom = {
            "Operating Mode": mode,
            "Drive Mode": present["Drive Mode"] & ~(DRIVE_MODE_REVERSE | DRIVE_MODE_TIME_BASED),
            "Return Delay Time": self.settings.bus.return_delay_us // 2,
        }
        if mode == POSITION_MODE:
            eeprom["Min Position Limit"] = int(self.min_ticks[index])
            eeprom["Max Position Limit"] = int(self.max_ticks[index])
        if self.settings.bus.servo_profile == "servo":
            velocity = max(1, round(joint.max_speed_rad_s / VELOCITY_UNIT_RAD_S))
            if present["Velocity Limit"] > 0:
                velocity = min(velocity, present["Velocity Limit"])
            acceleration = min(MAX_PROFILE_ACCELERATION,
                               max(1, round(joint.max_accel_rad_s2 / ACCELERATION_UNIT_RAD_S2)))
            ram = {"Profile Velocity": velocity, "Profile Acceleration": acceleration}
        else:
            ram = {"Profile Velocity": 0, "Profile Acceleration": 0}
        return eeprom, ram

    def torque(self, on: bool) -> None:
        """Torque on or off on both servos (writing only where it differs).

        Raises
        ------
        ServoError
            ``on`` while a hardware error is latched.
        """
        if on:
            self.check_hardware_errors()
        for index, joint in enumerate(self.joints):
            if self._torque_on[index] != on:
                self.bus.write_items(joint.servo_id, joint.model, {"Torque Enable": int(on)},
                                     self._wheres[index])
                self._torque_on[index] = on

    @property
    def torque_on(self) -> tuple[bool, bool]:
        """Torque Enable per joint, as last written or read."""
        return (self._torque_on[0], self._torque_on[1])

    # -- per tick ----------------------------------------------------------------------

    def write_goals(self, angles_rad: Any) -> np.ndarray:
        """Send both goals in one Sync Write.

        Parameters
        ----------
        angles_rad : array_like, shape (2,)
            (pan, tilt), rad.

        Returns
        -------
        ndarray, shape (2,), int64
            The ticks sent.

        Raises
        ------
        UnreachableTarget
            An angle is outside its limits (nothing is sent).
        ServoError
            A hardware error was latched at the last read (nothing is sent).
        BusError
            The instruction could not be sent.
        """
        ticks = self.goal_ticks(angles_rad)
        if ticks.shape != (2,):
            raise ValueError(f"write_goals takes one (pan, tilt) pair, got shape {ticks.shape}")
        if any(self._hardware_error):
            self.check_hardware_errors()
        self._send_goals(ticks)
        return ticks

    def _send_goals(self, ticks: np.ndarray) -> None:
        (t0, t1), (id0, id1) = ticks.tolist(), self._ids
        param = self._goals_layout.pack(id0, t0, id1, t1)
        ph, port = self.bus.packet_handler, self.bus.port_handler
        self.bus.call(lambda: (None, ph.syncWriteTxOnly(port, self._goal_address, 4, param,
                                                        len(param)), 0),
                      "Sync Write of Goal Position", self._group_where)
        self.last_goal_ticks = ticks

    def read_present(self) -> PresentState:
        """Read both servos' present state in one Fast Sync Read (or Sync Read).

        A hardware error shows in ``hardware_error`` (and makes the next
        :meth:`write_goals` raise), it does not raise here.

        Raises
        ------
        BusTimeout, BusError
            No valid reply after every retry.
        """
        what = "Fast Sync Read of present state" if self.fast_read else \
            "Sync Read of present state"
        try:
            replies = self.bus.call(self._fast_sync_read if self.fast_read else self._sync_read,
                                    what, self._group_where)
        except BusError as error:
            raise self._name_silent_servos(error) from None
        fields = []  # per servo: (moving, velocity units, position ticks)
        for index, (data, error) in enumerate(replies):
            if error or self.bus.alerts:
                self.bus.check_status(self._ids[index], error, what, self._wheres[index])
                self._note_hardware_error(index)
            fields.append(self._present_layout.unpack(data))
        (moving0, velocity0, ticks0), (moving1, velocity1, ticks1) = fields
        position_ticks = np.array((ticks0, ticks1), dtype=np.int64)
        return PresentState(
            position_ticks=position_ticks,
            position_rad=self.ticks_to_rad(position_ticks),
            velocity_rad_s=np.array((velocity0, velocity1), dtype=float) * self._rad_s_per_unit,
            moving=np.array((moving0 != 0, moving1 != 0)),
            hardware_error=self.hardware_error if any(self._hardware_error) else _NO_ERRORS)

    def _name_silent_servos(self, error: BusError) -> BusError:
        """After a failed group read, ping each servo once to say which is silent."""
        silent = []
        for joint, where in zip(self.joints, self._wheres, strict=True):
            try:
                self.bus.ping(joint.servo_id, where, retries=0)
            except BusTimeout:
                silent.append(where)
            except (BusError, ServoError):
                continue  # answers, if badly: not silent
        if not silent:
            return error
        return BusTimeout(f"{error}; not answering a ping: {', '.join(silent)}")

    def _sync_read(self) -> tuple[list[tuple[bytes, int]] | None, int, int]:
        """One Sync Read exchange: each servo's (data, status error byte)."""
        ph, port, length = self.bus.packet_handler, self.bus.port_handler, self._read_length
        result = ph.syncReadTx(port, self._read_start, length, self._ids, len(self._ids), False)
        if result != COMM_SUCCESS:
            return None, result, 0
        self.bus.sleep_until_reply(self._sync_read_wire_bytes)
        replies = []
        for servo_id in self._ids:
            data, result, error = ph.readRx(port, servo_id, length)
            if result != COMM_SUCCESS:
                return None, result, 0
            if len(data) != length:
                return None, COMM_RX_CORRUPT, 0
            replies.append((bytes(data), error))
        return replies, COMM_SUCCESS, 0

    def _fast_sync_read(self) -> tuple[list[tuple[bytes, int]] | None, int, int]:
        """One Fast Sync Read exchange: each servo's (data, status error byte)."""
        ph, port, length = self.bus.packet_handler, self.bus.port_handler, self._read_length
        result = ph.syncReadTx(port, self._read_start, length, self._ids, len(self._ids), True)
        if result != COMM_SUCCESS:
            return None, result, 0
        self.bus.sleep_until_reply(self._fast_read_wire_bytes)
        packet, result = ph.rxPacket(port, True)
        if result != COMM_SUCCESS:
            return None, result, 0
        replies = split_fast_reply(packet, self._ids, length)
        return (None, COMM_RX_CORRUPT, 0) if replies is None else (replies, COMM_SUCCESS, 0)

    def reboot(self) -> None:
        """Reboot both servos (clearing latched hardware errors), wait until they
        answer, identify them again, and (for a configuring driver) configure and
        turn torque back on, since a reboot resets RAM and leaves torque off.

        Raises
        ------
        ServoError
            A hardware error is still latched after the reboot.
        """
        for index, joint in enumerate(self.joints):
            self.bus.reboot(joint.servo_id, self._wheres[index], joint.model)
        self._hardware_error = [0, 0]
        self.identify()
        self.check_hardware_errors()
        if self._configure_on_enter:
            self.configure()
            self.torque(True)

    # -- status ------------------------------------------------------------------------

    def read_status(self) -> list[JointStatus]:
        """Per joint: position, temperature, input voltage, torque and hardware errors."""
        readings = [self.bus.read_items(j.servo_id, j.model, _STATUS_ITEMS, where)
                    for j, where in zip(self.joints, self._wheres, strict=True)]
        angles_rad = self.ticks_to_rad([r["Present Position"] for r in readings]).tolist()
        statuses = []
        for index, (joint, values) in enumerate(zip(self.joints, readings, strict=True)):
            self._hardware_error[index] = values["Hardware Error Status"]
            self._torque_on[index] = values["Torque Enable"] == 1
            statuses.append(JointStatus(
                joint=joint, firmware=self.firmware[index],
                position_ticks=values["Present Position"], position_rad=angles_rad[index],
                temperature_c=values["Present Temperature"],
                voltage_v=values["Present Input Voltage"] / 10.0,
                torque_on=self._torque_on[index],
                hardware_error=values["Hardware Error Status"]))
        return statuses
