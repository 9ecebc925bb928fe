"""What the client tests on the mock cell share: a real cell-server on a fast mock cell, the
default part's fillet and where the laser looks at it, small geometry, cellctl, and a PNG's
header. Imported by test_localisation.py and test_execution.py (pytest puts this folder on
``sys.path``).

The mock cell runs ``REAL_TIME_FACTOR`` times faster than real time with its arm's kinematic
errors off (``KINEMATIC_ERRORS_OFF_TOML``): the tests of the clients check the clients, not the
procedures' accuracy against the arm's errors (that is the server tests' concern). The laser is
put where it sees the default part's fillet as tests/server/api/test_server_teaching.cpp puts it:
``STANDOFF_MM`` out along the fillet's bisector at a point of the true feature curve
(SimService), its x along the edge, planned with the scanner's drawing mounting.

Environment (set by CTest): ``CELL_SERVER`` and ``CELLCTL`` are the binaries under test.
"""

from __future__ import annotations

import contextlib
import math
import struct
import subprocess
import time
from pathlib import Path
from typing import Iterator, Sequence, Tuple

import pytest

from cellclient import CellClient, CellError, make_pose, unpack_response
from cellclient.testing import (
    KINEMATIC_ERRORS_OFF_TOML, ServerProcess, binary_from_env, running_server,
    write_mock_cell_config)
from cell.v1 import geometry_pb2, robot_service_pb2, sensor_service_pb2

#: Simulated seconds per wall second: the fastest the client tests run the mock cell.
REAL_TIME_FACTOR = 20.0
#: The scanner's drawing mounting T_wrist_laser (deploy/mock-cell.toml [scanner.mounting]) [mm].
WRIST_LASER_MM = (20.0, 0.0, 45.0)
#: The laser's distance from the feature along its bisector [mm]: mid-range, the key areas'
#: default stand-off.
STANDOFF_MM = 105.0
#: The first 8 bytes of every PNG file.
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

Vec = Tuple[float, float, float]
Mat = Tuple[Vec, Vec, Vec]  # rows


@contextlib.contextmanager
def mock_cell_server(work: Path) -> Iterator[ServerProcess]:
    """The cell-server of $CELL_SERVER on the fast mock cell without kinematic errors, data in
    ``work``; SIGTERM at the end, which it must answer with exit 0."""
    config = write_mock_cell_config(work / "mock-cell.toml", REAL_TIME_FACTOR,
                                    KINEMATIC_ERRORS_OFF_TOML)
    # A lease timeout of 1 s: the simulation takes a core; the client tests check their
    # procedures, not the deadman.
    with running_server(work, ["--mock-cell-config", str(config),
                               "--lease-timeout-ms", "1000"]) as process:
        yield process


# -- geometry (no numpy on Debian's python3 here) ---------------------------------------------


def sub(a: Sequence[float], b: Sequence[float]) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def add(a: Sequence[float], b: Sequence[float]) -> Vec:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def scale(a: Sequence[float], k: float) -> Vec:
    return (a[0] * k, a[1] * k, a[2] * k)


def dot(a: Sequence[float], b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: Sequence[float], b: Sequence[float]) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def unit(a: Sequence[float]) -> Vec:
    return scale(a, 1.0 / math.sqrt(dot(a, a)))


def rotation(q: "geometry_pb2.Quaternion") -> Mat:
    w, x, y, z = q.w, q.x, q.y, q.z
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def quaternion(r: Mat) -> Tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method), normalised."""
    t = r[0][0] + r[1][1] + r[2][2]
    if t > 0:
        s = 2 * math.sqrt(1 + t)
        q = (s / 4, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s)
    else:
        i = max(range(3), key=lambda k: r[k][k])
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * math.sqrt(1 + r[i][i] - r[j][j] - r[k][k])
        v = [0.0, 0.0, 0.0]
        v[i] = s / 4
        v[j] = (r[j][i] + r[i][j]) / s
        v[k] = (r[k][i] + r[i][k]) / s
        q = ((r[k][j] - r[j][k]) / s, v[0], v[1], v[2])
    n = math.sqrt(sum(c * c for c in q))
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def apply(r: Mat, v: Sequence[float]) -> Vec:
    return (dot(r[0], v), dot(r[1], v), dot(r[2], v))


def transpose(r: Mat) -> Mat:
    return ((r[0][0], r[1][0], r[2][0]), (r[0][1], r[1][1], r[2][1]),
            (r[0][2], r[1][2], r[2][2]))


def matmul(a: Mat, b: Mat) -> Mat:
    bt = transpose(b)
    return tuple(tuple(dot(row, col) for col in bt) for row in a)  # type: ignore[return-value]


def xyz(v: "geometry_pb2.Vector3Mm") -> Vec:
    return (v.x_mm, v.y_mm, v.z_mm)


def pose_of(r: Mat, t: Sequence[float]) -> "geometry_pb2.Pose":
    return make_pose(t[0], t[1], t[2], *quaternion(r))


def transform(pose: "geometry_pb2.Pose", p: Sequence[float]) -> Vec:
    return add(apply(rotation(pose.orientation), p), xyz(pose.position))


def angle_deg(a: "geometry_pb2.Quaternion", b: "geometry_pb2.Quaternion") -> float:
    """The angle of the rotation between two unit quaternions [deg] (atan2: exact near 0)."""
    # conj(a) * b
    w = a.w * b.w + a.x * b.x + a.y * b.y + a.z * b.z
    x = a.w * b.x - a.x * b.w - a.y * b.z + a.z * b.y
    y = a.w * b.y + a.x * b.z - a.y * b.w - a.z * b.x
    z = a.w * b.z - a.x * b.y + a.y * b.x - a.z * b.w
    return math.degrees(2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w)))


def pose_numbers(pose: "geometry_pb2.Pose") -> str:
    """A pose as cellctl's X,Y,Z,QW,QX,QY,QZ."""
    p, q = pose.position, pose.orientation
    return ",".join(repr(v) for v in (p.x_mm, p.y_mm, p.z_mm, q.w, q.x, q.y, q.z))


# -- the cell ----------------------------------------------------------------------------------


class Part:
    """The placed part: its pose T_base_part (the base is the world on the default mock cell),
    its true feature curve in the part frame and, per point, the fillet's bisector out of the
    block."""

    def __init__(self, cell: CellClient) -> None:
        curves = cell.get_feature_curve()
        self.pose = curves.world_part_pose
        self._rotation = rotation(self.pose.orientation)
        self.points_part = [xyz(p) for p in curves.part_curves[0].points]

    def bisector_part(self, i: int) -> Vec:
        """The fillet's normal at point ``i`` in the part frame: the section's corner is at
        (0, h) in (inward, z), the feature at (m, h - m) (procedural_part.cpp), so the normal is
        z minus inward, inward being the plan tangent turned right."""
        tangent = sub(self.points_part[i + 5], self.points_part[i - 5])
        inward = unit((tangent[1], -tangent[0], 0.0))
        return unit(sub((0.0, 0.0, 1.0), inward))

    def laser_frame_part(self, i: int) -> Tuple[Mat, Vec]:
        """The laser STANDOFF_MM out along the bisector at point ``i``, its z onto the feature,
        its x along the edge, in the part frame: (rotation, position)."""
        p, n = self.points_part[i], self.bisector_part(i)
        x = sub(self.points_part[i + 5], self.points_part[i - 5])
        x = unit(sub(x, scale(n, dot(x, n))))
        z = scale(n, -1.0)
        y = cross(z, x)
        return transpose((x, y, z)), add(p, scale(n, STANDOFF_MM))

    def look_pose(self, i: int, wrist_tool: Tuple[Mat, Vec]) -> "geometry_pb2.Pose":
        """T_base_tool that puts the laser at laser_frame_part(i) (with the drawing's
        T_wrist_laser, which has no rotation)."""
        r_part_laser, t_part_laser = self.laser_frame_part(i)
        r_base_laser = matmul(self._rotation, r_part_laser)
        t_base_laser = transform(self.pose, t_part_laser)
        t_base_wrist = sub(t_base_laser, apply(r_base_laser, WRIST_LASER_MM))
        r_wrist_tool, t_wrist_tool = wrist_tool
        return pose_of(matmul(r_base_laser, r_wrist_tool),
                       add(t_base_wrist, apply(r_base_laser, t_wrist_tool)))


def wrist_tool(cell: CellClient) -> Tuple[Mat, Vec]:
    """The controller's T_wrist_tool, from the reported flange and tool poses."""
    state = cell.get_robot_state().state
    rw, tw = rotation(state.base_wrist_pose.orientation), xyz(state.base_wrist_pose.position)
    rt, tt = rotation(state.base_tool_pose.orientation), xyz(state.base_tool_pose.position)
    rwt = transpose(rw)
    return matmul(rwt, rt), apply(rwt, sub(tt, tw))


def cell_seconds(cell: CellClient) -> float:
    t = cell.get_sim_clock().cell_time
    return t.seconds + t.nanos * 1e-9


def look_at(cell: CellClient, part: Part, i: int,
            client_name: str = "test-look") -> "sensor_service_pb2.Profile":
    """Moves the laser onto the feature at point ``i`` (under a lease of ``client_name``) and
    lets the arm settle; then takes one profile (which is then the scanner's latest)."""
    with cell.lease(client_name):
        op = cell.move_to(base_tool_pose=part.look_pose(i, wrist_tool(cell)), speed_fraction=0.5)
        unpack_response(cell.wait_operation(op.name, timeout_s=120),
                        robot_service_pb2.MoveToResult)
        settled = cell_seconds(cell) + 1.5
        while cell_seconds(cell) < settled:
            time.sleep(0.01)
        return cell.trigger_profile().profile


def cellctl(server: ServerProcess, *args: str,
            timeout_s: float = 300.0) -> "subprocess.CompletedProcess[str]":
    """Runs cellctl against ``server`` (output captured, not a terminal)."""
    return subprocess.run(
        [str(binary_from_env("CELLCTL")), "--address", server.address,
         "--client-name", "test-cellctl", *args],
        capture_output=True, text=True, timeout=timeout_s, check=False)


def refused(call, *args, **kwargs) -> CellError:  # type: ignore[no-untyped-def]
    """The CellError that ``call(*args, **kwargs)`` raises (the test fails if it does not)."""
    with pytest.raises(CellError) as caught:
        call(*args, **kwargs)
    return caught.value


def png_size(data: bytes) -> Tuple[int, int]:
    """Width and height [px] of a PNG from its signature and its first chunk, IHDR; fails on
    anything else."""
    assert data[:8] == PNG_SIGNATURE, f"not a PNG signature: {data[:8]!r}"
    length, kind = struct.unpack(">I4s", data[8:16])
    assert (length, kind) == (13, b"IHDR"), (length, kind)
    width, height = struct.unpack(">II", data[16:24])
    return width, height
