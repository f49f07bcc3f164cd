"""``boresight solve X Y Z``: the look-at frame and pan/tilt angles for a target point."""

from __future__ import annotations

import argparse
import math

import numpy as np

from boresight import geometry
from boresight.commands import emit, finite_float, load_settings
from boresight.unit import pantilt_from_settings


def register(subparsers, common: argparse.ArgumentParser) -> None:
    """Add the ``solve`` verb."""
    parser = subparsers.add_parser(
        "solve", parents=[common], help="pan/tilt angles that point the boresight at a target",
        description="Solve the exact pan/tilt whose boresight ray passes through the target "
                    "point (world frame, m), mount pose and axis offsets included; print the "
                    "look-at frame, its quaternion and the angles.")
    for axis in "XYZ":
        parser.add_argument(axis.lower(), metavar=axis, type=finite_float,
                            help=f"target {axis} in the world frame, m")
    parser.add_argument("--near", nargs=2, type=finite_float, metavar=("PAN_DEG", "TILT_DEG"),
                        help="of the equivalent solutions take the one nearest these angles "
                             "(default 0 0)")
    parser.add_argument("--clamp", action="store_true",
                        help="if out of reach, print the nearest reachable angles and the "
                             "remaining pointing error instead of failing")
    parser.set_defaults(func=run)


def _row(values) -> str:
    return "[" + ", ".join(f"{v: .6f}" for v in values) + "]"


def run(args: argparse.Namespace) -> int:
    """Solve the target of ``args`` and print the result."""
    pantilt = pantilt_from_settings(load_settings(args))
    target = np.array([args.x, args.y, args.z])
    near = None if args.near is None else np.radians(args.near)
    if args.clamp:
        angles, error_rad = pantilt.solve(target, near, clamp=True)
    else:
        angles, error_rad = pantilt.solve(target, near), None
    boresight = pantilt.forward(angles[0], angles[1])
    frame = pantilt.look_at_frame(target, near, clamp=args.clamp)
    quat = geometry.quat_from_matrix(frame)
    pan_deg, tilt_deg = (math.degrees(v) for v in angles)
    data = {
        "target_m": target.tolist(),
        "pan_deg": pan_deg,
        "tilt_deg": tilt_deg,
        "quaternion_xyzw": quat.tolist(),
        "frame": frame.tolist(),
        "origin_m": boresight[:3, 3].tolist(),
        "boresight_quaternion_xyzw": geometry.quat_from_matrix(boresight[:3, :3]).tolist(),
    }
    lines = [
        f"target      {_row(target)} m (world)",
        f"origin      {_row(data['origin_m'])} m (boresight ray starts here)",
        "frame       look-at (columns right, up, direction; boresight = -direction)",
        *(f"            {_row(row)}" for row in frame),
        f"quaternion  {_row(quat)} (x, y, z, w of the frame)",
        f"pan         {pan_deg:.6f} deg",
        f"tilt        {tilt_deg:.6f} deg",
    ]
    if error_rad is not None:
        data["pointing_error_deg"] = math.degrees(float(error_rad))
        lines.append(f"error       {data['pointing_error_deg']:.6f} deg (clamped to the limits)")
    emit(args, data, "\n".join(lines))
    return 0
