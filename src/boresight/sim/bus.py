"""The virtual bus on a pseudo-terminal, in its own process.

:class:`VirtualBus` forks a process that owns a pty pair and an
:class:`~boresight.sim.engine.Engine`. A client opens the slave path
(:attr:`VirtualBus.port`) with pyserial or the SDK's ``PortHandler``; the bus
reads instruction packets from the master end and writes the status packets
back, on time:

- ``instant``: replies as soon as the packet is in (plus injected delays);
- ``realistic``: a reply is written no earlier than the request's end on a
  real wire at the servo's baud (10 bits per byte, counted from when the bus
  read the request's first byte), plus Return Delay Time, plus the reply's own
  wire time; packets follow each other on the half-duplex bus (a request sent
  right after another starts when that one ends); an optional USB latency is
  added before bytes reach the client. The bus polls for the last
  :data:`REPLY_SPIN_S` before a reply is due, so replies leave on time rather
  than a sleep's wake-up later, and for :data:`REQUEST_SPIN_S` after one, so
  the next request is read as soon as it is in. Each pty hop (request in, reply out) still adds
  the kernel's flip-buffer latency, tens of microseconds, that no real wire has.

The bus process reads the client's line speed from the pty (the slave's
termios settings are visible from the master): servos at another baud do not
answer. Control (spy log, register backdoor, faults) goes over a pipe, so the
client's busy-wait polling in the test process cannot starve the bus.
"""

from __future__ import annotations

import collections
import contextlib
import math
import multiprocessing
import os
import select
import signal
import sys
import termios
import threading
import time
import traceback
import tty
from typing import Any

from boresight.config import FaultSettings, SimSettings
from boresight.errors import BusError
from boresight.sim import protocol
from boresight.sim.engine import Engine
from boresight.sim.protocol import PacketParser

#: Gap rule inside a packet in instant timing: generous, the machine may be loaded, s.
INSTANT_BYTE_GAP_S = 0.1
#: Niceness of the bus process (negative: favoured; ignored where not permitted).
BUS_NICENESS = -10
#: How long a control request waits for client bytes still in flight in the pty, s.
CONTROL_SETTLE_S = 1e-3
#: The last stretch before a reply is due is polled, not slept: a timed sleep wakes
#: up to ~0.1 ms late (timer slack, scheduler), which would add to every reply, s.
REPLY_SPIN_S = 200e-6
#: After a reply (realistic timing) the bus polls this long for the client's next
#: request, which then is read without a process wake-up's delay (tens of
#: microseconds, more under load) that the wire model would count as wire time, s.
REQUEST_SPIN_S = 400e-6
#: How long the bus sleeps when nothing is due (it wakes on any byte or request), s.
IDLE_WAIT_S = 0.5
#: How long start() waits for the bus process to come up, s.
START_TIMEOUT_S = 10.0
#: How long stop() waits for it to exit before killing it, s.
STOP_TIMEOUT_S = 5.0

_TERMIOS_BAUD = {getattr(termios, name): int(name[1:]) for name in dir(termios)
                 if name.startswith("B") and name[1:].isdigit()}


class VirtualBus:
    """X-series servos answering Protocol 2.0 on a pty, served by a child process.

    Parameters
    ----------
    sim_settings : SimSettings
        Servos, timing, USB latency and faults.
    baud : int
        Baud rate, bit/s, of servos whose settings do not set Baud Rate.

    Examples
    --------
    >>> with VirtualBus(settings.sim) as bus:          # doctest: +SKIP
    ...     port = PortHandler(bus.port)
    """

    def __init__(self, sim_settings: SimSettings, baud: int = 1_000_000):
        Engine(sim_settings, baud)  # a ConfigError (baud, an override) now, not in the process
        self.settings = sim_settings
        self.baud = baud
        self._port: str | None = None
        self._process: Any = None
        self._conn: Any = None
        self._lock = threading.Lock()

    @property
    def port(self) -> str:
        """The pty path a client opens (``/dev/pts/N``)."""
        if self._port is None:
            raise BusError("virtual bus: not started")
        return self._port

    @property
    def alive(self) -> bool:
        """Whether the bus process is running."""
        return self._process is not None and self._process.is_alive()

    def start(self) -> VirtualBus:
        """Start the bus process and wait until its pty is ready."""
        if self._process is not None:
            return self
        method = "fork" if sys.platform.startswith("linux") else "spawn"
        context = multiprocessing.get_context(method)
        self._conn, child_conn = context.Pipe()
        self._process = context.Process(target=_serve, args=(self.settings, self.baud, child_conn),
                                        name="boresight-virtual-bus", daemon=True)
        self._process.start()
        child_conn.close()
        try:
            if not self._conn.poll(START_TIMEOUT_S):
                raise BusError(f"virtual bus: process did not start within {START_TIMEOUT_S} s")
            kind, value = self._conn.recv()
            if kind != "port":
                raise BusError(f"virtual bus: failed to start: {value}")
            self._port = value
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        """Stop the bus process; no process or pty is left behind."""
        if self._process is None:
            return
        with contextlib.suppress(OSError, ValueError):
            self._conn.send(("stop",))
        self._process.join(STOP_TIMEOUT_S)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()
        self._process.close()
        self._conn.close()
        self._process = self._conn = self._port = None

    def kill(self) -> None:
        """Kill the bus process now, as an adapter pulled out mid-use (its pty goes with
        it); :meth:`stop` still cleans up. For fault tests."""
        if self.alive:
            self._process.kill()
            self._process.join()

    def __enter__(self) -> VirtualBus:
        return self.start()

    def __exit__(self, *exc_info) -> None:
        self.stop()

    def _call(self, *request: Any) -> Any:
        if self._process is None:
            raise BusError("virtual bus: not started")
        with self._lock:
            try:
                self._conn.send(request)
                kind, value = self._conn.recv()
            except (EOFError, OSError) as error:
                raise BusError(f"virtual bus: process gone ({error})") from None
        if kind == "key_error":
            raise KeyError(value)
        if kind == "error":
            raise BusError(value)
        return value

    def goal_log(self, servo_id: int) -> list[int]:
        """Every Goal Position servo ``servo_id`` accepted, in order."""
        return self._call("goal_log", servo_id)

    def instruction_log(self) -> list[tuple[float, int, int, bytes]]:
        """``(t_s, packet_id, instruction, params)`` of every valid packet received.

        ``t_s`` is ``time.monotonic()`` (the same clock in every process);
        ``packet_id`` is 254 for broadcasts.
        """
        return self._call("instruction_log")

    def clear_logs(self) -> None:
        """Forget the instruction log and every goal log."""
        self._call("clear_logs")

    def read_register(self, servo_id: int, name: str) -> int:
        """The value of control-table item ``name`` of a servo (no wire)."""
        return self._call("read", servo_id, name)

    def write_register(self, servo_id: int, name: str, value: int) -> None:
        """Set control-table item ``name`` of a servo, bypassing the rules (no wire)."""
        self._call("write", servo_id, name, int(value))

    def set_faults(self, faults: FaultSettings, servo_id: int | None = None) -> None:
        """Inject ``faults`` from now on, on the whole bus or on one servo."""
        self._call("faults", faults, servo_id)

    def latch_hardware_error(self, servo_id: int, bits: int) -> None:
        """Latch Hardware Error Status ``bits``: alert bit, torque off (bits in
        Shutdown), until Reboot."""
        self._call("latch", servo_id, int(bits))


def _close_inherited_ttys() -> None:
    """A forked bus must not keep the parent's serial ports (other buses' ptys) open."""
    for name in os.listdir("/proc/self/fd"):
        if int(name) <= 2:
            continue  # stdin/out/err: the user's terminal, not another bus
        try:
            target = os.readlink(f"/proc/self/fd/{name}")
        except OSError:
            continue
        if target.startswith(("/dev/pts", "/dev/ptmx", "/dev/tty")):
            with contextlib.suppress(OSError):
                os.close(int(name))


def _control(engine: Engine, request: tuple) -> Any:
    kind, *args = request
    if kind == "goal_log":
        return list(engine.servo(args[0]).goal_log)
    if kind == "instruction_log":
        return list(engine.instruction_log)
    if kind == "clear_logs":
        return engine.clear_logs()
    if kind == "read":
        servo = engine.servo(args[0])
        servo.update()
        return servo.get(args[1])
    if kind == "write":
        return engine.servo(args[0]).poke(args[1], args[2])
    if kind == "faults":
        return engine.set_faults(args[0], args[1])
    if kind == "latch":
        return engine.servo(args[0]).latch_hardware_error(args[1])
    raise BusError(f"virtual bus: unknown control request {kind!r}")


class _Wire:
    """Schedules replies on the (virtual) wire and writes them to the pty master."""

    def __init__(self, master: int, settings: SimSettings):
        self.master = master
        self.realistic = settings.timing == "realistic"
        self.usb_latency_s = settings.usb_latency_ms / 1000.0
        self.pending: collections.deque[tuple[float, bytes]] = collections.deque()
        self.free_s = 0.0  # when the bus is next idle (realistic timing)
        self.sent_s = -math.inf  # when the last reply was written

    def schedule(self, packet: protocol.Packet, replies, baud: int, now_s: float) -> None:
        if not self.realistic:
            for reply in replies:
                self.pending.append((now_s + reply.fault_delay_s + self.usb_latency_s,
                                     reply.data))
            return
        self.free_s = max(self.free_s, packet.first_byte_s) + protocol.wire_time_s(
            packet.wire_bytes, baud)
        for reply in replies:
            start_s = self.free_s + reply.return_delay_s + reply.fault_delay_s
            self.free_s = start_s + protocol.wire_time_s(len(reply.data), baud)
            self.pending.append((self.free_s + self.usb_latency_s, reply.data))

    def timeout_s(self, now_s: float) -> float | None:
        """How long the bus may sleep, s: until :data:`REPLY_SPIN_S` before the next
        reply is due; 0 (poll) for :data:`REQUEST_SPIN_S` after a reply in realistic
        timing; None (until a byte or request comes) otherwise."""
        if self.pending:
            return max(0.0, min(t for t, _ in self.pending) - now_s - REPLY_SPIN_S)
        if self.realistic and now_s - self.sent_s < REQUEST_SPIN_S:
            return 0.0
        return None

    def flush(self, now_s: float) -> None:
        still = collections.deque()
        for due_s, data in self.pending:
            if due_s <= now_s:
                # Nobody reads the port: the bytes are lost, as on a bus.
                with contextlib.suppress(OSError):
                    os.write(self.master, data)
                self.sent_s = now_s
            else:
                still.append((due_s, data))
        self.pending = still


def _client_baud(master: int) -> int | None:
    """The line speed the client set on the pty, bit/s (None if not a standard rate)."""
    try:
        return _TERMIOS_BAUD.get(termios.tcgetattr(master)[5])
    except termios.error:
        return None


def _serve(settings: SimSettings, baud: int, conn) -> None:
    """Body of the bus process."""
    # Ctrl-C and SIGTERM reach the whole process group; the parent answers them by
    # unwinding (torque policy over this bus), then stops the bus itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    # Servos are hardware: they answer whatever else the machine is doing. Where
    # allowed, let the bus win the CPU over a client that busy-waits for it.
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, BUS_NICENESS)
    _close_inherited_ttys()
    try:
        engine = Engine(settings, baud)
        master, slave = os.openpty()
        tty.setraw(slave)
        port = os.ttyname(slave)
    except Exception as error:  # report any start-up failure to the parent
        conn.send(("error", f"{type(error).__name__}: {error}"))
        return
    os.set_blocking(master, False)
    wire = _Wire(master, settings)
    parser = PacketParser(protocol.BYTE_GAP_S if wire.realistic else INSTANT_BYTE_GAP_S)

    def receive(wait_s: float) -> None:
        """Handle every byte the client has sent, waiting up to ``wait_s`` for the first."""
        while select.select([master], [], [], wait_s)[0]:
            try:
                data = os.read(master, 4096)
            except OSError:
                return
            if not data:
                return
            now_s = time.monotonic()
            client_baud = _client_baud(master)
            for packet in parser.feed(data, now_s):
                try:
                    replies = engine.handle(packet, client_baud)
                except Exception:  # a bus must outlive any packet: report it, go on
                    traceback.print_exc()
                    replies = []
                wire.schedule(packet, replies, client_baud or baud, now_s)
            wait_s = 0.0

    conn.send(("port", port))
    try:
        while True:
            timeout_s = wire.timeout_s(time.monotonic())
            readable, _, _ = select.select([master, conn], [], [],
                                           IDLE_WAIT_S if timeout_s is None else timeout_s)
            if master in readable:
                receive(0.0)
            if conn in readable:
                try:
                    request = conn.recv()
                except EOFError:
                    return  # the parent is gone
                if request[0] == "stop":
                    return
                # The client's last bytes may still be in the pty's flip buffer: take them
                # first, so a backdoor read sees what the wire delivered before it.
                receive(CONTROL_SETTLE_S)
                try:
                    conn.send(("ok", _control(engine, request)))
                except KeyError as error:
                    conn.send(("key_error", str(error.args[0]) if error.args else ""))
                except Exception as error:
                    conn.send(("error", str(error)))
            wire.flush(time.monotonic())
    finally:
        os.close(master)
        os.close(slave)
        conn.close()
