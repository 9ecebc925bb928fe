"""For people: an operation's progress while a call waits, calibration reports, and the plot
of a run's tracking error.

The same forms as ``cellctl``'s::

    from cellclient import CellClient, ProgressPrinter, calibration_report, plot_tracking_error

    with CellClient() as cell, cell.lease():
        result = cell.calibrate_laser(progress=ProgressPrinter())
        print(calibration_report(result.calibration))
        run = cell.execute_path("seam", speed_mm_per_s=10, progress=ProgressPrinter()).run
    plot_tracking_error(run, "tracking-error.png")   # needs matplotlib
"""

from __future__ import annotations

import math
import os
import statistics
import sys
from typing import IO, List, Optional, Sequence, Tuple, Union

from ._proto import calibration_service_pb2, execution_service_pb2, geometry_pb2, operation_pb2

_KIND_WORDS = {
    calibration_service_pb2.CALIBRATION_KIND_LASER: "laser",
    calibration_service_pb2.CALIBRATION_KIND_TOOL: "tool",
    calibration_service_pb2.CALIBRATION_KIND_OVERHEAD_CAMERA: "overhead",
}
_POSE_LABELS = {
    calibration_service_pb2.CALIBRATION_KIND_LASER: "T_wrist_laser",
    calibration_service_pb2.CALIBRATION_KIND_TOOL: "T_wrist_tool",
}


class ProgressPrinter:
    """A ``progress`` callback: shows an operation's stage and percent as it runs.

    On a terminal one line, a bar with the percent and the stage, redrawn in place (``\\r``)
    when it changes; otherwise (a pipe, a log file) a plain line ``"stage N%"`` per stage and
    per 10 %. Call :meth:`finish` (or let the operation end: a state with ``done`` does it)
    before printing anything else.

    Args:
        stream: Where to write; default ``sys.stderr``.
        redraw: The terminal form; default: whether ``stream`` is a terminal.
    """

    BAR_WIDTH = 24

    def __init__(self, stream: Optional[IO[str]] = None, redraw: Optional[bool] = None) -> None:
        self._stream = stream if stream is not None else sys.stderr
        isatty = getattr(self._stream, "isatty", None)
        self._redraw = bool(isatty and isatty()) if redraw is None else redraw
        self._shown = ""
        self._decile = -1
        self._open = False

    def __call__(self, operation: "operation_pb2.Operation") -> None:
        stage = operation.metadata.stage
        percent = min(max(operation.metadata.progress_percent, 0.0), 100.0)
        if not self._redraw:
            decile = int(percent // 10)
            if (stage, decile) != (self._shown, self._decile):
                self._shown, self._decile = stage, decile
                self._stream.write(f"{stage} {round(percent)}%\n")
                self._stream.flush()
        else:
            filled = round(percent / 100.0 * self.BAR_WIDTH)
            text = (f"[{'#' * filled}{'.' * (self.BAR_WIDTH - filled)}] "
                    f"{round(percent):3d}%  {stage}")
            if text != self._shown:
                self._stream.write("\r" + text.ljust(len(self._shown)))
                self._stream.flush()
                self._shown = text
                self._open = True
        if operation.done:
            self.finish()

    def finish(self) -> None:
        """Ends the redrawn line (a newline); idempotent."""
        if self._open:
            self._stream.write("\n")
            self._stream.flush()
            self._open = False


def rpy_deg(q: "geometry_pb2.Quaternion") -> Tuple[float, float, float]:
    """Roll, pitch and yaw [deg] of a unit quaternion, R = Rz(yaw) Ry(pitch) Rx(roll): the
    convention of the configuration's drawings (``rpy_deg``). Pitch is in [-90, 90]."""
    n = math.sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z)
    if not n > 0.0:
        return (0.0, 0.0, 0.0)
    w, x, y, z = q.w / n, q.x / n, q.y / n, q.z / n
    r00 = 1.0 - 2.0 * (y * y + z * z)
    r10 = 2.0 * (x * y + w * z)
    r20 = 2.0 * (x * z - w * y)
    r21 = 2.0 * (y * z + w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    return (math.degrees(math.atan2(r21, r22)),
            math.degrees(math.asin(min(max(-r20, -1.0), 1.0))),
            math.degrees(math.atan2(r10, r00)))


def standard_deviations(
    covariance: "calibration_service_pb2.Covariance",
) -> List[Tuple[str, float]]:
    """``(label, sigma)`` for each row: the square roots of the covariance's diagonal, in the
    labels' units; empty when there is no (well-formed) covariance."""
    n = len(covariance.labels)
    if n == 0 or len(covariance.values) != n * n:
        return []
    return [(label, math.sqrt(max(0.0, covariance.values[i * n + i])))
            for i, label in enumerate(covariance.labels)]


def _vector(x: float, y: float, z: float) -> str:
    return f"[{x:.4f}, {y:.4f}, {z:.4f}]"


def _figures(figures: Sequence["calibration_service_pb2.CalibrationFigure"]) -> List[str]:
    lines = ["figures        " + ("" if figures else "(none)")]
    lines += [f"  {f.name:<32} = {f.value:.6g}" for f in figures]
    return lines


def calibration_report(c: "calibration_service_pb2.Calibration") -> str:
    """The quality report of a calibration version, as ``cellctl calibration show`` prints it:
    name, kind, whether active, the pose (mm, and rpy in degrees), rms residual, inliers,
    iterations, convergence, every figure, the poses used, the standard deviations by label,
    what produced it and from what."""
    title = c.name
    if c.display_name and c.name != f"calibrations/{c.display_name}":
        title += f'  "{c.display_name}"'
    lines = [
        f"calibration    {title}",
        f"kind           {_KIND_WORDS.get(c.kind, 'unspecified')}",
        f"active         {'yes' if c.active else 'no'}",
    ]
    if c.HasField("wrist_pose"):
        p, q = c.wrist_pose.position, c.wrist_pose.orientation
        lines += [
            f"pose           {_POSE_LABELS.get(c.kind, 'pose')}",
            f"  position     {_vector(p.x_mm, p.y_mm, p.z_mm)} mm",
            f"  rpy          {_vector(*rpy_deg(q))} deg",
            f"  quaternion   ({q.w:.6f}, {q.x:.6f}, {q.y:.6f}, {q.z:.6f})",
        ]
    if c.camera_parameters:
        lines.append(f"camera model   {len(c.camera_parameters)} bytes")
    lines += [
        f"rms residual   {c.rms_residual_mm:.4f} mm",
        f"inliers        {c.inliers}",
        f"iterations     {c.iterations}",
        f"converged      {'yes' if c.converged else 'no'}",
    ]
    lines += _figures(c.figures)
    lines.append(f"poses used     {len(c.poses)}")
    sigmas = standard_deviations(c.covariance)
    lines.append("std deviation  " + (
        "(square roots of the covariance diagonal)" if sigmas else "(no covariance)"))
    for label, sigma in sigmas:
        extra = f"  ({math.degrees(sigma):.4g} deg)" if label.endswith("_rad") else ""
        lines.append(f"  {label:<32} = {sigma:.4g}{extra}")
    created = c.create_time.ToJsonString() if c.create_time.seconds or c.create_time.nanos else "-"
    lines += [
        f"produced by    {c.produced_by or '-'}",
        f"created        {created}",
        f"inputs         {c.inputs or '-'}",
    ]
    return "\n".join(lines)


def verification_report(r: "calibration_service_pb2.VerifyCalibrationResult") -> str:
    """A re-check as ``cellctl calibrate verify`` prints it: holds or not, drift, tolerance,
    figures, the server's summary."""
    d = r.drift_vector_mm
    lines = [
        f"calibration    {r.calibration}",
        f"verdict        {'holds' if r.holds else 'NO LONGER HOLDS'}",
        f"drift          {r.drift_mm:.4f} mm  (vector {_vector(d.x_mm, d.y_mm, d.z_mm)} mm)",
        f"tolerance      {r.tolerance_mm:.4f} mm",
    ]
    lines += _figures(r.figures)
    lines.append(f"summary        {r.summary}")
    return "\n".join(lines)


_RUN_STATUS_WORDS = {
    execution_service_pb2.RUN_STATUS_SUCCEEDED: "succeeded",
    execution_service_pb2.RUN_STATUS_FAILED: "failed",
    execution_service_pb2.RUN_STATUS_CANCELLED: "cancelled",
}
_MOTION_MODE_WORDS = {
    execution_service_pb2.MOTION_MODE_BLENDED: "blended",
    execution_service_pb2.MOTION_MODE_POINT_TO_POINT: "point-to-point",
}
_TOOL_SOURCE_WORDS = {
    execution_service_pb2.TOOL_SOURCE_CALIBRATION: "calibration",
    execution_service_pb2.TOOL_SOURCE_DRAWING: "drawing",
}


def _segments(samples: Sequence["execution_service_pb2.TrackingErrorSample"]
              ) -> List[Tuple[List[float], List[float]]]:
    """The samples as (s, error) runs, split where two are more than ten times the median
    spacing apart: a gap in the series is drawn as one, not bridged."""
    steps = [abs(b.s_mm - a.s_mm) for a, b in zip(samples, samples[1:])]
    max_gap = 10.0 * statistics.median(steps) if steps else 0.0
    segments: List[Tuple[List[float], List[float]]] = []
    for i, sample in enumerate(samples):
        if i == 0 or (max_gap > 0.0 and abs(sample.s_mm - samples[i - 1].s_mm) > max_gap):
            segments.append(([], []))
        segments[-1][0].append(sample.s_mm)
        segments[-1][1].append(sample.error_mm)
    return segments


def plot_tracking_error(
    run: "execution_service_pb2.Run",
    file: Union[str, "os.PathLike[str]", IO[bytes]],
) -> None:
    """Draws the run's tracking error along the path (as the paper's Fig. 8 and 9) as a PNG
    into ``file`` (a path or a binary file object), as ``cellctl run show --plot`` does: x the
    arc length s [mm] from 0 to the path's length, y the error [mm] from 0, the samples as a
    line broken where they have a gap (the look-ahead stretch at the start has none), the
    title with the run, what was executed, the RMS and the max, and a second line with p95,
    the samples, the covered length, the speed and the status.

    ``run`` must carry its samples (:meth:`CellClient.get_run` with ``include_samples``, or an
    ``ExecutePathResult``'s run); without any the plot says so.

    Needs matplotlib (Debian's ``python3-matplotlib``), imported here only, so the rest of the
    client works without it; it draws with the Agg backend on a figure of its own (no pyplot,
    no change of the process's backend).

    Raises:
        ImportError: matplotlib is missing.
        OSError: the file cannot be written.
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise ImportError(
            "plot_tracking_error needs matplotlib (Debian: apt-get install python3-matplotlib)"
        ) from exc

    e = run.tracking_error
    executed = run.path or f'given path "{run.given_path_label}"'
    title = (f"Tracking error, {run.name} ({executed}): RMS {e.rms_mm:.4f} mm, "
             f"max {e.max_mm:.4f} mm")
    subtitle = (f"p95 {e.p95_mm:.4f} mm, {e.sample_count} samples covering "
                f"{e.covered_length_mm:.1f} of {run.path_length_mm:.1f} mm; "
                f"{_MOTION_MODE_WORDS.get(run.mode, 'unspecified')} at "
                f"{run.speed_mm_per_s:.1f} mm/s, tool from "
                f"{_TOOL_SOURCE_WORDS.get(run.tool, 'unspecified')}; "
                f"{_RUN_STATUS_WORDS.get(run.status, 'unspecified')}")

    figure = Figure(figsize=(9.6, 5.4), dpi=100)
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    for s, error in _segments(list(run.samples)):
        if len(s) == 1:
            axes.plot(s, error, "o", color="tab:blue", markersize=3)
        else:
            axes.plot(s, error, color="tab:blue", linewidth=1.2)
    if not run.samples:
        note = ("the samples were not fetched (get_run include_samples)" if e.sample_count
                else "no tracking-error samples in this run")
        axes.text(0.5, 0.5, note, transform=axes.transAxes, ha="center", va="center",
                  color="grey")
    right = run.path_length_mm if run.path_length_mm > 0 else None
    axes.set_xlim(left=0.0, right=right)
    axes.set_ylim(bottom=0.0)
    axes.set_xlabel("arc length s [mm]")
    axes.set_ylabel("tracking error [mm]")
    axes.set_title(f"{title}\n{subtitle}", loc="left", fontsize=9.5)
    axes.grid(True, color="0.9")
    figure.tight_layout()
    figure.savefig(file, format="png")
