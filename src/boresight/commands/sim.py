"""``boresight sim``: serve a virtual Dynamixel bus on a pty until SIGINT or SIGTERM."""

from __future__ import annotations

import argparse
import dataclasses
import signal
import threading

from boresight import config
from boresight.codes import baud_register_for
from boresight.commands import emit, load_settings
from boresight.errors import BusError, ConfigError
from boresight.sim import VirtualBus


def register(subparsers, common: argparse.ArgumentParser) -> None:
    """Add the ``sim`` verb."""
    parser = subparsers.add_parser(
        "sim", parents=[common], help="serve virtual X-series servos on a pseudo-terminal",
        description="Serve simulated Dynamixel X-series servos that answer Protocol 2.0 on a "
                    "pseudo-terminal; print its path (with --json a first line "
                    '{"port": ...}), then serve until SIGINT or SIGTERM. Servos come from '
                    "--servo, else the config's [sim] section, else the default unit.")
    parser.add_argument("--servo", action="append", metavar="SPEC", default=[],
                        help="ID[:MODEL][:KEY=VALUE...]; MODEL a name (XL430-W250) or number "
                             "(1060); KEY fw, pos (ticks) or a control-table item with "
                             "underscores (Return_Delay_Time=0); repeat for more servos")
    parser.add_argument("--baud", type=int, metavar="B",
                        help="baud rate of servos that do not set Baud_Rate (default: bus.baud)")
    parser.add_argument("--timing", choices=config.TIMINGS,
                        help="wire timing (default: sim.timing, realistic)")
    parser.set_defaults(func=run)


def sim_settings_from(args: argparse.Namespace, settings: config.Settings) -> config.SimSettings:
    """The ``[sim]`` settings with the command line's servos and timing applied."""
    sim = settings.sim
    if args.servo:
        servos = tuple(config.parse_servo_spec(spec) for spec in args.servo)
        ids = [s.servo_id for s in servos]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"duplicate servo ids in {ids}", key="--servo")
        sim = dataclasses.replace(sim, servos=servos)
    if args.timing:
        sim = dataclasses.replace(sim, timing=args.timing)
    return sim


def run(args: argparse.Namespace) -> int:
    """Serve the bus until SIGINT or SIGTERM; 0 on a clean stop."""
    settings = load_settings(args)
    sim = sim_settings_from(args, settings)
    baud = settings.bus.baud if args.baud is None else args.baud
    baud_register_for(baud)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with VirtualBus(sim, baud) as bus:
            servos = [{"id": s.servo_id, "model": s.model.name, "model_number": s.model.number,
                       "fw": s.firmware} for s in sim.servos]
            names = ", ".join(f"{s['model']} id {s['id']}" for s in servos)
            emit(args, {"port": bus.port, "baud": baud, "timing": sim.timing, "servos": servos},
                 f"virtual bus on {bus.port}: {names} at {baud} bit/s, {sim.timing} timing "
                 "(Ctrl-C to stop)")
            while not stop.wait(0.2):
                if not bus.alive:
                    raise BusError("virtual bus: the bus process died")
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
