"""The composition root: the one place that turns :class:`config.Settings` into objects.

Everything below it (kinematics, trajectory, the driver, the controller, the
virtual bus) takes plain parameters; the verbs ask this module for a wired unit.
A new front end calls :func:`open_unit`; a new transport is one entry in the
transport registry here.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

from boresight import config, geometry
from boresight.kinematics import PanTilt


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


@contextlib.contextmanager
def open_unit(settings: config.Settings, pantilt: PanTilt, port: str | None = None,
              log_path: str | None = None) -> Iterator[Any]:
    """A :class:`~boresight.controller.Controller` on the unit at ``port``
    (default ``settings.bus.port``), logging to ``log_path`` (if given).

    On every exit path (errors, Ctrl-C included) the driver applies the torque
    policy and closes, then the log is flushed and closed.
    """
    from boresight.dynamixel import Driver
    from boresight.telemetry import TickLog

    with contextlib.ExitStack() as stack:
        log = stack.enter_context(TickLog(log_path)) if log_path else None
        driver = stack.enter_context(Driver(settings, port=port))
        yield controller_from_settings(settings, driver, pantilt, log=log)


# -- motion and control


def motion_limits_from_settings(settings: config.Settings):
    """The :class:`~boresight.planning.MotionLimits` a config sets: the joints'
    ``max_speed_deg_s`` and ``max_accel_deg_s2``, and ``[motion]`` as the default move."""
    from boresight.planning import MotionLimits, MoveOptions

    motion = settings.motion
    return MotionLimits(
        joint_speed_rad_s=tuple(j.max_speed_rad_s for j in settings.joints),
        joint_accel_rad_s2=tuple(j.max_accel_rad_s2 for j in settings.joints),
        defaults=MoveOptions(profile=motion.profile, speed_rad_s=motion.speed_rad_s,
                             accel_rad_s2=motion.accel_rad_s2))


def controller_options_from_settings(settings: config.Settings):
    """The :class:`~boresight.controller.ControllerOptions` a config sets
    (``[controller]``, ``bus.read_every_ticks`` and the motion limits)."""
    from boresight.controller import ControllerOptions

    return ControllerOptions(
        rate_hz=settings.controller.rate_hz,
        read_every_ticks=settings.bus.read_every_ticks,
        settle_tolerance_ticks=settings.controller.settle_tolerance_ticks,
        settle_timeout_s=settings.controller.settle_timeout_s,
        limits=motion_limits_from_settings(settings))


def controller_from_settings(settings: config.Settings, driver, pantilt: PanTilt,
                             log=None):
    """A :class:`~boresight.controller.Controller` over an entered ``driver``, on the
    real clock, writing ticks to ``log`` (a :class:`~boresight.telemetry.TickLog`)
    if given."""
    from boresight.controller import Controller

    return Controller(controller_options_from_settings(settings), driver, pantilt, log=log)
