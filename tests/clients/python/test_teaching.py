"""The teaching clients against a real cell-server on the mock cell: the Python client's edge
models, ``locate_edge``, ``teach_coarse_path`` / ``teach_fine_path``, paths and their export, and
``cellctl model`` / ``teach`` / ``path`` end to end (text, the locate PNG, exit status, the
ErrorInfo reason, the exported files byte for byte against the Python client's).

The laser is put where it sees the default part's fillet as tests/server/api/
test_server_teaching.cpp puts it: 105 mm out along the fillet's bisector at a point of the true
feature curve (SimService), its x along the edge, planned with the scanner's drawing mounting;
the edge model is learned from the region -12 to 12 mm. The mock cell runs 20 times faster than
real time with its arm's kinematic errors off (``KINEMATIC_ERRORS_OFF_TOML``): a coarse teach
needs an active laser calibration, and the tests check the clients, not the procedures'
accuracy. One short laser calibration (3 field positions, 3 orientations), two coarse teaches
of 40 mm and a fine teach along one keep the module at about 20 s of wall time.

Environment (set by CTest): ``CELL_SERVER`` and ``CELLCTL`` are the binaries under test;
``PYTHONPATH`` holds ``<build>/python`` and ``clients/python``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import struct
import time
import zlib
from pathlib import Path
from typing import Iterator, List, Sequence, Tuple

import grpc
import pytest

from cellclient import (
    POSE_COLUMNS, CellClient, CellError, path_rows, unpack_response, write_path)
from cellclient.testing import (
    KINEMATIC_ERRORS_OFF_TOML, ServerProcess, running_server,
    write_mock_cell_config)
from cell.v1 import (
    geometry_pb2, operation_pb2, robot_service_pb2, sensor_service_pb2, teaching_service_pb2)

# The geometry, the cell's clock and cellctl are shared with the other client tests.
from mockcell import (add, apply, cell_seconds, cellctl, cross, dot, matmul, rotation, scale, sub,
                      transpose, unit, wrist_tool, xyz)

#: Simulated seconds per wall second (module docstring).
REAL_TIME_FACTOR = 20.0
#: The scanner's drawing mounting T_wrist_laser (deploy/mock-cell.toml [scanner.mounting]) [mm].
WRIST_LASER_MM = (20.0, 0.0, 45.0)
#: The laser's distance from the feature along its bisector [mm]: mid-range.
STANDOFF_MM = 105.0
#: Feature curve indices (0.1 mm apart): where the model is learned, where it is located, where
#: the coarse teaches start (6 mm along the edge, as the server's coarse teaching test).
SAMPLE_INDEX = 300
LOCATE_INDEX = 600
TEACH_START_INDEX = 60
#: The region of the sample profile with the fillet and its faces [mm].
REGION_MM = (-12.0, 12.0)
#: A short coarse teach [mm].
MAX_LENGTH_MM = 40.0
#: cellctl's locate PNG [px] (clients/cellctl/teach.h).
PNG_SIZE = (960, 720)
FOUND = teaching_service_pb2.EDGE_LOCATE_STATUS_FOUND
INVALID_ARGUMENT = grpc.StatusCode.INVALID_ARGUMENT
FAILED_PRECONDITION = grpc.StatusCode.FAILED_PRECONDITION
NOT_FOUND = grpc.StatusCode.NOT_FOUND

Vec = Tuple[float, float, float]
Mat = Tuple[Vec, Vec, Vec]  # rows


# -- geometry (no numpy on Debian's python3 here) ---------------------------------------------


def quaternion(r: Mat) -> Tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    t = r[0][0] + r[1][1] + r[2][2]
    if t > 0:
        s = 2 * math.sqrt(1 + t)
        return (s / 4, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s)
    i = max(range(3), key=lambda k: r[k][k])
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2 * math.sqrt(1 + r[i][i] - r[j][j] - r[k][k])
    v = [0.0, 0.0, 0.0]
    v[i] = s / 4
    v[j] = (r[j][i] + r[i][j]) / s
    v[k] = (r[k][i] + r[i][k]) / s
    return ((r[k][j] - r[j][k]) / s, v[0], v[1], v[2])


def distance_to_polyline(q: Sequence[float], points: Sequence[Vec]) -> float:
    best = math.inf
    for a, b in zip(points, points[1:]):
        d = sub(b, a)
        t = min(max(dot(sub(q, a), d) / dot(d, d), 0.0), 1.0)
        best = min(best, math.dist(add(a, scale(d, t)), q))
    return best


# -- the cell ----------------------------------------------------------------------------------


class Part:
    """The placed part's true feature curve in the base frame (the world on the default mock
    cell) and, per point, the fillet's bisector out of the block."""

    def __init__(self, cell: CellClient) -> None:
        curves = cell.get_feature_curve()
        pose = curves.world_part_pose
        r, t = rotation(pose.orientation), xyz(pose.position)
        part = [xyz(p) for p in curves.part_curves[0].points]
        self.points = [add(apply(r, p), t) for p in part]
        self._rotation = r
        self._part = part

    def bisector(self, i: int) -> Vec:
        """The fillet's normal at point ``i``: the section's corner is at (0, h) in (inward, z),
        the feature at (m, h - m) (procedural_part.cpp), so the normal is z minus inward, inward
        being the plan tangent turned right."""
        tangent = sub(self._part[i + 5], self._part[i - 5])
        inward = unit((tangent[1], -tangent[0], 0.0))
        return apply(self._rotation, unit(sub((0.0, 0.0, 1.0), inward)))

    def look_pose(self, i: int, wrist_tool: Tuple[Mat, Vec]) -> "geometry_pb2.Pose":
        """T_base_tool that puts the laser STANDOFF_MM out along the bisector at point ``i``,
        its x along the edge, its z onto the feature (with the drawing's T_wrist_laser)."""
        p, n = self.points[i], self.bisector(i)
        x = sub(self.points[i + 5], self.points[i - 5])
        x = unit(sub(x, scale(n, dot(x, n))))
        z = scale(n, -1.0)
        y = cross(z, x)
        r_base_laser: Mat = transpose((x, y, z))  # columns x, y, z
        t_base_laser = add(p, scale(n, STANDOFF_MM))
        # T_base_wrist = T_base_laser * T_wrist_laser^-1 (no rotation on the drawing).
        t_base_wrist = sub(t_base_laser, apply(r_base_laser, WRIST_LASER_MM))
        r_wrist_tool, t_wrist_tool = wrist_tool
        r = matmul(r_base_laser, r_wrist_tool)
        t = add(t_base_wrist, apply(r_base_laser, t_wrist_tool))
        w, qx, qy, qz = quaternion(r)
        return geometry_pb2.Pose(position=geometry_pb2.Vector3Mm(x_mm=t[0], y_mm=t[1], z_mm=t[2]),
                                 orientation=geometry_pb2.Quaternion(w=w, x=qx, y=qy, z=qz))


def look_at(cell: CellClient, part: Part, i: int) -> "sensor_service_pb2.Profile":
    """Moves the laser onto the feature at point ``i``, lets the arm settle and takes one
    profile (which is then the scanner's latest)."""
    with cell.lease("test-teaching-look"):
        op = cell.move_to(base_tool_pose=part.look_pose(i, wrist_tool(cell)), speed_fraction=0.5)
        unpack_response(cell.wait_operation(op.name, timeout_s=120),
                        robot_service_pb2.MoveToResult)
        settled = cell_seconds(cell) + 1.5
        while cell_seconds(cell) < settled:
            time.sleep(0.01)
        return cell.trigger_profile().profile


def read_png(path: Path) -> Tuple[int, int, List[bytes]]:
    """Decodes an 8-bit RGB PNG (what OpenCV writes for a 3-channel image): width, height and
    the rows of RGB bytes, every filter undone. Fails on anything else or a corrupt file."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG signature"
    pos, idat, header = 8, b"", None
    while pos < len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length:pos + 12 + length])
        assert zlib.crc32(kind + body) == crc, f"bad CRC in {kind!r}"
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        elif kind == b"IEND":
            break
        pos += 12 + length
    assert header is not None, "no IHDR"
    width, height, depth, colour, _, _, interlace = header
    assert (depth, colour, interlace) == (8, 2, 0), header
    raw = zlib.decompress(idat)
    stride = width * 3
    assert len(raw) == height * (stride + 1), (len(raw), width, height)
    rows: List[bytes] = []
    previous = bytearray(stride)
    for r in range(height):
        kind = raw[r * (stride + 1)]
        line = bytearray(raw[r * (stride + 1) + 1:(r + 1) * (stride + 1)])
        if kind == 1:
            for i in range(3, stride):
                line[i] = (line[i] + line[i - 3]) & 0xFF
        elif kind == 2:
            line = bytearray((a + b) & 0xFF for a, b in zip(line, previous))
        elif kind == 3:
            for i in range(stride):
                left = line[i - 3] if i >= 3 else 0
                line[i] = (line[i] + ((left + previous[i]) >> 1)) & 0xFF
        elif kind == 4:
            for i in range(stride):
                a = line[i - 3] if i >= 3 else 0
                b = previous[i]
                c = previous[i - 3] if i >= 3 else 0
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 0xFF
        else:
            assert kind == 0, f"unknown PNG filter {kind} in row {r}"
        rows.append(bytes(line))
        previous = line
    return width, height, rows


def count_pixels(rows: List[bytes], near: Tuple[int, int, int], tolerance: int = 40) -> int:
    count = 0
    for row in rows:
        for i in range(0, len(row), 3):
            if all(abs(row[i + k] - near[k]) <= tolerance for k in range(3)):
                count += 1
    return count


# -- fixtures ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    work = tmp_path_factory.mktemp("teaching")
    config = write_mock_cell_config(work / "mock-cell.toml", REAL_TIME_FACTOR,
                                    KINEMATIC_ERRORS_OFF_TOML)
    # A lease timeout of 1 s: the simulation takes a core; these tests check teaching, not the
    # deadman.
    with running_server(work, ["--mock-cell-config", str(config),
                               "--lease-timeout-ms", "1000"]) as process:
        yield process


@pytest.fixture
def cell(server: ServerProcess) -> Iterator[CellClient]:
    with CellClient(server.address, timeout_s=10.0) as client:
        yield client


@pytest.fixture(scope="module")
def part(server: ServerProcess) -> Part:
    with CellClient(server.address) as cell:
        return Part(cell)


@pytest.fixture(scope="module")
def sample(server: ServerProcess, part: Part) -> "sensor_service_pb2.Profile":
    """The profile the fillet model is learned from, 30 mm along the edge."""
    with CellClient(server.address) as cell:
        return look_at(cell, part, SAMPLE_INDEX)


@pytest.fixture(scope="module")
def fillet(server: ServerProcess,
           sample: "sensor_service_pb2.Profile") -> "teaching_service_pb2.EdgeModel":
    with CellClient(server.address) as cell:
        return cell.create_edge_model("fillet", *REGION_MM, edge_model_id="fillet",
                                      display_name="default part's fillet")


@pytest.fixture(scope="module")
def laser_calibration(server: ServerProcess) -> str:
    with CellClient(server.address, timeout_s=10.0) as cell, cell.lease("test-teaching"):
        started = time.monotonic()
        result = cell.calibrate_laser(calibration_id="laser", field_positions=3, orientations=3)
    print(f"[figure] laser calibration: {time.monotonic() - started:.1f} s wall time")
    return result.calibration.name


class Taught:
    """The Python client's short coarse teach, with what its progress callback saw."""

    def __init__(self, result: "teaching_service_pb2.TeachCoarsePathResult",
                 states: List["operation_pb2.Operation"], took_s: float) -> None:
        self.result = result
        self.states = states
        self.took_s = took_s

    @property
    def name(self) -> str:
        return self.result.path.name


@pytest.fixture(scope="module")
def coarse(server: ServerProcess, part: Part, fillet: "teaching_service_pb2.EdgeModel",
           laser_calibration: str) -> Taught:
    states: List[operation_pb2.Operation] = []
    with CellClient(server.address, timeout_s=10.0) as cell:
        look_at(cell, part, TEACH_START_INDEX)
        with cell.lease("test-teaching"):
            started = time.monotonic()
            result = cell.teach_coarse_path(fillet.name, path_id="coarse-short",
                                            display_name="short coarse path",
                                            max_length_mm=MAX_LENGTH_MM, progress=states.append)
            took = time.monotonic() - started
    print(f"[figure] coarse teach of {result.length_mm:.1f} mm: {len(result.points)} points, "
          f"{took:.1f} s wall time, cell time {result.cell_time.ToTimedelta()}")
    return Taught(result, states, took)


# -- edge models -------------------------------------------------------------------------------


def test_create_edge_model_learns_the_default_parts_fillet(
        fillet: "teaching_service_pb2.EdgeModel", sample: "sensor_service_pb2.Profile") -> None:
    print(f"[figure] learned fillet: radius {fillet.fillet_radius_mm:.3f} mm (true 4), angle "
          f"{fillet.feature_angle_deg:.2f} deg (true 90), noise {fillet.sample_noise_mm:.4f} mm")
    assert fillet.name == "edgeModels/fillet"
    assert fillet.display_name == "default part's fillet"
    assert fillet.type == teaching_service_pb2.EDGE_TYPE_FILLET and fillet.convex
    assert fillet.fillet_radius_mm == pytest.approx(4.0, abs=0.3)
    assert fillet.feature_angle_deg == pytest.approx(90.0, abs=2.0)
    # From the scanner's latest profile, the one look_at took.
    assert fillet.sample_profile.sequence == sample.sequence
    assert REGION_MM[0] < fillet.sample_y_mm < REGION_MM[1]
    assert fillet.create_time.seconds > 0 and fillet.produced_by


def test_get_and_list_edge_models(fillet: "teaching_service_pb2.EdgeModel",
                                  cell: CellClient) -> None:
    got = cell.get_edge_model("fillet")  # the bare id names it too
    assert got == cell.get_edge_model(fillet.name) == fillet
    assert len(got.sample_profile.y_mm) > 500
    listed = cell.list_edge_models()
    assert [m.name for m in listed] == [fillet.name]
    assert not listed[0].HasField("sample_profile")
    assert listed[0].fillet_radius_mm == fillet.fillet_radius_mm
    assert [m.name for m in cell.list_edge_models(page_size=1)] == [fillet.name]


def test_a_second_model_is_listed_and_deleted(fillet: "teaching_service_pb2.EdgeModel",
                                              cell: CellClient) -> None:
    copy = cell.create_edge_model("EDGE_TYPE_FILLET", *REGION_MM, edge_model_id="fillet-copy",
                                  profile=fillet.sample_profile)
    assert copy.fillet_radius_mm == pytest.approx(fillet.fillet_radius_mm, abs=1e-9)
    assert [m.name for m in cell.list_edge_models()] == [fillet.name, copy.name]
    cell.delete_edge_model("fillet-copy")
    assert [m.name for m in cell.list_edge_models()] == [fillet.name]
    with pytest.raises(CellError) as caught:
        cell.get_edge_model(copy.name)
    assert caught.value.code == NOT_FOUND, caught.value


def test_locate_edge_finds_the_fillet_further_along_the_edge(
        fillet: "teaching_service_pb2.EdgeModel", part: Part, cell: CellClient) -> None:
    profile = look_at(cell, part, LOCATE_INDEX)
    found = cell.locate_edge("fillet")
    print(f"[figure] located at ({found.point_y_mm:.3f}, {found.point_z_mm:.3f}) mm, "
          f"{found.orientation_deg:.2f} deg, score {found.score:.3f}, "
          f"{len(found.candidates)} candidate(s)")
    assert found.status == FOUND, found.message
    assert found.profile_sequence == profile.sequence
    # Planned with the drawing's mounting, which is 3 mm and 1 degree off the true one.
    assert abs(found.point_y_mm) < 5.0 and abs(found.point_z_mm - STANDOFF_MM) < 5.0, found
    assert abs(found.orientation_deg) < 5.0
    assert 0.5 < found.score <= 1.0
    best = found.candidates[0]
    assert (best.y_mm, best.z_mm, best.in_range) == (found.point_y_mm, found.point_z_mm, True)

    # In a profile given, in a window: the sample profile again, the window beside the feature.
    again = cell.locate_edge(fillet.name, profile=fillet.sample_profile)
    assert again.status == FOUND and again.profile_sequence == fillet.sample_profile.sequence
    assert again.point_y_mm == pytest.approx(fillet.sample_y_mm, abs=0.05)
    y = again.point_y_mm
    beside = cell.locate_edge(fillet.name, profile=fillet.sample_profile,
                              search_y_mm=(y + 8.0, y + 20.0))
    assert beside.status == teaching_service_pb2.EDGE_LOCATE_STATUS_OUT_OF_RANGE, beside
    assert beside.candidates and not any(c.in_range for c in beside.candidates)
    with pytest.raises(ValueError):
        cell.locate_edge(fillet.name, search_y_mm=(5.0, 5.0))

    # The flat top face alone has no fillet: a result, not an error.
    flat = sensor_service_pb2.Profile()
    flat.CopyFrom(fillet.sample_profile)
    for k in range(len(flat.y_mm)):
        flat.z_mm[k] = 100.0 + 0.01 * flat.y_mm[k]
        flat.valid[k] = True
    nothing = cell.locate_edge(fillet.name, profile=flat)
    assert nothing.status == teaching_service_pb2.EDGE_LOCATE_STATUS_NOT_FOUND
    assert nothing.message and not nothing.candidates


def test_bad_requests_are_refused_with_their_reasons(
        fillet: "teaching_service_pb2.EdgeModel", cell: CellClient) -> None:
    def refused(call, *args, **kwargs) -> CellError:  # type: ignore[no-untyped-def]
        with pytest.raises(CellError) as caught:
            call(*args, **kwargs)
        return caught.value

    for call in (cell.locate_edge, cell.get_edge_model, cell.delete_edge_model):
        error = refused(call, "no-such-model")
        assert (error.code, error.reason) == (NOT_FOUND, "NOT_FOUND"), (call, error)
        assert error.message == "edgeModels/no-such-model not found", error
    error = refused(cell.locate_edge, "Bad Name")
    assert (error.code, error.reason, error.field) == (
        INVALID_ARGUMENT, "INVALID_RESOURCE_NAME", "edge_model"), error

    profile = fillet.sample_profile
    error = refused(cell.create_edge_model, 77, *REGION_MM, profile=profile)
    assert (error.code, error.reason, error.field) == (
        INVALID_ARGUMENT, "INVALID_ENUM_VALUE", "type"), error
    assert "77" in error.message
    error = refused(cell.create_edge_model, 0, *REGION_MM, profile=profile)
    assert (error.code, error.reason, error.field) == (
        INVALID_ARGUMENT, "REQUIRED_FIELD_MISSING", "type"), error
    for empty in ((5.0, 5.0), (5.0, -5.0)):
        error = refused(cell.create_edge_model, "fillet", *empty, profile=profile)
        assert (error.code, error.reason, error.field) == (
            INVALID_ARGUMENT, "INVALID_REGION", "region_y_max_mm"), error
    error = refused(cell.create_edge_model, "fillet", *REGION_MM, edge_model_id="fillet",
                    profile=profile)
    assert error.code == grpc.StatusCode.ALREADY_EXISTS, error
    # A region of a flat face: no fillet to learn.
    flat = sensor_service_pb2.Profile(
        y_mm=[-10.0 + 0.2 * k for k in range(100)], z_mm=[100.0] * 100, valid=[True] * 100)
    error = refused(cell.create_edge_model, "corner", -5.0, 5.0, profile=flat)
    assert (error.code, error.reason) == (FAILED_PRECONDITION, "FEATURE_NOT_LEARNED"), error
    assert [m.name for m in cell.list_edge_models()] == [fillet.name]  # nothing stored

    # Teaching: the arguments are checked first (the lease and the calibration after them:
    # test_teach_coarse_path_stores_a_short_path).
    with cell.lease("test-teaching-bad"):
        error = refused(cell.teach_coarse_path, fillet.name, spacing_mm=0.5)
        assert (error.code, error.field) == (INVALID_ARGUMENT, "spacing_mm"), error
        assert "0.5" in error.message
        error = refused(cell.teach_coarse_path, fillet.name, direction=9)
        assert (error.code, error.reason, error.field) == (
            INVALID_ARGUMENT, "INVALID_ENUM_VALUE", "direction"), error
        error = refused(cell.teach_fine_path, "no-such-path")
        assert (error.code, error.reason) == (NOT_FOUND, "NOT_FOUND"), error
    error = refused(cell.get_path, "no-such-path")
    assert (error.code, error.message) == (NOT_FOUND, "paths/no-such-path not found"), error
    error = refused(cell.list_paths, 9)
    assert (error.code, error.reason, error.field) == (
        INVALID_ARGUMENT, "INVALID_ENUM_VALUE", "kind"), error


# -- paths -------------------------------------------------------------------------------------


def test_teach_coarse_path_stores_a_short_path(
        coarse: Taught, part: Part, laser_calibration: str, cell: CellClient) -> None:
    r = coarse.result
    assert r.path.name == "paths/coarse-short" and r.path.display_name == "short coarse path"
    assert r.path.kind == teaching_service_pb2.PATH_KIND_COARSE
    assert r.path.edge_model == "edgeModels/fillet"
    assert list(r.path.calibrations) == [laser_calibration]
    assert r.stop_reason == "length limit", (r.stop_reason, r.stop_detail)
    assert len(r.points) >= 4 and r.path.pose_count == len(r.points)
    # The limit is checked on the points taught: the last step may overshoot it a little.
    assert MAX_LENGTH_MM - 10.0 <= r.length_mm <= MAX_LENGTH_MM + 1.0, r.length_mm
    worst = max(distance_to_polyline(xyz(p.position_mm), part.points) for p in r.points)
    print(f"[figure] coarse points at most {worst:.4f} mm from the true curve")
    assert worst < 0.2
    # The progress callback saw the operation to its end.
    assert coarse.states[-1].done and coarse.states[-1].name == r.path.produced_by
    percents = [s.metadata.progress_percent for s in coarse.states]
    assert percents == sorted(percents)

    got = cell.get_path("coarse-short")
    assert len(got.feature_poses) == len(r.points)
    for pose, point in zip(got.feature_poses, r.points):
        assert xyz(pose.position) == pytest.approx(xyz(point.position_mm), abs=1e-6)
    assert [p.name for p in cell.list_paths()] == [r.path.name]
    assert [p.name for p in cell.list_paths(kind="COARSE")] == [r.path.name]
    assert cell.list_paths(kind="fine") == []
    assert not cell.list_paths()[0].feature_poses
    # The model a path was taught with stays.
    with pytest.raises(CellError) as caught:
        cell.delete_edge_model("fillet")
    assert caught.value.code == FAILED_PRECONDITION, caught.value
    # With a laser calibration now, a teach without the lease is refused for that.
    with pytest.raises(CellError) as caught:
        cell.teach_coarse_path("fillet")
    assert (caught.value.code, caught.value.reason) == (FAILED_PRECONDITION, "LEASE_REQUIRED")


def test_export_path_in_all_three_formats(coarse: Taught, cell: CellClient,
                                          tmp_path: Path) -> None:
    path = cell.get_path(coarse.name)
    poses = [(xyz(p.position), (p.orientation.w, p.orientation.x, p.orientation.y,
                                p.orientation.z)) for p in path.feature_poses]
    n = len(poses)

    returned = cell.export_path(coarse.name, "csv", tmp_path / "path.csv")
    assert returned == path
    with open(tmp_path / "path.csv", newline="") as f:
        table = list(csv.reader(f))
    assert tuple(table[0]) == POSE_COLUMNS == (
        "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz", "s_mm")
    assert len(table) == n + 1
    s_previous = -1.0
    for row, (position, q) in zip(table[1:], poses):
        values = [float(v) for v in row]
        assert tuple(values[:3]) == position and tuple(values[3:7]) == q  # exact: round trip
        assert values[7] > s_previous
        s_previous = values[7]
    assert float(table[1][7]) == 0.0
    assert s_previous == pytest.approx(path.length_mm, abs=1e-6)

    cell.export_path(coarse.name, "json", tmp_path / "path.json")
    document = json.loads((tmp_path / "path.json").read_text())
    assert {k: document[k] for k in ("name", "display_name", "kind", "edge_model",
                                     "calibrations", "produced_by", "pose_count")} == {
        "name": path.name, "display_name": "short coarse path", "kind": "coarse",
        "edge_model": "edgeModels/fillet", "calibrations": list(path.calibrations),
        "produced_by": path.produced_by, "pose_count": n}
    assert document["create_time"] == path.create_time.ToJsonString()
    assert document["length_mm"] == path.length_mm
    assert [(p["x_mm"], p["y_mm"], p["z_mm"]) for p in document["poses"]] == [
        pos for pos, _ in poses]
    assert [(p["qw"], p["qx"], p["qy"], p["qz"]) for p in document["poses"]] == [
        q for _, q in poses]
    assert [p["s_mm"] for p in document["poses"]] == [float(row[7]) for row in table[1:]]

    cell.export_path(coarse.name, "PLY", tmp_path / "path.ply")
    lines = (tmp_path / "path.ply").read_text().splitlines()
    end = lines.index("end_header")
    header = lines[:end]
    assert header[:2] == ["ply", "format ascii 1.0"]
    assert f"element vertex {n}" in header and f"element edge {n - 1}" in header
    assert [h for h in header if h.startswith("property")] == [
        "property double x", "property double y", "property double z",
        "property double nx", "property double ny", "property double nz",
        "property int vertex1", "property int vertex2"]
    vertices = [[float(v) for v in line.split()] for line in lines[end + 1:end + 1 + n]]
    edges = [[int(v) for v in line.split()] for line in lines[end + 1 + n:]]
    assert edges == [[i, i + 1] for i in range(n - 1)]
    for vertex, (position, _), point in zip(vertices, poses, coarse.result.points):
        assert tuple(vertex[:3]) == position
        normal = vertex[3:]
        assert math.sqrt(dot(normal, normal)) == pytest.approx(1.0, abs=1e-9)
        # The pose's z is into the surface: its minus is the normal the teach measured.
        assert dot(normal, (point.normal_x, point.normal_y, point.normal_z)) > 0.99

    # The writer alone, and what is refused.
    text = io.StringIO()
    write_path(path, "csv", text)
    assert text.getvalue() == (tmp_path / "path.csv").read_text()
    assert [r.s_mm for r in path_rows(path)] == [float(row[7]) for row in table[1:]]
    with pytest.raises(ValueError):
        cell.export_path(coarse.name, "xml", tmp_path / "path.xml")
    assert not (tmp_path / "path.xml").exists()
    with pytest.raises(CellError) as caught:
        cell.export_path("no-such-path", "csv", tmp_path / "none.csv")
    assert caught.value.code == NOT_FOUND


def test_teach_fine_path_along_the_coarse_one(coarse: Taught, cell: CellClient) -> None:
    with cell.lease("test-teaching-fine"):
        result = cell.teach_fine_path(coarse.name, path_id="fine-short", speed_mm_per_s=20.0)
    print(f"[figure] fine teach: {result.path.pose_count} poses over {result.length_mm:.1f} mm, "
          f"{result.located_count} of {result.profile_count} profiles located, "
          f"{result.rms_residual_mm:.4f} mm RMS")
    assert result.path.name == "paths/fine-short"
    assert result.path.kind == teaching_service_pb2.PATH_KIND_FINE
    assert result.coarse_path == coarse.name
    assert result.paired_count + result.unpaired_count == result.profile_count > 0
    assert 0 < result.located_count <= result.paired_count
    assert result.path.pose_count == len(cell.get_path("fine-short").feature_poses) > 0
    assert [p.name for p in cell.list_paths(kind="FINE")] == ["paths/fine-short"]


def test_a_scripted_manual_session_reproduces_the_automatic_coarse_path(
        coarse: Taught, part: Part, fillet: "teaching_service_pb2.EdgeModel",
        cell: CellClient) -> None:
    """An operator's script: from where the automatic teach started, look and record; then
    three times step the tool 10 mm along the laser's x, align the sensor (the laser plane
    squared to the edge, the feature back at the model's place) and record. Every manual point
    lies on the automatic coarse path."""
    look_at(cell, part, TEACH_START_INDEX)
    automatic = [xyz(p.position_mm) for p in coarse.result.points]
    with cell.lease("test-teaching-manual"):
        session = cell.create_teaching_session(fillet.name, session_id="script")
        assert session.name == "teachingSessions/script"
        look = cell.locate_in_session(session.name)
        assert look.status == teaching_service_pb2.EDGE_LOCATE_STATUS_FOUND, look.message
        assert look.chosen_candidate == 0
        assert cell.record_point(session.name).point_count == 1
        with pytest.raises(CellError) as twice:
            cell.record_point(session.name)
        assert twice.value.reason == "ALREADY_RECORDED"
        for _ in range(3):
            tool = cell.get_robot_state().state.base_tool_pose
            step = scale((look.laser_x_x, look.laser_x_y, look.laser_x_z), 10.0)
            target = geometry_pb2.Pose()
            target.CopyFrom(tool)
            target.position.x_mm += step[0]
            target.position.y_mm += step[1]
            target.position.z_mm += step[2]
            cell.await_operation(cell.move_to(base_tool_pose=target, linear=True,
                                              speed_mm_per_s=20.0),
                                 robot_service_pb2.MoveToResult)
            aligned = cell.align_sensor(session.name)
            look = aligned.look
            assert look.chosen_candidate >= 0, look.message
            cell.record_point(session.name)
        path = cell.finish_teaching_session(session.name, path_id="manual-script")
    manual = [xyz(p.position) for p in path.feature_poses]
    distances = [distance_to_polyline(q, automatic) for q in manual]
    print(f"[figure] scripted manual session: {len(manual)} points, at most "
          f"{max(distances):.4f} mm from the automatic coarse path "
          f"({', '.join(f'{d:.4f}' for d in distances)})")
    assert len(manual) == 4
    assert path.kind == teaching_service_pb2.PATH_KIND_COARSE
    assert path.produced_by == "teachingSessions/script"
    assert max(distances) <= 0.05
    with pytest.raises(CellError) as ended:
        cell.get_teaching_session("script")
    assert ended.value.code == grpc.StatusCode.NOT_FOUND


# -- cellctl -----------------------------------------------------------------------------------


def test_cellctl_model_create_get_list_delete(server: ServerProcess, part: Part,
                                              fillet: "teaching_service_pb2.EdgeModel",
                                              cell: CellClient) -> None:
    profile = look_at(cell, part, SAMPLE_INDEX)
    run = cellctl(server, "model", "create", "--type", "fillet", "--region", "-12", "12",
                  "--id", "fillet-cellctl", "--name", "by cellctl")
    assert run.returncode == 0, (run.stdout, run.stderr)
    out = run.stdout
    for line in ('edge model     edgeModels/fillet-cellctl  "by cellctl"\n',
                 "type           fillet, convex\n", "produced by    ", "created        "):
        assert line in out, out
    assert re.search(r"^fillet radius  [34]\.\d{4} mm$", out, re.M), out
    assert re.search(r"^angle          (89|90)\.\d\d deg$", out, re.M), out
    assert f"sample profile sequence {profile.sequence}, " in out, out
    stored = cell.get_edge_model("fillet-cellctl")
    assert stored.display_name == "by cellctl"
    assert stored.sample_profile.sequence == profile.sequence

    got = cellctl(server, "--json", "model", "get", "fillet-cellctl")
    assert got.returncode == 0, got.stderr
    assert json.loads(got.stdout)["edgeModel"]["name"] == "edgeModels/fillet-cellctl"
    listed = cellctl(server, "model", "list")
    assert listed.returncode == 0, listed.stderr
    assert re.search(r"^edgeModels/fillet  fillet  convex  \d+\.\d\d deg  r \d\.\d{3} mm  ",
                     listed.stdout, re.M), listed.stdout
    assert re.search(r"^edgeModels/fillet-cellctl  fillet  .*  by cellctl$", listed.stdout, re.M)
    deleted = cellctl(server, "model", "delete", "edgeModels/fillet-cellctl")
    assert deleted.returncode == 0, deleted.stderr
    assert "deleted        edgeModels/fillet-cellctl" in deleted.stdout
    gone = cellctl(server, "model", "get", "fillet-cellctl")
    assert gone.returncode == 1
    assert gone.stderr == "cellctl: NOT_FOUND: edgeModels/fillet-cellctl not found (reason " \
        "NOT_FOUND)\n", gone.stderr

    # Bad input: usage (2) before any call, the server's refusal (1) with its reason and field.
    for args, message in [
            (["model", "create", "--type", "blob", "--region", "-1", "1"], "not in"),
            (["model", "create", "--type", "fillet", "--region", "1"], "--region"),
            (["model", "create", "--region", "-1", "1"], "--type is required"),
            (["teach", "locate", "--model", "fillet", "--search", "5", "-5"],
             "--search needs Y_MIN < Y_MAX"),
            (["teach", "coarse", "--model", "fillet", "--direction", "y"], "not in"),
            (["path", "export", "coarse-short", "--format", "xml", "--out", "x"], "not in")]:
        usage = cellctl(server, *args)
        assert usage.returncode == 2, (args, usage.stdout, usage.stderr)
        assert message in usage.stderr, (args, usage.stderr)
    empty = cellctl(server, "model", "create", "--type", "fillet", "--region", "5", "5")
    assert empty.returncode == 1, empty.stdout
    assert empty.stderr.startswith("cellctl: INVALID_ARGUMENT: "), empty.stderr
    assert "(reason INVALID_REGION, field region_y_max_mm)" in empty.stderr, empty.stderr
    assert [m.name for m in cell.list_edge_models()] == [fillet.name]


def test_cellctl_teach_locate_prints_plots_and_draws_the_png(
        server: ServerProcess, part: Part, fillet: "teaching_service_pb2.EdgeModel",
        cell: CellClient, tmp_path: Path) -> None:
    profile = look_at(cell, part, LOCATE_INDEX)
    png = tmp_path / "locate.png"
    run = cellctl(server, "teach", "locate", "--model", "fillet", "--png", str(png))
    assert run.returncode == 0, (run.stdout, run.stderr)
    out = run.stdout
    # The same profile as the Python client's locate in it (the scanner took no other).
    mine = cell.locate_edge("fillet", profile=profile)
    assert mine.status == FOUND
    for line in ("edge model     edgeModels/fillet\n",
                 f"profile        sequence {profile.sequence}, {len(profile.y_mm)} points, "
                 f"{profile.valid_count} valid\n",
                 "status         FOUND\n",
                 f"point          y {mine.point_y_mm:.4f} mm, z {mine.point_z_mm:.4f} mm\n",
                 f"orientation    {mine.orientation_deg:.3f} deg\n",
                 f"score          {mine.score:.4f}\n",
                 f"candidates     {len(mine.candidates)}, best first\n",
                 "z [mm], down: away from the sensor\n",
                 "o other candidates\n", f"wrote {png}  (960x720 px)\n"):
        assert line in out, out
    assert re.search(r"^   1  y +-?\d+\.\d{4} mm  z +\d+\.\d{4} mm .* in range$", out, re.M), out
    plot = [line for line in out.splitlines() if re.match(r"^ *(\d+\.\d)? \|", line)]
    assert 3 <= len(plot) <= 18, out
    assert sum(line.count("@") for line in plot) == 1, out
    assert sum(line.count(".") for line in plot) > 20, out
    assert re.search(r"^ +\+-{8,}$", out, re.M), out
    assert re.search(r"y \[mm\]$", out, re.M), out

    width, height, rows = read_png(png)
    assert (width, height) == PNG_SIZE
    red = count_pixels(rows, (230, 0, 0))  # the feature point's ring and normal
    blue = count_pixels(rows, (0, 60, 200))  # the profile's points
    print(f"[figure] locate PNG: {red} red and {blue} blue pixels")
    assert red > 100 and blue > 300, (red, blue)

    # A window beside the feature: out of range, a result (exit 0), the window drawn.
    y = mine.point_y_mm
    beside = cellctl(server, "teach", "locate", "--model", "edgeModels/fillet", "--search",
                     f"{y + 8.0}", f"{y + 20.0}", "--png", str(tmp_path / "beside.png"))
    assert beside.returncode == 0, beside.stderr
    assert "status         OUT_OF_RANGE\n" in beside.stdout, beside.stdout
    assert "| search window" in beside.stdout and "out of range" in beside.stdout
    assert read_png(tmp_path / "beside.png")[:2] == PNG_SIZE
    as_json = cellctl(server, "--json", "teach", "locate", "--model", "fillet")
    assert as_json.returncode == 0, as_json.stderr
    assert json.loads(as_json.stdout)["status"] == "EDGE_LOCATE_STATUS_FOUND"

    unknown = cellctl(server, "teach", "locate", "--model", "no-such-model")
    assert unknown.returncode == 1, unknown.stdout
    assert unknown.stderr == (
        "cellctl: NOT_FOUND: edgeModels/no-such-model not found (reason NOT_FOUND)\n"), \
        unknown.stderr


def test_cellctl_teach_coarse_and_path_export(
        server: ServerProcess, part: Part, coarse: Taught, cell: CellClient,
        tmp_path: Path) -> None:
    look_at(cell, part, TEACH_START_INDEX)
    refused = cellctl(server, "teach", "coarse", "--model", "fillet", "--spacing", "0.5")
    assert refused.returncode == 1, refused.stdout
    assert "cellctl: INVALID_ARGUMENT: " in refused.stderr, refused.stderr
    assert "field spacing_mm)" in refused.stderr, refused.stderr

    started = time.monotonic()
    run = cellctl(server, "teach", "coarse", "--model", "fillet", "--max-length",
                  f"{MAX_LENGTH_MM}", "--direction", "+x", "--id", "coarse-cellctl")
    print(f"[figure] cellctl teach coarse: {time.monotonic() - started:.1f} s")
    assert run.returncode == 0, (run.stdout, run.stderr)
    out = run.stdout
    # Not a terminal: a plain progress line per stage and 10 %, first.
    assert re.match(r"^.+ \d+%\n", out), out
    assert re.search(r"^operation      operations/\S+  teach_coarse_path  \d+\.\d{3} s$", out,
                     re.M), out
    for line in ("path           paths/coarse-cellctl\n", "kind           coarse\n",
                 "edge model     edgeModels/fillet\n", "calibrations   calibrations/laser\n",
                 "stopped        length limit", "cell time      "):
        assert line in out, out
    taught = re.search(r"^taught         (\d+) points over (\d+\.\d{3}) mm$", out, re.M)
    assert taught, out
    points = int(taught.group(1))
    assert points >= 4 and float(taught.group(2)) <= MAX_LENGTH_MM + 1.0
    assert len(re.findall(r"^  +\d+  +-?\d+\.\d{4}  ", out, re.M)) == points, out

    shown = cellctl(server, "path", "get", "coarse-cellctl")
    assert shown.returncode == 0, shown.stderr
    assert f"poses          {points}\n" in shown.stdout and "first pose     [" in shown.stdout
    listed = cellctl(server, "path", "list", "--kind", "coarse")
    assert listed.returncode == 0, listed.stderr
    assert re.search(rf"^paths/coarse-cellctl  coarse  {points} poses  \d+\.\d{{3}} mm  ",
                     listed.stdout, re.M), listed.stdout
    assert re.search(r"^paths/coarse-short  coarse  ", listed.stdout, re.M), listed.stdout
    fine = cellctl(server, "path", "list", "--kind", "fine")
    assert fine.returncode == 0 and "coarse" not in fine.stdout, fine.stdout

    # The exports, byte for byte what the Python client writes.
    for fmt in ("csv", "json", "ply"):
        exported = tmp_path / f"cellctl.{fmt}"
        run = cellctl(server, "path", "export", "paths/coarse-cellctl", "--format", fmt, "--out",
                      str(exported))
        assert run.returncode == 0, run.stderr
        assert f"wrote {exported}  ({points} poses of paths/coarse-cellctl)" in run.stdout
        cell.export_path("coarse-cellctl", fmt, tmp_path / f"python.{fmt}")
        assert exported.read_text() == (tmp_path / f"python.{fmt}").read_text(), fmt
    table = list(csv.reader(io.StringIO((tmp_path / "cellctl.csv").read_text())))
    assert table[0] == list(POSE_COLUMNS) and len(table) == points + 1
    missing = cellctl(server, "path", "export", "no-such-path", "--format", "csv", "--out",
                      str(tmp_path / "none.csv"))
    assert missing.returncode == 1 and missing.stderr.startswith("cellctl: NOT_FOUND: ")

    deleted = cellctl(server, "path", "delete", "coarse-cellctl")
    assert deleted.returncode == 0, deleted.stderr
    assert "deleted        paths/coarse-cellctl" in deleted.stdout
    assert "paths/coarse-cellctl" not in {p.name for p in cell.list_paths()}


def test_cellctl_teach_fine(server: ServerProcess, coarse: Taught) -> None:
    run = cellctl(server, "teach", "fine", "--coarse", coarse.name, "--speed", "20", "--id",
                  "fine-cellctl")
    if run.returncode == 1 and "cellctl: UNIMPLEMENTED: " in run.stderr:
        pytest.skip(f"the server has no TeachFinePath yet: {run.stderr.strip()}")
    assert run.returncode == 0, (run.stdout, run.stderr)
    out = run.stdout
    assert re.search(r"^operation      operations/\S+  \S+  \d+\.\d{3} s$", out, re.M), out
    for line in ("path           paths/fine-cellctl\n", "kind           fine\n",
                 f"coarse path    {coarse.name}\n", "residual       ", "largest gap    ",
                 "max pose delay ", "cell time      "):
        assert line in out, out
    bad = cellctl(server, "teach", "fine", "--coarse", coarse.name, "--mode", "sideways")
    assert bad.returncode == 2 and "not in" in bad.stderr, bad.stderr


def test_cellctl_manual_session(server: ServerProcess, part: Part,
                                fillet: "teaching_service_pb2.EdgeModel", laser_calibration: str,
                                cell: CellClient, tmp_path: Path) -> None:
    """An operator's manual session through cellctl alone: create, locate (its PNG decoded),
    record, step the tool 10 mm along the laser's x (robot move), align, record, finish; the
    stored path has the two points. A candidate the look does not have is refused with its
    reason, bad usage before any call."""
    started = time.monotonic()
    look_at(cell, part, TEACH_START_INDEX)
    name = "teachingSessions/by-cellctl"
    created = cellctl(server, "session", "create", "--model", "fillet", "--id", "by-cellctl")
    assert created.returncode == 0, (created.stdout, created.stderr)
    for line in (f"session        {name}\n", "edge model     edgeModels/fillet\n",
                 f"calibration    {laser_calibration}\n", "points         0\n",
                 f"look           none yet (cellctl session locate {name})\n"):
        assert line in created.stdout, created.stdout

    png = tmp_path / "session.png"
    located = cellctl(server, "session", "locate", "by-cellctl", "--png", str(png))
    assert located.returncode == 0, (located.stdout, located.stderr)
    look = cell.get_teaching_session("by-cellctl").last_look
    assert look.status == FOUND and look.chosen_candidate == 0, look.message
    best = look.candidates[0]
    out = located.stdout
    for line in (f"look           profile {look.profile_sequence}, FOUND\n",
                 f"candidates     {len(look.candidates)}, best first (* chosen)\n",
                 f"   0* y {best.candidate.y_mm:9.4f} mm  z {best.candidate.z_mm:9.4f} mm  "
                 f"score {best.candidate.score:.4f}  base [{best.position_mm.x_mm:.4f}, "
                 f"{best.position_mm.y_mm:.4f}, {best.position_mm.z_mm:.4f}] mm  normal (",
                 "chosen         0\n", f"wrote {png}  (960x720 px)\n"):
        assert line in out, out
    assert "without the profile" not in out, out
    width, height, rows = read_png(png)
    assert (width, height) == PNG_SIZE
    red = count_pixels(rows, (230, 0, 0))  # the chosen point's ring and normal
    blue = count_pixels(rows, (0, 60, 200))  # the look's profile
    print(f"[figure] session locate PNG: {red} red and {blue} blue pixels")
    assert red > 100 and blue > 300, (red, blue)

    chosen = cellctl(server, "session", "choose", name, "0")
    assert chosen.returncode == 0 and "chosen         0\n" in chosen.stdout, chosen.stderr
    bad = cellctl(server, "session", "choose", "by-cellctl", "9")
    assert bad.returncode == 1, bad.stdout
    assert bad.stderr.startswith(
        f"cellctl: INVALID_ARGUMENT: candidate_index must be 0 to {len(look.candidates) - 1} "
        "(the look's candidates), got 9"), bad.stderr
    assert "(reason INVALID_ARGUMENT, field candidate_index)\n" in bad.stderr, bad.stderr

    first = cellctl(server, "session", "record", "by-cellctl")
    assert first.returncode == 0, first.stderr
    for line in (f"recorded       point 1 of {name}\n",
                 f"profile        sequence {look.profile_sequence}, score ",
                 "orientation    feature, rotated (0.000, 0.000, 0.000) deg"):
        assert line in first.stdout, first.stdout

    # The operator moves the laser 10 mm on along the edge, then squares it to the edge.
    tool = cell.get_robot_state().state.base_tool_pose
    p, q = tool.position, tool.orientation
    step = scale((look.laser_x_x, look.laser_x_y, look.laser_x_z), 10.0)
    moved = cellctl(server, "robot", "move", "--linear", "--speed-mm-per-s", "20", "--pose",
                    ",".join(repr(v) for v in (p.x_mm + step[0], p.y_mm + step[1],
                                               p.z_mm + step[2], q.w, q.x, q.y, q.z)))
    assert moved.returncode == 0, (moved.stdout, moved.stderr)
    aligned = cellctl(server, "session", "align", "by-cellctl", "--half-length", "3")
    assert aligned.returncode == 0, (aligned.stdout, aligned.stderr)
    out = aligned.stdout
    assert re.match(r"^.+ \d+%\n", out), out  # progress, a plain line per stage (not a terminal)
    assert re.search(r"^operation      operations/\S+  align_sensor  \d+\.\d{3} s$", out, re.M), out
    assert re.search(r"^tangent        \(-?\d\.\d{4}, -?\d\.\d{4}, -?\d\.\d{4}\) \(base\)$", out,
                     re.M), out
    assert re.search(r"^pass           [345] looks found the feature, line RMS \d\.\d{4} mm$",
                     out, re.M), out
    after = cell.get_teaching_session("by-cellctl").last_look
    assert after.profile_sequence > look.profile_sequence and after.chosen_candidate >= 0
    assert f"look           profile {after.profile_sequence}, " in out, out
    assert f"chosen         {after.chosen_candidate}\n" in out, out

    second = cellctl(server, "session", "record", "by-cellctl", "--orientation", "tool",
                     "--rotation", "0", "0", "-5")
    assert second.returncode == 0, second.stderr
    assert f"recorded       point 2 of {name}\n" in second.stdout, second.stdout
    assert "orientation    tool, rotated (0.000, 0.000, -5.000) deg" in second.stdout
    got = cellctl(server, "session", "get", "by-cellctl")
    assert got.returncode == 0, got.stderr
    assert "points         2\n" in got.stdout, got.stdout
    assert len(re.findall(r"^  +[01]  +-?\d+\.\d{4}  ", got.stdout, re.M)) == 2, got.stdout

    finished = cellctl(server, "session", "finish", "by-cellctl", "--path-id", "manual-cellctl",
                       "--name", "by cellctl")
    assert finished.returncode == 0, (finished.stdout, finished.stderr)
    for line in ('path           paths/manual-cellctl  "by cellctl"\n', "kind           coarse\n",
                 "edge model     edgeModels/fillet\n", f"produced by    {name}\n",
                 "poses          2\n", "first pose     [", "last pose      [",
                 f"finished       {name} (ended)\n"):
        assert line in finished.stdout, finished.stdout
    path = cell.get_path("manual-cellctl")
    assert path.kind == teaching_service_pb2.PATH_KIND_COARSE and len(path.feature_poses) == 2
    gap = math.dist(xyz(path.feature_poses[0].position), xyz(path.feature_poses[1].position))
    assert 8.0 < gap < 12.0, gap
    assert distance_to_polyline(xyz(path.feature_poses[1].position), part.points) < 0.2
    gone = cellctl(server, "session", "get", "by-cellctl")
    assert gone.returncode == 1 and "(reason SESSION_NOT_FOUND, field name)" in gone.stderr, \
        gone.stderr

    # Abandoned: nothing stored. Bad usage exits 2 before any call; --direction reaches the
    # server (which names the missing path).
    cellctl(server, "session", "create", "--model", "fillet", "--id", "abandoned")
    deleted = cellctl(server, "session", "delete", "abandoned")
    assert deleted.returncode == 0, deleted.stderr
    assert "deleted        teachingSessions/abandoned (nothing stored)\n" in deleted.stdout
    with pytest.raises(CellError) as caught:
        cell.get_teaching_session("abandoned")
    assert caught.value.code == NOT_FOUND
    for args, message in [
            (["session", "record", "x", "--orientation", "sideways"], "not in"),
            (["session", "record", "x", "--rotation", "1", "2"], "--rotation"),
            (["session", "choose", "x", "first"], "index"),
            (["session", "choose", "x"], "index is required"),
            (["session", "create"], "--model is required"),
            (["teach", "fine", "--coarse", "c1", "--direction", "y"], "not in")]:
        usage = cellctl(server, *args)
        assert usage.returncode == 2, (args, usage.stdout, usage.stderr)
        assert message in usage.stderr, (args, usage.stderr)
    minus = cellctl(server, "teach", "fine", "--coarse", "no-such-path", "--direction", "-x")
    assert minus.returncode == 1 and minus.stderr.startswith("cellctl: NOT_FOUND: "), minus.stderr
    took = time.monotonic() - started
    print(f"[figure] cellctl manual session: {took:.1f} s wall time")
    assert took < 30.0
