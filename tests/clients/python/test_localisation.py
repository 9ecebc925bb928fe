"""The localisation clients against a real cell-server on the mock cell: the Python client's
``create_reference_part``, ``get_reference_part`` / ``list_reference_parts`` /
``delete_reference_part``, ``localise_part``, ``get_localisation`` / ``list_localisations``,
``transfer_path`` and ``capture_table_background``, and ``cellctl part`` end to end (text,
``--json``, exit status, the ErrorInfo reason, the transferred path's csv byte for byte against
the Python client's).

The cheapest real path: the laser calibrated (3 field positions, 3 orientations), a reference
part "block" taught with its frame given (the part's true pose, SimService) and three key areas
given across the default part's fillet (on its two legs and at the bend, each looking along the
fillet's bisector from 105 mm as the laser looks when teaching), then the part localised from a
coarse pose equal to that frame: the part has not moved, so the pose found must be it. cellctl's
reference part needs a path (cellctl gives no key areas): a 40 mm coarse path taught from 6 mm
along the edge, whose default key areas ("start" across the part's end face, "middle", "end")
are swept. The mock cell runs 20 times faster than real time with its arm's kinematic errors
off (``KINEMATIC_ERRORS_OFF_TOML``): the tests check the clients, not the localisation's
accuracy against the arm's errors (tests/server/api/test_server_localisation.cpp).

The mock cell, the geometry and cellctl come from mockcell.py (shared with test_execution.py).

Environment (set by CTest): ``CELL_SERVER`` and ``CELLCTL`` are the binaries under test;
``PYTHONPATH`` holds ``<build>/python`` and ``clients/python``.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import time
from pathlib import Path
from typing import Iterator, List, Sequence

import grpc
import pytest

import mockcell
from cellclient import (
    CellClient, CellError, localisation_name, make_key_area, make_pose, reference_part_name)
from cellclient.testing import ServerProcess
from cell.v1 import geometry_pb2, localisation_service_pb2, operation_pb2, teaching_service_pb2
from mockcell import (
    STANDOFF_MM, Vec, angle_deg, cellctl, mock_cell_server, pose_numbers, pose_of, refused,
    transform, xyz)

#: Where the explicit key areas lie along the feature curve (fractions of its points): on the
#: first leg, at the bend, on the second leg; their ids.
KEY_AREA_AT = (("leg-a", 0.15), ("bend", 0.5), ("leg-b", 0.85))
#: Feature curve indices (0.1 mm apart): where the fillet model is learned, where the coarse
#: teach starts (6 mm along the edge, as the server's tests).
SAMPLE_INDEX = 300
TEACH_START_INDEX = 60
REGION_MM = (-12.0, 12.0)
#: The coarse path cellctl's reference part is taught on [mm].
MAX_LENGTH_MM = 40.0
#: The part has not moved: the pose found is the reference's within this [mm] (at the key
#: areas' centres, up to 150 mm from the part's origin).
POSE_TOLERANCE_MM = 0.1
#: The server's kMinAreaPoints: a key area's sweep keeps at least this many points of the part.
MIN_AREA_POINTS = 2000
INVALID_ARGUMENT = grpc.StatusCode.INVALID_ARGUMENT
FAILED_PRECONDITION = grpc.StatusCode.FAILED_PRECONDITION
NOT_FOUND = grpc.StatusCode.NOT_FOUND
GIVEN = localisation_service_pb2.COARSE_SOURCE_GIVEN


# -- the cell ----------------------------------------------------------------------------------


class Part(mockcell.Part):
    """The placed part (mockcell.Part) and the explicit key areas across its fillet."""

    def key_areas(self) -> List["localisation_service_pb2.KeyArea"]:
        """The explicit key areas (KEY_AREA_AT): the laser as it looks when teaching, swept
        16 mm along the edge."""
        areas = []
        for key_area_id, fraction in KEY_AREA_AT:
            r, t = self.laser_frame_part(int(fraction * (len(self.points_part) - 1)))
            areas.append(make_key_area(key_area_id, pose_of(r, t), length_mm=16.0,
                                       standoff_mm=STANDOFF_MM))
        return areas


def area_centres(areas: Sequence["localisation_service_pb2.KeyArea"]) -> List[Vec]:
    """Where each key area looks, in the part frame: its stand-off along its view."""
    return [transform(a.laser_pose, (0.0, 0.0, a.standoff_mm)) for a in areas]


def worst_move_mm(a: "geometry_pb2.Pose", b: "geometry_pb2.Pose",
                  points_part: Sequence[Vec]) -> float:
    """The largest distance between the points moved by ``a`` and by ``b``."""
    return max(math.dist(transform(a, p), transform(b, p)) for p in points_part)


def look_at(cell: CellClient, part: Part, i: int) -> None:
    """Moves the laser onto the feature at point ``i`` and lets the arm settle; then takes one
    profile (the scanner's latest)."""
    mockcell.look_at(cell, part, i, "test-localisation-look")


def assert_same_reference_part(a: "localisation_service_pb2.ReferencePart",
                               b: "localisation_service_pb2.ReferencePart") -> None:
    """Equal but for the last bits of the key areas' poses: the operation's result has them as
    sent, a stored part as read back from its stored form (each quaternion normalised again)."""
    a_rest, b_rest = type(a)(), type(b)()
    a_rest.CopyFrom(a)
    b_rest.CopyFrom(b)
    del a_rest.key_areas[:]
    del b_rest.key_areas[:]
    assert a_rest == b_rest
    assert [k.key_area_id for k in a.key_areas] == [k.key_area_id for k in b.key_areas]
    for ka, kb in zip(a.key_areas, b.key_areas):
        assert (ka.length_mm, ka.spacing_mm, ka.depth_window_mm, ka.standoff_mm) == (
            kb.length_mm, kb.spacing_mm, kb.depth_window_mm, kb.standoff_mm)
        pa, pb = ka.laser_pose, kb.laser_pose
        assert math.dist(xyz(pa.position), xyz(pb.position)) < 1e-9, (ka, kb)
        assert angle_deg(pa.orientation, pb.orientation) < 1e-6, (ka, kb)


# -- fixtures ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    with mock_cell_server(tmp_path_factory.mktemp("localisation")) as process:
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
def fillet(server: ServerProcess, part: Part) -> "teaching_service_pb2.EdgeModel":
    """The fillet's edge model, learned 30 mm along the edge (before the laser calibration, as
    in test_teaching: the look is planned with the drawing's mounting)."""
    with CellClient(server.address) as cell:
        look_at(cell, part, SAMPLE_INDEX)
        return cell.create_edge_model("fillet", *REGION_MM, edge_model_id="fillet")


@pytest.fixture(scope="module")
def laser_calibration(server: ServerProcess,
                      fillet: "teaching_service_pb2.EdgeModel") -> str:
    with CellClient(server.address, timeout_s=10.0) as cell, cell.lease("test-localisation"):
        started = time.monotonic()
        result = cell.calibrate_laser(calibration_id="laser", field_positions=3, orientations=3)
    print(f"[figure] laser calibration: {time.monotonic() - started:.1f} s wall time")
    return result.calibration.name


class Taught:
    """The Python client's reference part "block", with what its progress callback saw."""

    def __init__(self, result: "localisation_service_pb2.CreateReferencePartResult",
                 areas: List["localisation_service_pb2.KeyArea"],
                 states: List["operation_pb2.Operation"]) -> None:
        self.result = result
        self.areas = areas
        self.states = states

    @property
    def part(self) -> "localisation_service_pb2.ReferencePart":
        return self.result.reference_part


@pytest.fixture(scope="module")
def block(server: ServerProcess, part: Part, laser_calibration: str) -> Taught:
    areas = part.key_areas()
    states: List[operation_pb2.Operation] = []
    with CellClient(server.address, timeout_s=10.0) as cell, cell.lease("test-localisation"):
        started = time.monotonic()
        result = cell.create_reference_part(
            reference_part_id="block", display_name="the default part", part_pose=part.pose,
            key_areas=areas, progress=states.append)
        took = time.monotonic() - started
    print(f"[figure] reference part: {len(result.scans)} key areas, "
          + ", ".join(f"{s.key_area_id} {s.point_count} points" for s in result.scans)
          + f", condition {result.condition:.3g}, {took:.1f} s wall time, cell time "
          f"{result.cell_time.ToTimedelta()}")
    return Taught(result, areas, states)


@pytest.fixture(scope="module")
def here(server: ServerProcess, block: Taught) -> "localisation_service_pb2.LocalisePartResult":
    """The part localised against "block" from the block's own frame: it has not moved."""
    with CellClient(server.address, timeout_s=10.0) as cell, cell.lease("test-localisation"):
        started = time.monotonic()
        result = cell.localise_part("block", localisation_id="here",
                                    coarse_part_pose=block.part.part_pose)
        took = time.monotonic() - started
    found = result.localisation
    moved = worst_move_mm(found.part_pose, block.part.part_pose, area_centres(block.areas))
    print(f"[figure] localised: {moved:.4f} mm from the reference at the key areas, rms "
          f"{found.rms_mm:.4f} mm, inliers "
          f"{found.inlier_fraction:.3f}, {len(result.rounds)} round(s), {took:.1f} s wall time")
    return result


@pytest.fixture(scope="module")
def coarse(server: ServerProcess, part: Part, fillet: "teaching_service_pb2.EdgeModel",
           laser_calibration: str) -> "teaching_service_pb2.TeachCoarsePathResult":
    """A 40 mm coarse path from 6 mm along the edge, for cellctl's reference part."""
    with CellClient(server.address, timeout_s=10.0) as cell:
        look_at(cell, part, TEACH_START_INDEX)
        with cell.lease("test-localisation"):
            return cell.teach_coarse_path(fillet.name, path_id="edge",
                                          max_length_mm=MAX_LENGTH_MM)


@pytest.fixture(scope="module")
def cellctl_reference(server: ServerProcess,
                      coarse: "teaching_service_pb2.TeachCoarsePathResult"
                      ) -> "subprocess.CompletedProcess[str]":
    """`cellctl part teach-reference` on the coarse path, its default key areas."""
    started = time.monotonic()
    run = cellctl(server, "part", "teach-reference", "--id", "edge-part", "--name", "edge part",
                  "--path", "edge")
    print(f"[figure] cellctl part teach-reference: {time.monotonic() - started:.1f} s")
    return run


@pytest.fixture(scope="module")
def cellctl_localised(server: ServerProcess,
                      cellctl_reference: "subprocess.CompletedProcess[str]"
                      ) -> "subprocess.CompletedProcess[str]":
    """`cellctl --json part localise edge-part` from its own frame (the part has not moved)."""
    assert cellctl_reference.returncode == 0, (cellctl_reference.stdout, cellctl_reference.stderr)
    with CellClient(server.address) as cell:
        reference = cell.get_reference_part("edge-part")
    started = time.monotonic()
    run = cellctl(server, "--json", "part", "localise", "referenceParts/edge-part", "--id",
                  "edge-here", "--coarse-pose", pose_numbers(reference.part_pose))
    print(f"[figure] cellctl part localise: {time.monotonic() - started:.1f} s")
    return run


# -- reference parts ---------------------------------------------------------------------------


def test_create_reference_part_with_given_frame_and_key_areas(
        block: Taught, part: Part, laser_calibration: str) -> None:
    r = block.result
    p = r.reference_part
    assert p.name == "referenceParts/block" and p.display_name == "the default part"
    assert worst_move_mm(p.part_pose, part.pose, [(0.0, 0.0, 0.0), (150.0, 150.0, 50.0)]) < 1e-6
    assert [a.key_area_id for a in p.key_areas] == [k for k, _ in KEY_AREA_AT]
    for stored, given in zip(p.key_areas, block.areas):
        assert stored.length_mm == 16.0 and stored.standoff_mm == STANDOFF_MM
        # The server's defaults for what was left 0.
        assert stored.spacing_mm == pytest.approx(0.2) and stored.depth_window_mm == 20.0
        assert worst_move_mm(stored.laser_pose, given.laser_pose, [(0.0, 0.0, 105.0)]) < 1e-6
    assert [s.key_area_id for s in r.scans] == [k for k, _ in KEY_AREA_AT]
    for s in r.scans:
        # 16 mm at a profile every 0.2 mm, and the sweep's ramps.
        assert 75 <= s.profile_count <= 200 and s.unpaired_count == 0, s
        assert s.point_count >= MIN_AREA_POINTS, s
    assert list(r.linked_paths) == [] and 0.0 < r.condition < 1.0
    assert r.cell_time.ToTimedelta().total_seconds() > 0.0
    assert list(p.calibrations) == [laser_calibration]
    assert p.produced_by.startswith("operations/") and p.create_time.seconds > 0
    assert p.reference_scans_size_bytes > 0 and p.reference_scans == b""
    assert not p.has_silhouette  # no overhead calibration, no table background
    # The progress callback saw every key area being swept, and the end.
    stages = [s.metadata.stage for s in block.states]
    for key_area_id, _ in KEY_AREA_AT:
        assert any(f'"{key_area_id}"' in stage for stage in stages), stages
    assert block.states[-1].done


def test_get_and_list_reference_parts(block: Taught, cell: CellClient) -> None:
    got = cell.get_reference_part("block")  # the bare id names it too
    assert got == cell.get_reference_part(block.part.name)
    assert_same_reference_part(got, block.part)
    with_scans = cell.get_reference_part("block", include_scans=True)
    assert len(with_scans.reference_scans) == block.part.reference_scans_size_bytes
    assert with_scans.reference_scans[:4] == b"CSCN"
    assert block.part.name in [p.name for p in cell.list_reference_parts()]
    for listed in cell.list_reference_parts(page_size=1):
        assert listed.reference_scans == b"" and len(listed.key_areas) >= 2


def test_bad_reference_part_requests_are_refused(block: Taught, part: Part,
                                                 cell: CellClient) -> None:
    for call in (cell.get_reference_part, cell.delete_reference_part):
        error = refused(call, "no-such-part")
        assert (error.code, error.reason) == (NOT_FOUND, "NOT_FOUND"), (call, error)
        assert "referenceParts/no-such-part" in error.message, error
    for malformed in ("Bad Name", "paths/block", "referenceParts/"):
        error = refused(cell.get_reference_part, malformed)
        assert (error.code, error.reason, error.field) == (
            INVALID_ARGUMENT, "INVALID_RESOURCE_NAME", "name"), (malformed, error)
    error = refused(cell.list_localisations, "paths/block")
    assert (error.code, error.field) == (INVALID_ARGUMENT, "reference_part"), error

    areas = part.key_areas()
    with cell.lease("test-localisation-bad"):
        # Neither paths nor both the frame and the key areas.
        error = refused(cell.create_reference_part, key_areas=areas)
        assert (error.code, error.reason, error.field) == (
            INVALID_ARGUMENT, "REQUIRED_FIELD_MISSING", "paths"), error
        error = refused(cell.create_reference_part, part_pose=part.pose, key_areas=areas[:1])
        assert (error.code, error.field) == (INVALID_ARGUMENT, "key_areas"), error
        bad = make_key_area("Leg", areas[0].laser_pose)
        error = refused(cell.create_reference_part, part_pose=part.pose,
                        key_areas=[bad, areas[1]])
        assert (error.code, error.reason, error.field) == (
            INVALID_ARGUMENT, "INVALID_KEY_AREA", "key_areas[0]"), error
        error = refused(cell.create_reference_part, part_pose=part.pose, key_areas=areas,
                        sweep_speed_mm_per_s=500.0)
        assert (error.code, error.field) == (INVALID_ARGUMENT, "sweep_speed_mm_per_s"), error
        error = refused(cell.create_reference_part, reference_part_id="block",
                        part_pose=part.pose, key_areas=areas)
        assert error.code == grpc.StatusCode.ALREADY_EXISTS, error
    # The lease is checked when the request is otherwise good.
    error = refused(cell.create_reference_part, part_pose=part.pose, key_areas=areas)
    assert (error.code, error.reason) == (FAILED_PRECONDITION, "LEASE_REQUIRED"), error
    assert [p.name for p in cell.list_reference_parts()].count(block.part.name) == 1


# -- localisation ------------------------------------------------------------------------------


def test_localise_part_finds_the_part_where_it_was_taught(
        here: "localisation_service_pb2.LocalisePartResult", block: Taught,
        laser_calibration: str) -> None:
    found = here.localisation
    assert found.name == "localisations/here" and found.reference_part == "referenceParts/block"
    reference = block.part.part_pose
    assert worst_move_mm(found.part_pose, reference, area_centres(block.areas)) < POSE_TOLERANCE_MM
    assert math.dist(xyz(found.part_pose.position), xyz(reference.position)) < POSE_TOLERANCE_MM
    assert angle_deg(found.part_pose.orientation, reference.orientation) < 0.05
    assert found.coarse_source == GIVEN and found.coarse_score == 0.0
    assert worst_move_mm(found.coarse_part_pose, reference, [(0.0, 0.0, 0.0)]) < 1e-6
    assert found.translation_correction_mm < POSE_TOLERANCE_MM
    # The default gate held.
    assert 0.0 < found.rms_mm <= 0.04 and found.inlier_fraction >= 0.5
    assert found.converged and not found.degenerate and found.condition >= 0.001
    assert found.iterations > 0
    assert list(found.calibrations) == [laser_calibration]
    assert found.produced_by.startswith("operations/") and found.create_time.seconds > 0
    # Nothing moved: one round (the next needs a key area moved by more than 0.3 mm).
    assert 1 <= len(here.rounds) <= 2
    first = here.rounds[0]
    assert worst_move_mm(first.start_part_pose, reference, [(0.0, 0.0, 0.0)]) < 1e-6
    assert [s.key_area_id for s in first.scans] == [k for k, _ in KEY_AREA_AT]
    assert first.correction_mm < POSE_TOLERANCE_MM
    assert [f.key_area_id for f in here.key_area_fits] == [k for k, _ in KEY_AREA_AT]
    for f in here.key_area_fits:
        assert f.point_count >= MIN_AREA_POINTS and f.inlier_fraction >= 0.7, f
        assert f.inlier_count == pytest.approx(f.inlier_fraction * f.point_count, abs=1.0)


def test_get_and_list_localisations(here: "localisation_service_pb2.LocalisePartResult",
                                    cell: CellClient) -> None:
    found = here.localisation
    assert cell.get_localisation("here") == cell.get_localisation(found.name) == found
    assert found.name in [l.name for l in cell.list_localisations()]
    of_block = cell.list_localisations("block")
    assert found in of_block, of_block
    assert {l.reference_part for l in of_block} == {"referenceParts/block"}
    assert cell.list_localisations(reference_part_name("block"), page_size=1) == of_block
    # A reference part with no localisation has none listed; an unknown one neither.
    assert cell.list_localisations("no-such-part") == []
    error = refused(cell.get_localisation, "no-such-localisation")
    assert (error.code, error.reason) == (NOT_FOUND, "NOT_FOUND"), error
    error = refused(cell.get_localisation, "referenceParts/block")
    assert (error.code, error.reason, error.field) == (
        INVALID_ARGUMENT, "INVALID_RESOURCE_NAME", "name"), error


def test_a_reference_part_a_localisation_refers_to_is_not_deleted(
        here: "localisation_service_pb2.LocalisePartResult", cell: CellClient) -> None:
    error = refused(cell.delete_reference_part, "block")
    assert error.code == FAILED_PRECONDITION, error
    assert "localisations" in error.message, error
    assert cell.get_reference_part("block").name == "referenceParts/block"


def test_bad_localise_requests_are_refused(block: Taught, cell: CellClient) -> None:
    pose = block.part.part_pose
    count = len(cell.list_localisations())
    # Without the lease.
    error = refused(cell.localise_part, "block", coarse_part_pose=pose)
    assert (error.code, error.reason) == (FAILED_PRECONDITION, "LEASE_REQUIRED"), error
    with cell.lease("test-localisation-bad"):
        error = refused(cell.localise_part, "no-such-part", coarse_part_pose=pose)
        assert (error.code, error.reason) == (NOT_FOUND, "NOT_FOUND"), error
        error = refused(cell.localise_part, "Bad Name", coarse_part_pose=pose)
        assert (error.code, error.reason, error.field) == (
            INVALID_ARGUMENT, "INVALID_RESOURCE_NAME", "reference_part"), error
        for kwargs, field in (({"max_rms_mm": 20.0}, "gate.max_rms_mm"),
                              ({"min_inlier_fraction": 1.5}, "gate.min_inlier_fraction"),
                              ({"max_rounds": 5}, "max_rounds"),
                              ({"sweep_speed_mm_per_s": 0.5}, "sweep_speed_mm_per_s")):
            error = refused(cell.localise_part, "block", coarse_part_pose=pose, **kwargs)
            assert (error.code, error.field) == (INVALID_ARGUMENT, field), (kwargs, error)
        tilted = make_pose(pose.position.x_mm, pose.position.y_mm, pose.position.z_mm,
                           2.0, 0.0, 0.0, 0.0)
        error = refused(cell.localise_part, "block", coarse_part_pose=tilted)
        assert (error.code, error.field) == (
            INVALID_ARGUMENT, "coarse_part_pose.orientation"), error
        error = refused(cell.localise_part, "block", localisation_id="here",
                        coarse_part_pose=pose)
        assert error.code == grpc.StatusCode.ALREADY_EXISTS, error
        # No coarse pose, and the overhead camera cannot give one (no silhouette: "block" was
        # taught without an overhead calibration).
        error = refused(cell.localise_part, "block")
        assert (error.code, error.reason, error.field) == (
            FAILED_PRECONDITION, "COARSE_POSE_UNAVAILABLE", "coarse_part_pose"), error
        assert "silhouette" in error.message, error
    assert len(cell.list_localisations()) == count  # nothing stored


def test_transfer_path_refuses_a_path_of_another_reference_part(
        here: "localisation_service_pb2.LocalisePartResult",
        coarse: "teaching_service_pb2.TeachCoarsePathResult", cell: CellClient) -> None:
    error = refused(cell.transfer_path, coarse.path.name, "here")
    assert (error.code, error.reason, error.field) == (
        FAILED_PRECONDITION, "PATH_NOT_ON_REFERENCE_PART", "path"), error
    error = refused(cell.transfer_path, "no-such-path", localisation_name("here"))
    assert (error.code, error.reason) == (NOT_FOUND, "NOT_FOUND"), error
    error = refused(cell.transfer_path, coarse.path.name, "no-such-localisation")
    assert error.code == NOT_FOUND, error


def test_capture_table_background_needs_an_overhead_calibration(cell: CellClient) -> None:
    with cell.lease("test-localisation-background"):
        try:
            cell.capture_table_background(table_background_id="bg")
        except CellError as error:
            assert (error.code, error.reason) == (
                FAILED_PRECONDITION, "NO_OVERHEAD_CALIBRATION"), error
            assert "overhead" in error.message.lower(), error
        else:
            pytest.fail("a table background was taken without an overhead calibration")


# -- cellctl part ------------------------------------------------------------------------------


def test_cellctl_part_teach_reference(
        cellctl_reference: "subprocess.CompletedProcess[str]",
        coarse: "teaching_service_pb2.TeachCoarsePathResult", laser_calibration: str,
        cell: CellClient) -> None:
    run = cellctl_reference
    assert run.returncode == 0, (run.stdout, run.stderr)
    out = run.stdout
    # Not a terminal: a plain progress line per stage and 10 %, first.
    assert re.match(r"^.+ \d+%\n", out), out
    assert re.search(r"^operation      operations/\S+  create_reference_part  \d+\.\d{3} s$",
                     out, re.M), out
    for line in ('reference part referenceParts/edge-part  "edge part"\n',
                 "part pose      T_base_part\n", f"calibrations   {laser_calibration}\n",
                 "scans of       3 key areas\n", f"linked paths   {coarse.path.name}\n",
                 "cell time      "):
        assert line in out, out
    assert re.search(r"^  position     \[-?\d+\.\d{4}, -?\d+\.\d{4}, -?\d+\.\d{4}\] mm$", out,
                     re.M), out
    assert re.search(r"^  rpy          \[.+\] deg$", out, re.M), out
    # The default key areas along the path, each with its scan.
    for key_area_id in ("start", "middle", "end"):
        assert re.search(rf"^  {key_area_id} +laser at \[", out, re.M), out
        scanned = re.search(rf"^  {key_area_id} +(\d+) profiles, 0 without pose, (\d+) points$",
                            out, re.M)
        assert scanned and int(scanned.group(2)) >= MIN_AREA_POINTS, out
    assert re.search(r"^condition      \d\.\d{3}e[-+]\d+ ", out, re.M), out
    stored = cell.get_reference_part("edge-part")
    assert stored.display_name == "edge part" and len(stored.key_areas) == 3
    assert cell.get_path(coarse.path.name).reference_part == stored.name


def test_cellctl_part_localise(cellctl_localised: "subprocess.CompletedProcess[str]",
                               server: ServerProcess, cell: CellClient) -> None:
    run = cellctl_localised
    assert run.returncode == 0, (run.stdout, run.stderr)
    # --json: no progress, the result message.
    result = json.loads(run.stdout)
    found = result["localisation"]
    assert found["name"] == "localisations/edge-here"
    assert found["referencePart"] == "referenceParts/edge-part"
    assert found["coarseSource"] == "COARSE_SOURCE_GIVEN"
    assert len(result["keyAreaFits"]) == 3 and len(result["rounds"]) >= 1
    stored = cell.get_localisation("edge-here")
    reference = cell.get_reference_part("edge-part")
    centres = area_centres(reference.key_areas)
    assert worst_move_mm(stored.part_pose, reference.part_pose, centres) < POSE_TOLERANCE_MM
    assert found["partPose"]["position"]["xMm"] == pytest.approx(
        stored.part_pose.position.x_mm, abs=1e-9)

    # show: a localisation by its name, in text.
    shown = cellctl(server, "part", "show", "localisations/edge-here")
    assert shown.returncode == 0, shown.stderr
    out = shown.stdout
    for line in ("localisation   localisations/edge-here\n",
                 "reference part referenceParts/edge-part\n",
                 "part pose      T_base_part (found)\n", "coarse source  given\n",
                 "iterations     ", "converged"):
        assert line in out, out
    position = re.search(r"^  position     \[(.+), (.+), (.+)\] mm$", out, re.M)
    assert position, out
    assert math.dist([float(v) for v in position.groups()],
                     xyz(stored.part_pose.position)) < 1e-3
    rpy = re.search(r"^  rpy          \[(.+), (.+), (.+)\] deg$", out, re.M)
    assert rpy and all(abs(float(v)) <= 180.0 for v in rpy.groups()), out
    rms = re.search(r"^rms residual   (\d+\.\d{4}) mm$", out, re.M)
    assert rms and float(rms.group(1)) == pytest.approx(stored.rms_mm, abs=1e-4), out
    assert re.search(r"^inliers        \d\.\d{4} of the samples$", out, re.M), out


def test_cellctl_part_localise_prints_the_rounds_and_fits(
        block: Taught, here: "localisation_service_pb2.LocalisePartResult",
        server: ServerProcess) -> None:
    run = cellctl(server, "part", "localise", "block", "--id", "block-again", "--coarse-pose",
                  pose_numbers(block.part.part_pose), "--max-rounds", "1")
    assert run.returncode == 0, (run.stdout, run.stderr)
    out = run.stdout
    assert re.search(r"^operation      operations/\S+  localise_part  \d+\.\d{3} s$", out,
                     re.M), out
    assert "localisation   localisations/block-again\n" in out, out
    assert "rounds         1\n" in out, out
    assert re.search(r"^  1  from \[.+\] mm: 3 key areas, \d+ profiles, \d+ points; converged, "
                     r"\d+ iterations, rms \d\.\d{4} mm, inliers \d\.\d{4}; moved the key areas "
                     r"by \d+\.\d{4} mm$", out, re.M), out
    assert "key area fits  3 (at the found pose)\n" in out, out
    for key_area_id, _ in KEY_AREA_AT:
        assert re.search(rf"^  {key_area_id} +\d+ points, +\d+ inliers \(\d\.\d{{4}}\), rms "
                         rf"\d\.\d{{4}} mm$", out, re.M), out


def test_cellctl_part_localise_gate_failure(block: Taught, server: ServerProcess,
                                            cell: CellClient) -> None:
    count = len(cell.list_localisations())
    run = cellctl(server, "part", "localise", "block", "--id", "too-strict", "--coarse-pose",
                  pose_numbers(block.part.part_pose), "--max-rms-mm", "0.000001",
                  "--max-rounds", "1")
    assert run.returncode == 1, (run.stdout, run.stderr)
    assert "cellctl: FAILED_PRECONDITION: " in run.stderr, run.stderr
    assert "(reason LOCALISATION_POOR_MATCH)" in run.stderr, run.stderr
    assert "residual RMS" in run.stderr and "nothing was stored" in run.stderr, run.stderr
    # The operation is shown as failed, as for other operations.
    assert re.search(r"^operations/\S+  localise_part  FAILED  ", run.stdout, re.M), run.stdout
    assert len(cell.list_localisations()) == count
    error = refused(cell.get_localisation, "too-strict")
    assert error.code == NOT_FOUND, error


def test_cellctl_part_show_list_delete(here: "localisation_service_pb2.LocalisePartResult",
                                       block: Taught, part: Part, server: ServerProcess,
                                       cell: CellClient) -> None:
    shown = cellctl(server, "part", "show", "block")
    assert shown.returncode == 0, shown.stderr
    out = shown.stdout
    for line in ('reference part referenceParts/block  "the default part"\n',
                 "part pose      T_base_part\n", "key areas      3 (laser poses in the part "
                 "frame)\n", "silhouette     none\n",
                 f"scans          {block.part.reference_scans_size_bytes} bytes\n"):
        assert line in out, out
    for key_area_id, _ in KEY_AREA_AT:
        assert re.search(rf"^  {key_area_id} +laser at \[.+\] mm, view \[.+\], rpy \[.+\] deg$",
                         out, re.M), out
    assert re.search(r"^ +sweep 16\.000 mm every 0\.200 mm, stand-off 105\.000 mm, depth window "
                     r"20\.000 mm$", out, re.M), out
    as_json = cellctl(server, "--json", "part", "show", "referenceParts/block")
    assert as_json.returncode == 0, as_json.stderr
    assert json.loads(as_json.stdout)["referencePart"]["name"] == "referenceParts/block"

    listed = cellctl(server, "part", "list")
    assert listed.returncode == 0, listed.stderr
    assert re.search(r"^referenceParts/block  3 key areas  \d+ bytes of scans  silhouette no  ",
                     listed.stdout, re.M), listed.stdout
    located = cellctl(server, "part", "list", "--localisations", "--reference", "block")
    assert located.returncode == 0, located.stderr
    names = re.findall(r"^(localisations/\S+)  referenceParts/block  \[", located.stdout, re.M)
    assert names and names == [l.name for l in cell.list_localisations("block")], located.stdout
    assert re.search(r"^localisations/here  referenceParts/block  \[.+\] mm  rms \d\.\d{4} mm  "
                     r"given  ", located.stdout, re.M), located.stdout
    everything = cellctl(server, "--json", "part", "list", "--localisations")
    assert everything.returncode == 0, everything.stderr
    assert {l["name"] for l in json.loads(everything.stdout)["localisations"]} == {
        l.name for l in cell.list_localisations()}

    # A localisation refers to it: refused, kept.
    kept = cellctl(server, "part", "delete", "block")
    assert kept.returncode == 1, kept.stdout
    assert kept.stderr.startswith("cellctl: FAILED_PRECONDITION: "), kept.stderr
    # A spare reference part (two of the areas) no one refers to is deleted.
    with cell.lease("test-localisation-spare"):
        cell.create_reference_part(reference_part_id="spare", part_pose=part.pose,
                                   key_areas=part.key_areas()[:2])
    deleted = cellctl(server, "part", "delete", "referenceParts/spare")
    assert deleted.returncode == 0, deleted.stderr
    assert "deleted        referenceParts/spare\n" in deleted.stdout, deleted.stdout
    assert "referenceParts/spare" not in [p.name for p in cell.list_reference_parts()]

    # Errors: unknown (1), malformed (1), bad usage (2).
    missing = cellctl(server, "part", "show", "no-such-part")
    assert missing.returncode == 1, missing.stdout
    assert missing.stderr.startswith("cellctl: NOT_FOUND: "), missing.stderr
    missing = cellctl(server, "part", "show", "localisations/no-such-localisation")
    assert missing.returncode == 1 and missing.stderr.startswith("cellctl: NOT_FOUND: ")
    malformed = cellctl(server, "part", "show", "referenceParts/Bad")
    assert malformed.returncode == 1, malformed.stdout
    assert malformed.stderr.startswith("cellctl: INVALID_ARGUMENT: "), malformed.stderr
    assert "(reason INVALID_RESOURCE_NAME, field name)" in malformed.stderr, malformed.stderr
    for usage in (("part", "teach-reference", "--pose", pose_numbers(part.pose)),
                  ("part", "localise", "block", "--coarse-pose", "1,2,3"),
                  ("part", "list", "--reference", "block"),
                  ("part", "transfer", "edge")):
        run = cellctl(server, *usage)
        assert run.returncode == 2, (usage, run.stdout, run.stderr)
    uncoarse = cellctl(server, "part", "localise", "block")
    assert uncoarse.returncode == 1, uncoarse.stdout
    assert "(reason COARSE_POSE_UNAVAILABLE, field coarse_part_pose)" in uncoarse.stderr, (
        uncoarse.stderr)
    unleased = cellctl(server, "--lease-id", "not-a-lease", "part", "localise", "block",
                       "--coarse-pose", pose_numbers(part.pose))
    assert unleased.returncode == 1, unleased.stdout
    assert unleased.stderr.startswith("cellctl: FAILED_PRECONDITION: "), unleased.stderr


def test_cellctl_part_transfer(cellctl_localised: "subprocess.CompletedProcess[str]",
                               coarse: "teaching_service_pb2.TeachCoarsePathResult",
                               server: ServerProcess, cell: CellClient,
                               tmp_path: Path) -> None:
    assert cellctl_localised.returncode == 0, cellctl_localised.stderr
    taught = cell.get_path(coarse.path.name).feature_poses
    # The part has not moved: the path lands where it was taught.
    moved = cell.transfer_path("edge", "edge-here", out_path=tmp_path / "python.csv")
    assert len(moved) == len(taught) > 0
    assert max(math.dist(xyz(a.position), xyz(b.position))
               for a, b in zip(moved, taught)) < POSE_TOLERANCE_MM
    assert max(angle_deg(a.orientation, b.orientation) for a, b in zip(moved, taught)) < 0.05

    printed = cellctl(server, "part", "transfer", "edge", "--localisation", "edge-here")
    assert printed.returncode == 0, printed.stderr
    assert (f"transferred    {len(moved)} poses of paths/edge onto localisations/edge-here\n"
            in printed.stdout), printed.stdout
    assert "first pose     [" in printed.stdout and "last pose      [" in printed.stdout

    out = tmp_path / "cellctl.csv"
    written = cellctl(server, "part", "transfer", "paths/edge", "--localisation",
                      "localisations/edge-here", "--out", str(out))
    assert written.returncode == 0, written.stderr
    assert (f"wrote {out}  ({len(moved)} poses of paths/edge moved onto "
            f"localisations/edge-here)" in written.stdout), written.stdout
    # Byte for byte what the Python client writes, as `path export --format csv` does.
    assert out.read_text() == (tmp_path / "python.csv").read_text()
    rows = out.read_text().splitlines()
    assert rows[0] == "x_mm,y_mm,z_mm,qw,qx,qy,qz,s_mm" and len(rows) == len(moved) + 1
    first = [float(v) for v in rows[1].split(",")]
    assert first[:3] == [moved[0].position.x_mm, moved[0].position.y_mm, moved[0].position.z_mm]

    as_json = cellctl(server, "--json", "part", "transfer", "edge", "--localisation",
                      "edge-here")
    assert as_json.returncode == 0, as_json.stderr
    assert len(json.loads(as_json.stdout)["featurePoses"]) == len(moved)
    # A path of another reference part.
    other = cellctl(server, "part", "transfer", "edge", "--localisation", "here")
    assert other.returncode == 1, other.stdout
    assert "(reason PATH_NOT_ON_REFERENCE_PART, field path)" in other.stderr, other.stderr


def test_cellctl_part_background(server: ServerProcess) -> None:
    run = cellctl(server, "part", "background", "--id", "bg-cellctl")
    # No overhead calibration on this cell.
    assert run.returncode == 1, (run.stdout, run.stderr)
    assert run.stderr.startswith("cellctl: FAILED_PRECONDITION: "), run.stderr


def test_a_localisation_is_deleted_and_then_gone(block: Taught, cell: CellClient) -> None:
    with cell.lease("test-localisation-delete"):
        cell.localise_part("block", localisation_id="to-delete",
                           coarse_part_pose=block.part.part_pose)
    assert cell.get_localisation("to-delete").name == "localisations/to-delete"
    cell.delete_localisation("to-delete")
    error = refused(cell.get_localisation, "to-delete")
    assert (error.code, error.reason) == (NOT_FOUND, "NOT_FOUND"), error
    error = refused(cell.delete_localisation, "to-delete")
    assert error.code == NOT_FOUND, error
