"""The composition root: the one place that turns :class:`config.Settings` into objects.

Everything below it (kinematics, trajectory, the driver, the controller, the
virtual bus) takes plain parameters; the verbs ask this module for a wired unit.
A new front end calls :func:`open_unit`; a new transport is one entry in
:data:`TRANSPORTS` (a function that opens it).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from boresight import config, dynamixel, geometry
from boresight.controller import Controller, ControllerOptions
from boresight.errors import ConfigError
from boresight.kinematics import PanTilt
from boresight.planning import MotionLimits, MoveOptions
from boresight.targets import Site
from boresight.telemetry import TickLog

#: Allowance past a reply's wire time on a virtual bus the root spawned, ms: a servo
#: there never answers late, so only a dropped reply (a fault) waits this long.
SIM_REPLY_MARGIN_MS = 250.0

#: The config key (under ``joints.<name>``) each :class:`dynamixel.JointSpec` field comes from.
_JOINT_KEYS = {"model": "model", "zero_ticks": "zero_ticks", "max_rad": "max_deg"}


def pantilt_from_settings(settings: config.Settings) -> PanTilt:
    """The unit a config describes (``[mount]`` and the joints' limits)."""
    mount = settings.mount
    return PanTilt(
        world_from_mount=geometry.transform_from(geometry.matrix_from_rpy(mount.rpy_rad),
                                                 mount.position_m),
        tilt_axis_in_pan=mount.tilt_axis_in_pan_m,
        boresight_in_tilt=mount.boresight_in_tilt_m,
        pan_limits=settings.pan.limits_rad,
        tilt_limits=settings.tilt.limits_rad,
    )


def site_from_settings(settings: config.Settings) -> Site:
    """The :class:`~boresight.targets.Site` of ``[site]`` (heading; position if given)."""
    site = settings.site
    located = site.latitude_rad is not None
    return Site(heading_rad=site.heading_rad,
                latitude_deg=math.degrees(site.latitude_rad) if located else None,
                longitude_deg=math.degrees(site.longitude_rad) if located else None,
                altitude_m=site.altitude_m)


# -- transports: a port name -> the serial port the driver opens -----------------------------

@dataclass(frozen=True)
class Transport(dynamixel.PortLink):
    """An opened transport: the port the driver opens, and what stands behind it.

    Attributes
    ----------
    sim : boresight.sim.VirtualBus or None
        The virtual bus behind the port, if the root started one (its spy log and
        register backdoor are for tests and tools).
    """

    sim: Any = None


def _serial_device(settings: config.Settings, port: str, stack: contextlib.ExitStack
                   ) -> Transport:
    """A device as named (``/dev/ttyUSB0``, ``COM3``, a pty someone else serves)."""
    return Transport(port)


def _spawned_virtual_bus(settings: config.Settings, port: str, stack: contextlib.ExitStack
                         ) -> Transport:
    """A :class:`~boresight.sim.VirtualBus` from ``settings.sim`` in its own process, on a
    pty; stopped when the transport closes.

    The reply allowance is :data:`SIM_REPLY_MARGIN_MS` plus twice the bus's simulated
    USB latency, so that a loaded machine delaying the pty (or descheduling the
    SDK's polling) is never taken for a lost reply.
    """
    from boresight.sim import VirtualBus

    sim = stack.enter_context(VirtualBus(settings.sim, settings.bus.baud))
    return Transport(sim.port, SIM_REPLY_MARGIN_MS + 2.0 * settings.sim.usb_latency_ms, sim=sim)


def _in_process_virtual_bus(settings: config.Settings, port: str,
                            stack: contextlib.ExitStack) -> Transport:
    """A :class:`~boresight.sim.inprocess.InProcessBus` from ``settings.sim`` in this
    process, behind a pyserial port on the real clock; stopped when the transport closes.
    A servo there never answers late, so a reply is lost only by a fault."""
    from boresight.sim.inprocess import open_inprocess

    sim = stack.enter_context(open_inprocess(settings.sim, settings.bus.baud))
    return Transport(sim.port, SIM_REPLY_MARGIN_MS, open_serial=sim.open_serial,
                     clock_s=sim.clock_s, sim=sim)


#: Port names with a transport of their own; any other name is a serial device.
TRANSPORTS: dict[str, Callable[[config.Settings, str, contextlib.ExitStack], Transport]] = {
    "sim": _spawned_virtual_bus,
    "inprocess": _in_process_virtual_bus,
}


@contextlib.contextmanager
def open_transport(settings: config.Settings, port: str | None = None) -> Iterator[Transport]:
    """The transport for ``port`` (default, and for ``""``: ``settings.bus.port``), closed
    on exit."""
    name = port or settings.bus.port
    with contextlib.ExitStack() as stack:
        yield TRANSPORTS.get(name, _serial_device)(settings, name, stack)


# -- the driver --------------------------------------------------------------------------------

@contextlib.contextmanager
def _config_keys(settings: config.Settings) -> Iterator[None]:
    """Re-raise a joint's spec error as a :class:`ConfigError` naming the file and key."""
    try:
        yield
    except dynamixel.JointSpecError as error:
        raise ConfigError(error.reason, settings.path,
                          f"joints.{error.joint}.{_JOINT_KEYS[error.field]}") from None


def codec_from_settings(settings: config.Settings) -> dynamixel.JointCodec:
    """The joints' angle <-> tick codec.

    Raises
    ------
    ConfigError
        A joint's limits do not fit its servo (naming the file and key).
    """
    joints = [dynamixel.JointSpec(
        name=j.name, servo_id=j.servo_id, model=j.model, zero_ticks=j.zero_ticks,
        direction=j.direction, min_rad=j.min_rad, max_rad=j.max_rad,
        max_speed_rad_s=j.max_speed_rad_s, max_accel_rad_s2=j.max_accel_rad_s2)
        for j in settings.joints]
    with _config_keys(settings):
        return dynamixel.JointCodec(joints)


def driver_options_from_settings(settings: config.Settings) -> dynamixel.DriverOptions:
    """The driver's options from ``[bus]``."""
    bus = settings.bus
    return dynamixel.DriverOptions(
        baud=bus.baud, retry_budget=bus.retries, return_delay_us=bus.return_delay_us,
        servo_profile=bus.servo_profile, fast_read=bus.fast_read, on_exit=bus.on_exit)


@contextlib.contextmanager
def bus_from_settings(settings: config.Settings, port: str | None = None
                      ) -> Iterator[dynamixel.Bus]:
    """An open :class:`dynamixel.Bus` on ``port`` (default ``settings.bus.port``), for
    verbs that address servos one by one (``scan``, ``reboot``)."""
    with open_transport(settings, port) as transport, \
            dynamixel.Bus(transport, settings.bus.baud,
                          retry_budget=settings.bus.retries) as bus:
        yield bus


@contextlib.contextmanager
def driver_from_settings(settings: config.Settings, port: str | None = None, *,
                         configure: bool = True) -> Iterator[dynamixel.Driver]:
    """An entered :class:`dynamixel.Driver` for the joints of ``settings`` on ``port``
    (default ``settings.bus.port``); its :attr:`~dynamixel.Driver.link` is the
    :class:`Transport` (``driver.link.sim``: the virtual bus the root started).

    ``configure`` as for :class:`dynamixel.Driver`. On exit the driver applies its
    torque policy and closes, then the transport closes.

    Raises
    ------
    ConfigError
        A joint does not fit its servo, or the servo found is not the model
        configured (naming the file and key).
    """
    codec = codec_from_settings(settings)
    options = driver_options_from_settings(settings)
    with open_transport(settings, port) as transport, contextlib.ExitStack() as stack:
        with _config_keys(settings):
            driver = stack.enter_context(
                dynamixel.Driver(codec, transport, options, configure=configure))
        yield driver


# -- motion and control -------------------------------------------------------------------

def motion_limits_from_settings(settings: config.Settings) -> MotionLimits:
    """The :class:`~boresight.planning.MotionLimits` a config sets: the joints'
    ``max_speed_deg_s`` and ``max_accel_deg_s2``, and ``[motion]`` as the default move."""
    motion = settings.motion
    return MotionLimits(
        joint_speed_rad_s=tuple(j.max_speed_rad_s for j in settings.joints),
        joint_accel_rad_s2=tuple(j.max_accel_rad_s2 for j in settings.joints),
        defaults=MoveOptions(profile=motion.profile, speed_rad_s=motion.speed_rad_s,
                             accel_rad_s2=motion.accel_rad_s2))


def controller_options_from_settings(settings: config.Settings) -> ControllerOptions:
    """The :class:`~boresight.controller.ControllerOptions` a config sets
    (``[controller]``, ``bus.read_every_ticks`` and the motion limits)."""
    return ControllerOptions(
        rate_hz=settings.controller.rate_hz,
        read_every_ticks=settings.bus.read_every_ticks,
        settle_tolerance_ticks=settings.controller.settle_tolerance_ticks,
        settle_timeout_s=settings.controller.settle_timeout_s,
        limits=motion_limits_from_settings(settings))


def controller_from_settings(settings: config.Settings, driver: dynamixel.Driver,
                             pantilt: PanTilt, log: TickLog | None = None) -> Controller:
    """A :class:`~boresight.controller.Controller` over an entered ``driver``, on the
    real clock, writing ticks to ``log`` (a :class:`~boresight.telemetry.TickLog`)
    if given."""
    return Controller(controller_options_from_settings(settings), driver, pantilt, log=log)


# -- the whole unit --------------------------------------------------------------------------

@contextlib.contextmanager
def open_unit(settings: config.Settings, pantilt: PanTilt, port: str | None = None,
              log_path: str | None = None) -> Iterator[Controller]:
    """A :class:`~boresight.controller.Controller` on the unit at ``port``
    (default ``settings.bus.port``), logging to ``log_path`` (if given).

    On every exit path (errors, Ctrl-C included) the driver applies the torque
    policy and closes, then the log is flushed and closed.
    """
    with contextlib.ExitStack() as stack:
        log = stack.enter_context(TickLog(log_path)) if log_path else None
        driver = stack.enter_context(driver_from_settings(settings, port))
        yield controller_from_settings(settings, driver, pantilt, log=log)
