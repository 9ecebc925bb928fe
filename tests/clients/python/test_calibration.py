"""The calibration clients against a real cell-server on the mock cell: the Python client's
``calibrate_*``, ``verify_calibration`` and the calibration versions, and ``cellctl calibrate`` /
``cellctl calibration`` end to end (report, exit status, the gate's reason, Ctrl-C).

The mock cell runs 20 times faster than real time, its arm without kinematic errors
(``ERRORS_OFF_TOML``): a laser calibration (about 300 s of cell time) takes 10 to 15 s of wall
time, a tool calibration (about 600 s) 30 to 40 s. Not free-running: there the simulation, the
tool cameras' rendering and the procedures' scan readers compete for the cores, and on a loaded
machine the tool calibration got slower and a laser sweep's reader fell behind the scan buffer.
The tests share one server and build on one laser calibration (the ``laser`` fixture); each
checks what it stores against the list.

Environment (set by CTest): ``CELL_SERVER`` and ``CELLCTL`` are the binaries under test;
``PYTHONPATH`` holds ``<build>/python`` and ``clients/python``.
"""

from __future__ import annotations

import io
import json
import math
import queue
import re
import signal
import subprocess
import threading
import time
from typing import Iterator, List, Sequence, Set, Tuple

import grpc
import pytest

from cellclient import (
    CellClient, CellError, ProgressPrinter, calibration_report, rpy_deg, standard_deviations,
    verification_report)
from cellclient.testing import (
    KINEMATIC_ERRORS_OFF_TOML, ServerProcess, binary_from_env, running_server,
    write_mock_cell_config)
from cell.v1 import calibration_service_pb2, geometry_pb2, operation_pb2

#: Simulated seconds per wall second (module docstring).
REAL_TIME_FACTOR = 20.0
#: The mock cell's arm with its kinematic errors off: these tests check the clients, so the
#: procedures must pass their gates and the re-check must hold whatever the arm's errors do to
#: them; the procedures' accuracy against those errors is the server tests' concern
#: (tests/server/api/test_server_calibration.cpp).
ERRORS_OFF_TOML = KINEMATIC_ERRORS_OFF_TOML
LASER = calibration_service_pb2.CALIBRATION_KIND_LASER
TOOL = calibration_service_pb2.CALIBRATION_KIND_TOOL
FAILED_PRECONDITION = grpc.StatusCode.FAILED_PRECONDITION
#: Figures of every ball matching (server/cell/src/calibration_laser.cpp), among others.
LASER_FIGURES = {"rms_centre_residual_mm", "ball_diameter_mm", "sweeps_used", "sweeps_made"}
#: The ball this far from where it is said to be is out of the laser's view [mm].
GATE_OFFSET_MM = (0.0, 60.0, 0.0)
#: [mm] the calibrated mountings vs the mock cell's true ones, loosely: with the arm's errors off
#: what is left is the method's own error (a few hundredths); the server's tests bound it.
MOUNTING_TOLERANCE_MM = 0.2


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    work = tmp_path_factory.mktemp("calibration")
    config = write_mock_cell_config(work / "mock-cell.toml", REAL_TIME_FACTOR, ERRORS_OFF_TOML)
    # A lease timeout of 1 s: the simulation takes a core; these tests check calibrations, not
    # the deadman.
    with running_server(work, ["--mock-cell-config", str(config),
                               "--lease-timeout-ms", "1000"]) as process:
        yield process


@pytest.fixture
def cell(server: ServerProcess) -> Iterator[CellClient]:
    with CellClient(server.address, timeout_s=10.0) as client:
        yield client


class Calibrated:
    """The laser calibration the module builds on, with what its progress callback saw."""

    def __init__(self, result: "calibration_service_pb2.CalibrateLaserResult",
                 states: List["operation_pb2.Operation"], took_s: float) -> None:
        self.result = result
        self.states = states
        self.took_s = took_s

    @property
    def name(self) -> str:
        return self.result.calibration.name


@pytest.fixture(scope="module")
def laser(server: ServerProcess) -> Calibrated:
    states: List[operation_pb2.Operation] = []
    with CellClient(server.address, timeout_s=10.0) as cell, cell.lease("test-calibration"):
        started = time.monotonic()
        result = cell.calibrate_laser(
            calibration_id="laser-first", display_name="first laser", progress=states.append)
        took = time.monotonic() - started
    print(f"[figure] laser calibration: {took:.1f} s wall time, {len(states)} states")
    return Calibrated(result, states, took)


def names(cell: CellClient) -> Set[str]:
    return {c.name for c in cell.list_calibrations()}


def ball(cell: CellClient, offset: Sequence[float] = (0.0, 0.0, 0.0)) -> Tuple[float, ...]:
    """The tooling ball's true centre (the base frame is the world on the default mock cell)."""
    c = cell.get_sensor_truth().ball_center
    return (c.x_mm + offset[0], c.y_mm + offset[1], c.z_mm + offset[2])


def rotate(q: "geometry_pb2.Quaternion", v: Sequence[float]) -> List[float]:
    """``v`` rotated by the unit quaternion ``q``."""
    w, x, y, z = q.w, q.x, q.y, q.z
    r = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    return [sum(r[i][j] * v[j] for j in range(3)) for i in range(3)]


def xyz(v: "geometry_pb2.Vector3Mm") -> List[float]:
    return [v.x_mm, v.y_mm, v.z_mm]


def cellctl(server: ServerProcess, *args: str,
            timeout_s: float = 300.0) -> "subprocess.CompletedProcess[str]":
    """Runs cellctl against ``server`` (output captured, not a terminal)."""
    return subprocess.run(
        [str(binary_from_env("CELLCTL")), "--address", server.address,
         "--client-name", "test-cellctl", *args],
        capture_output=True, text=True, timeout=timeout_s, check=False)


# -- without a server --------------------------------------------------------------------------


def test_rpy_deg_follows_the_drawings_convention() -> None:
    # R = Rz(30) Ry(20) Rx(10), as the configuration's rpy_deg builds it.
    def axis_angle(axis: int, deg: float) -> Tuple[float, float, float, float]:
        half = math.radians(deg) / 2
        v = [0.0, 0.0, 0.0]
        v[axis] = math.sin(half)
        return (math.cos(half), v[0], v[1], v[2])

    def multiply(a: Sequence[float], b: Sequence[float]) -> Tuple[float, float, float, float]:
        aw, ax, ay, az = a
        bw, bx, by, bz = b
        return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)

    w, x, y, z = multiply(multiply(axis_angle(2, 30), axis_angle(1, 20)), axis_angle(0, 10))
    assert rpy_deg(geometry_pb2.Quaternion(w=w, x=x, y=y, z=z)) == pytest.approx(
        (10.0, 20.0, 30.0), abs=1e-9)
    assert rpy_deg(geometry_pb2.Quaternion(w=1.0)) == pytest.approx((0.0, 0.0, 0.0))


def test_progress_printer_plain_lines_and_redrawn_line() -> None:
    def state(stage: str, percent: float, done: bool = False) -> operation_pb2.Operation:
        op = operation_pb2.Operation(done=done)
        op.metadata.stage = stage
        op.metadata.progress_percent = percent
        return op

    states = [state("locate sweep 1 of 3", 0), state("locate sweep 1 of 3", 3),
              state("orientation sweep 2 of 3", 30), state("orientation sweep 2 of 3", 31),
              state("solving", 92), state("storing", 98), state("storing", 100, done=True)]
    plain = io.StringIO()
    printer = ProgressPrinter(plain, redraw=False)
    for s in states:
        printer(s)
    assert plain.getvalue().splitlines() == [
        "locate sweep 1 of 3 0%", "orientation sweep 2 of 3 30%", "solving 92%", "storing 98%",
        "storing 100%"]

    terminal = io.StringIO()
    printer = ProgressPrinter(terminal, redraw=True)
    for s in states:
        printer(s)
    text = terminal.getvalue()
    assert text.endswith("\n") and text.count("\n") == 1, repr(text)
    frames = text.rstrip("\n").split("\r")[1:]
    assert len(frames) == len(states)  # every change redrawn, on one line
    assert frames[0].startswith("[" + "." * 24 + "]   0%  locate sweep 1 of 3")
    assert frames[-1].rstrip() == "[" + "#" * 24 + "] 100%  storing"
    # A shorter line blanks out the rest of the longer one before it.
    assert len(frames[4]) >= len(frames[3].rstrip())


# -- the Python client -------------------------------------------------------------------------


def test_calibrate_laser_stores_an_active_calibration_with_its_figures(
        laser: Calibrated, cell: CellClient) -> None:
    c = laser.result.calibration
    assert c.name == "calibrations/laser-first" and c.display_name == "first laser"
    assert c.kind == LASER and c.active and c.converged
    assert c.produced_by.startswith("operations/")
    figures = {f.name: f.value for f in c.figures}
    assert LASER_FIGURES <= set(figures), sorted(figures)
    assert 0.0 < c.rms_residual_mm < 0.5, c.rms_residual_mm
    assert figures["sweeps_used"] >= 10 and len(c.poses) == figures["sweeps_used"]
    assert [label for label, _ in standard_deviations(c.covariance)] == [
        "tx_mm", "ty_mm", "tz_mm", "rx_rad", "ry_rad", "rz_rad"]
    assert "ball matching" in c.inputs
    # 1 locating sweep, then 5 at the reference orientation and 8 at others (the defaults).
    assert [s.stage for s in laser.result.sweeps] == ["orientation"] * 5 + ["translation"] * 8
    assert xyz(laser.result.ball_center_mm) == pytest.approx(ball(cell), abs=0.1)

    truth = cell.get_sensor_truth().true_wrist_laser_pose
    error_mm = math.dist(xyz(c.wrist_pose.position), xyz(truth.position))
    print(f"[figure] T_wrist_laser {error_mm:.4f} mm from the true mounting, rms residual "
          f"{c.rms_residual_mm:.4f} mm")
    assert error_mm <= MOUNTING_TOLERANCE_MM

    # The progress callback saw the operation from its first sweep to its end.
    stages = [s.metadata.stage for s in laser.states]
    percents = [s.metadata.progress_percent for s in laser.states]
    assert laser.states[-1].done and laser.states[-1].name == c.produced_by
    assert percents == sorted(percents), percents
    assert any(s.startswith("locate sweep 1 of 14") for s in stages), stages
    assert "orientation sweep 2 of 14" in stages and "solving" in stages, stages

    report = calibration_report(c)
    for line in ("calibration    calibrations/laser-first  \"first laser\"", "active         yes",
                 "converged      yes", "poses used     ", "  tx_mm", "  rx_rad",
                 "  rms_centre_residual_mm", "produced by    operations/", "  rpy          ["):
        assert line in report, report


def test_list_and_get_show_the_calibration(laser: Calibrated, cell: CellClient) -> None:
    assert laser.name in names(cell)
    assert laser.name in {c.name for c in cell.list_calibrations(kind="LASER")}
    assert laser.name not in {c.name for c in cell.list_calibrations(kind="tool")}
    # Every page: a page size of 1 gives the same list.
    assert [c.name for c in cell.list_calibrations(page_size=1)] == [
        c.name for c in cell.list_calibrations()]
    got = cell.get_calibration(laser.name)
    assert got == laser.result.calibration
    assert cell.get_calibration("laser-first") == got  # the bare id names it too
    with pytest.raises(CellError) as caught:
        cell.get_calibration("no-such-calibration")
    assert caught.value.code == grpc.StatusCode.NOT_FOUND


def test_verify_calibration_holds(laser: Calibrated, cell: CellClient) -> None:
    with cell.lease("test-verify"):
        by_kind = cell.verify_calibration(kind="LASER")
        by_name = cell.verify_calibration(laser.name, tolerance_mm=0.2)
    print(f"[figure] {by_kind.summary}")
    assert by_kind.calibration == laser.name and by_kind.holds, by_kind.summary
    assert 0.0 <= by_kind.drift_mm <= by_kind.tolerance_mm == pytest.approx(0.1)
    assert len(by_kind.figures) > 0, by_kind
    assert by_name.holds and by_name.tolerance_mm == pytest.approx(0.2)
    assert "holds" in verification_report(by_kind)


def test_the_ball_out_of_view_fails_the_gate_and_stores_nothing(cell: CellClient) -> None:
    before = names(cell)
    with cell.lease("test-gate"), pytest.raises(CellError) as caught:
        cell.calibrate_laser(calibration_id="laser-gate", ball_center_mm=ball(cell, GATE_OFFSET_MM))
    error = caught.value
    assert (error.code, error.reason) == (FAILED_PRECONDITION, "BALL_NOT_FOUND"), error
    assert "no 25.4 mm ball" in error.message, error.message
    assert names(cell) == before


def test_a_bad_argument_is_refused_naming_the_field(cell: CellClient) -> None:
    motion = cell.get_robot_state().state.motion_id
    with cell.lease("test-argument"), pytest.raises(CellError) as caught:
        cell.calibrate_laser(field_positions=2)
    assert caught.value.code == grpc.StatusCode.INVALID_ARGUMENT, caught.value
    assert caught.value.field == "field_positions", caught.value
    assert cell.get_robot_state().state.motion_id == motion  # nothing moved
    # And without the lease.
    with pytest.raises(CellError) as caught:
        cell.calibrate_laser()
    assert (caught.value.code, caught.value.reason) == (FAILED_PRECONDITION, "LEASE_REQUIRED")


def test_the_active_calibration_cannot_be_deleted(laser: Calibrated, cell: CellClient) -> None:
    with pytest.raises(CellError) as caught:
        cell.delete_calibration(laser.name)
    assert caught.value.code == FAILED_PRECONDITION, caught.value
    assert "active" in caught.value.message
    assert cell.get_calibration(laser.name).active


def test_a_kept_version_is_activated_and_deleted_when_inactive(
        laser: Calibrated, cell: CellClient) -> None:
    with cell.lease("test-versions"):
        second = cell.calibrate_laser(
            calibration_id="laser-second", keep_current=True, field_positions=3, orientations=3)
    name = second.calibration.name
    assert not second.calibration.active
    assert cell.get_calibration(laser.name).active
    # Activating a laser calibration needs no lease.
    assert cell.activate_calibration(name).active
    assert not cell.get_calibration(laser.name).active
    assert cell.activate_calibration(laser.name).active
    cell.delete_calibration(name)
    assert name not in names(cell) and laser.name in names(cell)
    with pytest.raises(CellError) as caught:
        cell.get_calibration(name)
    assert caught.value.code == grpc.StatusCode.NOT_FOUND


def test_tool_calibration_and_its_activation_under_the_lease(
        server: ServerProcess, cell: CellClient) -> None:
    states: List[operation_pb2.Operation] = []
    started = time.monotonic()
    with cell.lease("test-tool"):
        result = cell.calibrate_tool(
            calibration_id="tool-first", keep_current=True, progress=states.append)
    c = result.calibration
    truth = cell.get_sensor_truth().true_wrist_tool_pose
    error_mm = math.dist(xyz(c.wrist_pose.position), xyz(truth.position))
    print(f"[figure] tool calibration: {time.monotonic() - started:.1f} s wall time, "
          f"{error_mm:.4f} mm from the true tip, rms residual {c.rms_residual_mm:.4f} mm")
    # The first of its kind is active even when asked to keep the current one.
    assert c.kind == TOOL and c.active and c.HasField("wrist_pose")
    assert len(result.poses) >= 6 and states[-1].done
    assert error_mm <= MOUNTING_TOLERANCE_MM
    assert cell.list_calibrations(kind="TOOL") == [c]

    # It sets the controller's tool: the lease is needed.
    with pytest.raises(CellError) as caught:
        cell.activate_calibration(c.name)
    assert (caught.value.code, caught.value.reason) == (FAILED_PRECONDITION, "LEASE_REQUIRED")
    with cell.lease("test-tool"):
        assert cell.activate_calibration(c.name).active
    state = cell.get_robot_state().state
    wrist, tool = state.base_wrist_pose, state.base_tool_pose
    tip = [a + b for a, b in zip(xyz(wrist.position),
                                 rotate(wrist.orientation, xyz(c.wrist_pose.position)))]
    assert tip == pytest.approx(xyz(tool.position), abs=1e-3)

    # cellctl's activate holds the lease itself for a tool calibration.
    run = cellctl(server, "calibration", "activate", "tool-first")
    assert run.returncode == 0, run.stderr
    assert "activated      calibrations/tool-first  tool  active" in run.stdout, run.stdout
    assert "robot tool     [" in run.stdout
    end = cell.get_cell_state().last_lease_end
    assert end.client_name == "test-cellctl", end


def test_overhead_camera_calibration_with_the_tool_and_cellctl_report(
        server: ServerProcess, cell: CellClient) -> None:
    if not any(c.active for c in cell.list_calibrations(kind="TOOL")):
        with cell.lease("test-overhead"):
            cell.calibrate_tool(calibration_id="tool-for-overhead")
    states: List[operation_pb2.Operation] = []
    started = time.monotonic()
    with cell.lease("test-overhead"):
        result = cell.calibrate_overhead_camera(
            calibration_id="overhead-first", progress=states.append)
    c = result.calibration
    print(f"[figure] overhead calibration: {time.monotonic() - started:.1f} s wall time, "
          f"{len(result.presentations)} presentations, {result.detected} detected, "
          f"{result.rms_residual_px:.3f} px RMS")
    assert c.kind == calibration_service_pb2.CALIBRATION_KIND_OVERHEAD_CAMERA and c.active
    assert len(c.camera_parameters) == 172 and not c.HasField("wrist_pose")
    assert result.detected >= 60 and result.inliers >= result.detected * 9 // 10
    assert {"rms_residual_px", "condition_number", "fx_px"} <= {f.name for f in c.figures}
    assert any(s.metadata.progress_percent > 0 and "presentation" in s.metadata.stage
               for s in states)
    assert cell.list_calibrations(kind="OVERHEAD_CAMERA") == [c]

    run = cellctl(server, "calibrate", "overhead", "--id", "overhead-cellctl", "--keep-current")
    assert run.returncode == 0, (run.stdout, run.stderr)
    assert "kind           overhead" in run.stdout, run.stdout
    assert "camera model   172 bytes" in run.stdout, run.stdout
    assert re.search(r"^presentations  \d+, tip detected in \d+, \d+ kept by the fit$",
                     run.stdout, re.M), run.stdout
    assert not cell.get_calibration("overhead-cellctl").active


# -- cellctl -----------------------------------------------------------------------------------


def test_cellctl_calibrate_laser_prints_progress_and_the_report(
        laser: Calibrated, server: ServerProcess, cell: CellClient) -> None:
    started = time.monotonic()
    run = cellctl(server, "calibrate", "laser", "--id", "laser-cellctl", "--name", "by cellctl",
                  "--keep-current")
    print(f"[figure] cellctl calibrate laser: {time.monotonic() - started:.1f} s")
    assert run.returncode == 0, (run.stdout, run.stderr)
    out = run.stdout
    # Not a terminal: a plain progress line per stage, first.
    assert out.splitlines()[0].endswith("%"), out
    assert re.search(r"^locate sweep 1 of 14 0%$", out, re.M), out
    assert re.search(r"^orientation sweep 2 of 14 \d+%$", out, re.M), out
    for line in ("calibration    calibrations/laser-cellctl  \"by cellctl\"\n",
                 "kind           laser\n", "active         no\n", "pose           T_wrist_laser\n",
                 "converged      yes\n", "  rms_centre_residual_mm", "  sweeps_used",
                 "poses used     ", "std deviation  (square roots of the covariance diagonal)\n",
                 "  tx_mm", "  rz_rad", " deg)\n", "produced by    operations/",
                 "inputs         ball matching", "ball centre    [", "sweeps         13 made"):
        assert line in out, out
    assert re.search(r"^operation      operations/\S+  calibrate_laser  \d+\.\d{3} s$", out, re.M)
    assert re.search(r"^  position     \[-?\d+\.\d{4}, -?\d+\.\d{4}, -?\d+\.\d{4}\] mm$", out, re.M)
    assert re.search(r"^  rpy          \[.*\] deg$", out, re.M), out
    stored = cell.get_calibration("laser-cellctl")
    assert not stored.active and cell.get_calibration(laser.name).active

    # --json: the result message; show, list, activate and delete.
    shown = cellctl(server, "--json", "calibration", "show", "laser-cellctl")
    assert shown.returncode == 0, shown.stderr
    assert json.loads(shown.stdout)["calibration"]["name"] == "calibrations/laser-cellctl"
    listed = cellctl(server, "calibration", "list", "--kind", "laser")
    assert listed.returncode == 0, listed.stderr
    assert re.search(r"^calibrations/laser-cellctl  laser  inactive  rms \d+\.\d{4} mm  .*by "
                     r"cellctl$", listed.stdout, re.M), listed.stdout
    assert re.search(r"^calibrations/laser-first  laser  active  ", listed.stdout, re.M)
    refused = cellctl(server, "calibration", "delete", laser.name)
    assert refused.returncode == 1, refused.stdout
    assert refused.stderr.startswith("cellctl: FAILED_PRECONDITION: "), refused.stderr
    deleted = cellctl(server, "calibration", "delete", "calibrations/laser-cellctl")
    assert deleted.returncode == 0, deleted.stderr
    assert "deleted        calibrations/laser-cellctl" in deleted.stdout
    assert "calibrations/laser-cellctl" not in names(cell)


def test_cellctl_calibrate_verify_in_json(laser: Calibrated, server: ServerProcess) -> None:
    run = cellctl(server, "--json", "calibrate", "verify", "--kind", "laser", "--tolerance-mm",
                  "0.15")
    assert run.returncode == 0, (run.stdout, run.stderr)
    result = json.loads(run.stdout)  # the VerifyCalibrationResult alone, no progress
    assert result["calibration"] == laser.name and result["holds"] is True, result
    assert result["toleranceMm"] == pytest.approx(0.15)
    text = cellctl(server, "calibrate", "verify", "laser-first")
    assert text.returncode == 0, text.stderr
    assert "verdict        holds\n" in text.stdout and "summary        " in text.stdout


def test_cellctl_calibrate_laser_gate_exits_1_with_the_reason(
        server: ServerProcess, cell: CellClient) -> None:
    before = names(cell)
    x, y, z = ball(cell, GATE_OFFSET_MM)
    run = cellctl(server, "calibrate", "laser", "--ball-center-mm", f"{x},{y},{z}")
    assert run.returncode == 1, (run.stdout, run.stderr)
    assert run.stderr.startswith("cellctl: FAILED_PRECONDITION: no 25.4 mm ball"), run.stderr
    assert "(reason BALL_NOT_FOUND)" in run.stderr, run.stderr
    assert re.search(r"^operations/\S+  calibrate_laser  FAILED", run.stdout, re.M), run.stdout
    assert names(cell) == before


def test_cellctl_calibrate_bad_arguments(server: ServerProcess) -> None:
    run = cellctl(server, "calibrate", "laser", "--field-positions", "2")
    assert run.returncode == 1, run.stderr
    assert "cellctl: INVALID_ARGUMENT: " in run.stderr and "field field_positions" in run.stderr
    for args, message in [
            (["calibrate", "verify"], "needs NAME or --kind"),
            (["calibrate", "laser", "--ball-center-mm", "1,2"], "needs 3 numbers"),
            (["calibrate", "verify", "x", "--kind", "tool"], "excludes")]:
        usage = cellctl(server, *args)
        assert usage.returncode == 2, (args, usage.stderr)
        assert message in usage.stderr, (args, usage.stderr)


def test_cellctl_ctrl_c_cancels_the_calibration(server: ServerProcess, cell: CellClient) -> None:
    before = names(cell)
    process = subprocess.Popen(
        [str(binary_from_env("CELLCTL")), "--address", server.address, "--client-name",
         "test-interrupt", "calibrate", "laser", "--id", "laser-interrupted"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert process.stdout is not None
    lines: "queue.Queue[str]" = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(line) for line in process.stdout],
                              daemon=True)
    reader.start()
    out: List[str] = []
    try:
        # Interrupted past its first sweep, from cellctl's own progress lines (polling the
        # server's operation list instead would copy every stored result meanwhile).
        while not (out and out[-1].startswith("orientation sweep")):
            out.append(lines.get(timeout=60.0))
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=60) == 1
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    reader.join(timeout=10)
    while not lines.empty():
        out.append(lines.get())
    err = process.stderr.read() if process.stderr is not None else ""
    text = "".join(out)
    assert "cellctl: cancelling operations/" in err, err
    assert "cellctl: CANCELLED: " in err, err
    match = re.search(r"^(operations/\S+)  calibrate_laser  FAILED", text, re.M)
    assert match, text
    op = cell.get_operation(match.group(1))
    assert op.done and op.error.code == grpc.StatusCode.CANCELLED.value[0], op
    # Cancelled by the client before it released its lease, not by the lease's end.
    end = cell.get_cell_state().last_lease_end
    assert end.client_name == "test-interrupt" and list(end.cancelled_operations) == [], end
    assert names(cell) == before
