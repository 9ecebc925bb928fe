"""Text for people: an operation's progress while a call waits, and calibration reports.

The same forms as ``cellctl``'s::

    from cellclient import CellClient, ProgressPrinter, calibration_report

    with CellClient() as cell, cell.lease():
        result = cell.calibrate_laser(progress=ProgressPrinter())
        print(calibration_report(result.calibration))
"""

from __future__ import annotations

import math
import sys
from typing import IO, List, Optional, Sequence, Tuple

from ._proto import calibration_service_pb2, geometry_pb2, operation_pb2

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
