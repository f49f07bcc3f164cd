"""Benchmark the in-process virtual bus through the real ``dynamixel-sdk`` (issue 9).

One control cycle, as in ``bench_bus.py``: a GroupSyncWrite of Goal Position to
2 servos, then a Fast GroupSyncRead of Present Position, in ``realistic`` timing
at 1 Mbps (Return Delay Time 0), against the *wire-time ceiling* (the cycles/s
of a wire busy all the time). On the real clock the ratio says how much of the
wire time the client and the transport waste (target >= 0.9); on a fake clock the
cycle takes exactly its wire time, so the ratio is 1 by construction, a check
of the wire model.

``tools/bench_loop.py`` can call :func:`measure_inprocess`. Run::

    python tools/bench_inprocess.py [--cycles 2000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import dynamixel_sdk as sdk
from bench_bus import BAUD, SERVO_IDS, port_cycles_s, sim_settings, wire_ceiling_cycles_s

from boresight.sim.inprocess import FakeClock, InProcessBus


class InProcessPortHandler(sdk.PortHandler):
    """The SDK's port handler on an in-process bus's port and clock (the two hooks the
    driver's port handler takes as ``open_serial`` and ``clock_s``)."""

    def __init__(self, bus: InProcessBus):
        super().__init__(bus.port)
        self.bus = bus

    def setupPort(self, cflag_baud: int) -> bool:  # noqa: N802 - the SDK's names
        if self.is_open:
            self.closePort()
        self.ser = self.bus.open_serial(port=self.port_name, baudrate=self.baudrate,
                                        bytesize=8, timeout=0)
        self.is_open = True
        self.ser.reset_input_buffer()
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True

    def getCurrentTime(self) -> float:  # noqa: N802
        return self.bus.clock_s() * 1000.0


def inprocess_cycles_s(cycles: int, clock: Callable[[], float] = time.monotonic,
                       fast: bool = True) -> tuple[float, int]:
    """``(cycles/s on clock, failed transfers)`` of the SDK cycle on an in-process bus."""
    with InProcessBus(sim_settings("realistic"), BAUD, clock) as bus:
        port = InProcessPortHandler(bus)
        port.baudrate = BAUD
        if not port.openPort():
            raise RuntimeError(f"cannot open {bus.port}")
        try:
            return port_cycles_s(port, cycles, fast, clock)
        finally:
            port.closePort()


def measure_inprocess(cycles: int = 2000, repeat: int = 3) -> dict:
    """The in-process cycle rate on the real clock (best of ``repeat``) and on a fake
    clock, each with its ratio to the wire-time ceiling, and the failed transfers."""
    ceiling = wire_ceiling_cycles_s(len(SERVO_IDS), fast=True)
    runs = [inprocess_cycles_s(cycles) for _ in range(repeat)]
    fake_rate, fake_failures = inprocess_cycles_s(cycles, FakeClock())
    real_rate = max(rate for rate, _ in runs)
    return {"wire_ceiling_hz": ceiling,
            "inprocess_hz": real_rate, "inprocess_vs_ceiling": real_rate / ceiling,
            "inprocess_fake_clock_vs_ceiling": fake_rate / ceiling,
            "inprocess_failures": sum(failures for _, failures in runs) + fake_failures}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    report = measure_inprocess(args.cycles, args.repeat)
    print(f"sync write + fast sync read, {len(SERVO_IDS)} servos, realistic, "
          f"{BAUD // 1000} kbps, in process ({args.repeat} x {args.cycles} cycles):")
    print(f"  real clock: {report['inprocess_hz']:8.0f} cycles/s = "
          f"{report['inprocess_vs_ceiling']:.3f} x the wire-time ceiling "
          f"({report['wire_ceiling_hz']:.0f} cycles/s; target >= 0.9)")
    print(f"  fake clock: {report['inprocess_fake_clock_vs_ceiling']:.6f} x the ceiling "
          f"(the wire model, exactly); {report['inprocess_failures']} failed transfers")


if __name__ == "__main__":
    main()
