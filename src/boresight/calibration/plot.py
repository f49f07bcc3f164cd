"""The residual plot of a calibration fit (matplotlib, the ``plot`` extra, headless)."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from boresight.calibration.fit import FitResult
from boresight.errors import BoresightError
from boresight.plot import require_matplotlib


def plot_residuals(result: FitResult, sightings, out_path: str | os.PathLike,
                   title: str = "") -> Path:
    """Plot each sighting's residual before and after the fit to an image file.

    Left: the residuals on the image (right, up), deg, under the config's model
    (grey) and the fitted one (blue). Right: each residual's size after the fit
    (colour and dot size) at the sighting's pan and tilt, deg.

    Raises
    ------
    BoresightError
        matplotlib missing, or the image cannot be written (naming the file).
    """
    figure_class = require_matplotlib()
    before = np.degrees(result.offsets_before)
    after = np.degrees(result.offsets_after)
    angles = np.degrees(np.array([s.angles_rad for s in sightings]))
    figure = figure_class(figsize=(11.0, 4.8), layout="constrained")
    vectors, by_pose = figure.subplots(1, 2)
    vectors.scatter(before[:, 0], before[:, 1], s=14, color="0.6", label="before (config)")
    vectors.scatter(after[:, 0], after[:, 1], s=14, color="tab:blue", label="after (fit)")
    vectors.axhline(0.0, color="0.8", lw=0.8)
    vectors.axvline(0.0, color="0.8", lw=0.8)
    vectors.set_xlabel("residual right (deg)")
    vectors.set_ylabel("residual up (deg)")
    vectors.set_aspect("equal", adjustable="datalim")
    vectors.legend(loc="best", fontsize="small")
    vectors.grid(True, alpha=0.3)
    size = np.degrees(result.errors_after_rad)
    points = by_pose.scatter(angles[:, 0], angles[:, 1], c=size, s=30 + 400 * size / max(
        float(size.max()), 1e-12), cmap="viridis")
    figure.colorbar(points, ax=by_pose, label="residual after the fit (deg)")
    by_pose.set_xlabel("pan (deg)")
    by_pose.set_ylabel("tilt (deg)")
    by_pose.grid(True, alpha=0.3)
    figure.suptitle(f"{title}{': ' if title else ''}{len(sightings)} sightings, residual RMS "
                    f"{math.degrees(result.rms_before_rad):.4f} deg before, "
                    f"{math.degrees(result.rms_after_rad):.4f} deg after "
                    f"({len(result.terms)} terms)")
    try:
        figure.savefig(out_path, dpi=110)
    except (OSError, ValueError) as error:
        raise BoresightError(f"{os.fspath(out_path)}: cannot write the plot: {error}") from None
    return Path(out_path)
