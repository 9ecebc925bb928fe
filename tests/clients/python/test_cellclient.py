"""Tests of the cellclient package against a real cell-server process.

Environment: ``CELL_SERVER`` is the path of the cell-server binary; ``PYTHONPATH`` holds
``<build>/python`` (generated modules) and ``clients/python``. CTest sets both.
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path
from typing import Callable, Iterator, List

import grpc
import pytest

from cellclient import CellClient, CellError, unpack_response
from cellclient.testing import running_server, Recorder, ServerProcess, write_mock_cell_config
from cell.v1 import (
    cell_service_pb2, operation_pb2, robot_service_pb2, sensor_service_pb2, sim_service_pb2)
from google.rpc import error_details_pb2, status_pb2

BACKUP_KIND = "backup_database"
#: The mock cell runs 5 times faster than real time; the lease's timeout is wall time.
REAL_TIME_FACTOR = 5.0
FAILED_PRECONDITION = grpc.StatusCode.FAILED_PRECONDITION


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """One cell-server for this module, on a free port with its own data directory."""
    work = tmp_path_factory.mktemp("cellclient")
    config = write_mock_cell_config(work / "mock-cell.toml", REAL_TIME_FACTOR)
    with running_server(work, ["--mock-cell-config", str(config)]) as process:
        yield process


@pytest.fixture
def cell(server: ServerProcess) -> Iterator[CellClient]:
    with CellClient(server.address, timeout_s=10.0) as client:
        yield client


def done(cell: CellClient, name: str, timeout_s: float = 60.0) -> operation_pb2.Operation:
    """Waits until the operation ``name`` is done."""
    op = cell.wait_operation(name, timeout_s=timeout_s)
    assert op.done, f"{name} not done after {timeout_s} s: {op}"
    return op


def joints_now(cell: CellClient) -> List[float]:
    return list(cell.get_robot_state().state.joint_positions_deg)


def wait_until(condition: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"{what} within {timeout_s} s"
        time.sleep(0.005)


def finished_backup(cell: CellClient, backup_id: str) -> operation_pb2.Operation:
    """Starts a backup and waits until it is done."""
    started = cell.backup_database(backup_id)
    op = cell.wait_operation(started.name, timeout_s=30.0)
    assert op.done, f"backup {started.name} not done after 30 s: {op}"
    return op


# -- CellError parsing (no server) -----------------------------------------------------------


def test_cell_error_from_status_reads_error_info() -> None:
    status = status_pb2.Status(code=grpc.StatusCode.NOT_FOUND.value[0], message="no such op")
    info = error_details_pb2.ErrorInfo(reason="OPERATION_NOT_FOUND", domain="cell.v1")
    info.metadata["field"] = "name"
    status.details.add().Pack(info)

    error = CellError.from_status(status)

    assert error.code == grpc.StatusCode.NOT_FOUND
    assert (error.message, error.reason, error.field, error.domain) == (
        "no such op", "OPERATION_NOT_FOUND", "name", "cell.v1")
    assert str(error) == "NOT_FOUND: no such op (reason OPERATION_NOT_FOUND, field name)"


def test_cell_error_without_details_keeps_code_and_message() -> None:
    error = CellError.from_status(status_pb2.Status(code=14, message="gone"))
    assert (error.code, error.message, error.reason, error.field) == (
        grpc.StatusCode.UNAVAILABLE, "gone", "", "")


def test_unreachable_server_raises_unavailable() -> None:
    # A bound socket that does not listen refuses connections, and nobody else can take it.
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        address = "127.0.0.1:%d" % sock.getsockname()[1]
        with CellClient(address, timeout_s=5.0) as client:
            with pytest.raises(CellError) as caught:
                client.get_cell_info()
    assert caught.value.code == grpc.StatusCode.UNAVAILABLE


# -- CellService ------------------------------------------------------------------------------


def test_get_cell_info(cell: CellClient, server: ServerProcess) -> None:
    info = cell.get_cell_info()
    assert info.server_version
    assert info.cell_kind == cell_service_pb2.CELL_KIND_MOCK
    database = Path(info.database_path).resolve()
    assert database.is_relative_to(server.data_dir.resolve()), database
    assert database.is_file()
    assert info.database_schema_version >= 1
    assert info.start_time.seconds > 0


def test_get_cell_state_is_idle(cell: CellClient) -> None:
    state = cell.get_cell_state()
    assert cell_service_pb2.CellMode.Name(state.mode) == "CELL_MODE_IDLE"
    assert list(state.running_operations) == []
    assert state.motion_operation == ""
    assert list(state.device_holds) == []
    assert not state.HasField("lease")


def test_health_is_serving(cell: CellClient) -> None:
    assert cell.health() == "SERVING"


def test_backup_database_result(cell: CellClient, server: ServerProcess) -> None:
    started = cell.backup_database("nightly-1")
    assert started.name.startswith("operations/")
    assert started.metadata.kind == BACKUP_KIND
    assert not started.metadata.moves_robot

    op = cell.wait_operation(started.name, timeout_s=30.0)

    assert op.name == started.name
    assert op.done
    assert op.WhichOneof("result") == "response", op.error
    result = unpack_response(op, cell_service_pb2.BackupDatabaseResult)
    path = Path(result.path)
    assert path.is_file()
    assert path.resolve().is_relative_to((server.data_dir / "backups").resolve()), path
    assert path.name.startswith("nightly-1")
    assert path.stat().st_size > 0
    assert result.size_bytes == path.stat().st_size
    assert result.page_count > 0
    # Getting the finished operation again gives the same outcome.
    again = cell.get_operation(op.name)
    assert again.done and again.response == op.response


def test_watch_operation_ends_done(cell: CellClient) -> None:
    started = cell.backup_database("watched")
    states: List[operation_pb2.Operation] = list(cell.watch_operation(started.name, timeout_s=30))

    assert states, "the watch stream sent nothing"
    assert all(s.name == started.name for s in states)
    assert states[-1].done
    assert not any(s.done for s in states[:-1]), "states were sent after done"
    progress = [s.metadata.progress_percent for s in states]
    assert progress == sorted(progress), f"progress went backwards: {progress}"
    assert all(0.0 <= p <= 100.0 for p in progress), progress
    unpack_response(states[-1], cell_service_pb2.BackupDatabaseResult)


def test_cancel_finished_operation_changes_nothing(cell: CellClient) -> None:
    op = finished_backup(cell, "cancel-after-done")
    after = cell.cancel_operation(op.name)
    assert after.done
    assert after.WhichOneof("result") == "response"
    assert after.response == op.response


def test_list_operations_and_filters(cell: CellClient) -> None:
    first = finished_backup(cell, "list-a")
    second = finished_backup(cell, "list-b")

    names = [op.name for op in cell.list_operations()]
    assert first.name in names and second.name in names
    assert names.index(second.name) < names.index(first.name), "not newest first"
    assert len(set(names)) == len(names), "an operation was listed twice"

    done = cell.list_operations(filter="done = true")
    assert all(op.done for op in done)
    assert {first.name, second.name} <= {op.name for op in done}
    assert not {first.name, second.name} & {
        op.name for op in cell.list_operations(filter="done = false")}
    by_kind = cell.list_operations(filter=f'kind = "{BACKUP_KIND}" AND done = true')
    assert {first.name, second.name} <= {op.name for op in by_kind}
    assert cell.list_operations(filter='kind = "no_such_kind"') == []

    # One operation per page: following the tokens gives the same list.
    paged = [op.name for op in cell.list_operations(page_size=1)]
    assert paged == names


@pytest.mark.parametrize(
    "bad_filter", ["done = maybe", "colour = red", "done = true OR done = false"])
def test_list_operations_bad_filter(cell: CellClient, bad_filter: str) -> None:
    with pytest.raises(CellError) as caught:
        cell.list_operations(filter=bad_filter)
    assert caught.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert caught.value.field == "filter"
    assert caught.value.domain == "cell.v1"


# -- bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, code, reason",
    [
        ("bogus", grpc.StatusCode.INVALID_ARGUMENT, "INVALID_RESOURCE_NAME"),
        ("operations/", grpc.StatusCode.INVALID_ARGUMENT, "INVALID_RESOURCE_NAME"),
        ("operations/Not_An_Id", grpc.StatusCode.INVALID_ARGUMENT, "INVALID_RESOURCE_NAME"),
        ("", grpc.StatusCode.INVALID_ARGUMENT, "REQUIRED_FIELD_MISSING"),
    ],
)
def test_get_operation_bad_name(
    cell: CellClient, name: str, code: grpc.StatusCode, reason: str
) -> None:
    with pytest.raises(CellError) as caught:
        cell.get_operation(name)
    error = caught.value
    assert (error.code, error.reason, error.field) == (code, reason, "name")
    assert error.domain == "cell.v1"
    assert error.message


def test_get_unknown_operation_is_not_found(cell: CellClient) -> None:
    with pytest.raises(CellError) as caught:
        cell.get_operation("operations/op-none-1")
    assert caught.value.code == grpc.StatusCode.NOT_FOUND
    assert caught.value.reason


def test_wait_and_watch_unknown_operation_are_not_found(cell: CellClient) -> None:
    for call in (lambda: cell.wait_operation("operations/op-none-2", 1.0),
                 lambda: list(cell.watch_operation("operations/op-none-3", timeout_s=10)),
                 lambda: cell.cancel_operation("operations/op-none-4")):
        with pytest.raises(CellError) as caught:
            call()
        assert caught.value.code == grpc.StatusCode.NOT_FOUND


@pytest.mark.parametrize("backup_id", ["Bad_ID", "1starts-with-digit", "x" * 64])
def test_backup_with_invalid_id(cell: CellClient, backup_id: str) -> None:
    with pytest.raises(CellError) as caught:
        cell.backup_database(backup_id)
    assert caught.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert caught.value.field == "backup_id"


# -- the control lease ------------------------------------------------------------------------


@pytest.mark.parametrize("command", [
    "move_to", "jog", "reset_protective_stop", "set_tool", "start_profile_scanner",
    "stop_profile_scanner", "trigger_profile", "scan"])
def test_commands_without_the_lease_fail_lease_required(cell: CellClient, command: str) -> None:
    here = cell.get_robot_state().state
    calls = {
        "move_to": lambda: cell.move_to(joints_deg=here.joint_positions_deg),
        "jog": lambda: cell.jog("BASE", linear_mm_per_s=(0.0, 0.0, 5.0)),
        "reset_protective_stop": cell.reset_protective_stop,
        "set_tool": lambda: cell.set_tool((0.0, 0.0, 150.0, 1.0, 0.0, 0.0, 0.0)),
        "start_profile_scanner": lambda: cell.start_profile_scanner(100.0),
        "stop_profile_scanner": cell.stop_profile_scanner,
        "trigger_profile": cell.trigger_profile,
        "scan": lambda: cell.scan(here.base_tool_pose),
    }
    with pytest.raises(CellError) as caught:
        calls[command]()
    error = caught.value
    assert (error.code, error.reason, error.domain) == (
        FAILED_PRECONDITION, "LEASE_REQUIRED", "cell.v1"), error
    assert "cell-lease-id" in error.message
    assert cell.get_cell_state().motion_operation == ""
    assert cell.get_robot_state().state.motion_id == here.motion_id, "something moved"


def test_move_to_with_the_lease_works_and_the_release_is_recorded(cell: CellClient) -> None:
    start = joints_now(cell)
    target = [q + (3.0 if i in (0, 5) else 0.0) for i, q in enumerate(start)]
    with cell.lease("pytest-mover") as lease:
        assert lease.held and lease.lease_id and lease.timeout_s == pytest.approx(0.2)
        assert cell.current_lease is lease
        held = cell.get_cell_state().lease
        assert held.client_name == "pytest-mover"
        assert held.peer and held.acquire_time.seconds > 0
        assert held.lease_timeout.ToMilliseconds() == 200
        op = cell.move_to(joints_deg=target, speed_fraction=0.5)
        assert op.metadata.kind == "move_to" and op.metadata.moves_robot
        assert not op.metadata.detached
        state = cell.get_cell_state()
        assert state.motion_operation in ("", op.name)  # it may be done already
        result = unpack_response(done(cell, op.name), robot_service_pb2.MoveToResult)
        assert max(abs(a - b) for a, b in zip(result.final_state.joint_positions_deg, target)) \
            < 0.01
        # The heartbeats keep the lease for longer than its timeout.
        time.sleep(5 * lease.timeout_s)
        assert lease.held and lease.heartbeats >= 5 and lease.lost is None
    assert cell.current_lease is None
    state = cell.get_cell_state()
    assert not state.HasField("lease")
    end = state.last_lease_end
    assert (end.client_name, end.reason) == (
        "pytest-mover", cell_service_pb2.LEASE_END_REASON_RELEASED)
    assert list(end.cancelled_operations) == []


def test_a_second_client_cannot_take_a_held_lease(cell: CellClient, server: ServerProcess) -> None:
    with CellClient(server.address) as other:
        with cell.lease("pytest-holder"):
            with pytest.raises(CellError) as caught:
                with other.lease("pytest-intruder"):
                    pytest.fail("two clients hold the lease")
            error = caught.value
            assert (error.code, error.reason) == (FAILED_PRECONDITION, "LEASE_HELD"), error
            assert "pytest-holder" in error.message
            assert other.current_lease is None
            # Its commands carry no lease, and the holder's is not theirs.
            with pytest.raises(CellError) as refused:
                other.move_to(joints_deg=joints_now(other))
            assert refused.value.reason == "LEASE_REQUIRED"
            assert cell.get_cell_state().lease.client_name == "pytest-holder"
        # Released: now the other can take it.
        with other.lease("pytest-intruder"):
            assert other.get_cell_state().lease.client_name == "pytest-intruder"


def test_stop_needs_no_lease(cell: CellClient, server: ServerProcess) -> None:
    start = joints_now(cell)
    far = [q + (40.0 if i == 0 else 0.0) for i, q in enumerate(start)]
    with cell.lease("pytest-mover"):
        op = cell.move_to(joints_deg=far, speed_fraction=0.05)
        wait_until(lambda: cell.get_robot_state().state.mode == robot_service_pb2.ROBOT_MODE_MOVING,
                   10.0, "the robot did not move")
        with CellClient(server.address) as bystander:
            assert bystander.current_lease is None
            stopped = bystander.stop()
        assert stopped.cancelled_operation == op.name
        ended = done(cell, op.name)
        assert ended.error.code == grpc.StatusCode.CANCELLED.value[0]
        wait_until(lambda: cell.get_robot_state().state.mode == robot_service_pb2.ROBOT_MODE_IDLE,
                   10.0, "the robot did not come to rest")
        # Back where it was, under the lease.
        done(cell, cell.move_to(joints_deg=start, speed_fraction=0.5).name)


def test_the_end_of_the_lease_cancels_the_move_started_under_it(cell: CellClient) -> None:
    start = joints_now(cell)
    far = [q + (40.0 if i == 0 else 0.0) for i, q in enumerate(start)]
    with cell.lease("pytest-leaver"):
        op = cell.move_to(joints_deg=far, speed_fraction=0.05)
    ended = done(cell, op.name)
    with pytest.raises(CellError) as caught:
        unpack_response(ended, robot_service_pb2.MoveToResult)
    assert (caught.value.code, caught.value.reason) == (grpc.StatusCode.CANCELLED, "LEASE_ENDED")
    end = cell.get_cell_state().last_lease_end
    assert end.client_name == "pytest-leaver"
    assert end.robot_stopped and list(end.cancelled_operations) == [op.name]
    wait_until(lambda: cell.get_robot_state().state.mode == robot_service_pb2.ROBOT_MODE_IDLE,
               10.0, "the robot did not come to rest")
    with cell.lease("pytest-leaver"):
        done(cell, cell.move_to(joints_deg=start, speed_fraction=0.5).name)


def test_detach_is_refused_unless_the_server_allows_it(cell: CellClient) -> None:
    with cell.lease("pytest-detacher"):
        with pytest.raises(CellError) as caught:
            cell.move_to(joints_deg=joints_now(cell), detach=True)
    assert (caught.value.code, caught.value.reason) == (FAILED_PRECONDITION, "DETACH_NOT_ALLOWED")


def test_lease_with_an_invalid_name_is_refused(cell: CellClient) -> None:
    with pytest.raises(CellError) as caught:
        with cell.lease("x" * 101):
            pass
    assert caught.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert caught.value.field == "client_name"


def test_a_client_holds_one_lease_at_a_time(cell: CellClient) -> None:
    with cell.lease("pytest-once"):
        with pytest.raises(RuntimeError):
            with cell.lease("pytest-twice"):
                pass


# -- RobotService, SensorService, SimService --------------------------------------------------


def test_robot_state_and_its_stream(cell: CellClient) -> None:
    response = cell.get_robot_state()
    assert len(response.state.joint_positions_deg) == 6
    assert response.settle_time.ToNanoseconds() > 0
    with cell.stream_robot_state(max_messages=50) as stream:
        states = [m.state for m in stream]
    assert len(states) == 50
    assert [s.sequence for s in states] == list(range(states[0].sequence, states[0].sequence + 50))
    decimated = [m.state.sequence for m in cell.stream_robot_state(decimation=25, max_messages=3)]
    assert [b - a for a, b in zip(decimated, decimated[1:])] == [25, 25]


def test_jog_under_the_lease_moves_and_stops(cell: CellClient) -> None:
    before = cell.get_robot_state().state.base_tool_pose.position.z_mm
    # The hold is cell time: 1 s is 200 ms of wall time here, four refreshes' worth.
    with cell.lease("pytest-jogger"):
        cell.jog("BASE", linear_mm_per_s=(0.0, 0.0, 20.0), hold_ms=1000)
        wait_until(lambda: cell.get_robot_state().state.mode == robot_service_pb2.ROBOT_MODE_JOGGING,
                   5.0, "the robot did not jog")
        for _ in range(5):
            time.sleep(0.05)
            cell.jog("BASE", linear_mm_per_s=(0.0, 0.0, 20.0), hold_ms=1000)
        cell.stop()
        wait_until(lambda: cell.get_robot_state().state.mode == robot_service_pb2.ROBOT_MODE_IDLE,
                   10.0, "the jog did not stop")
    after = cell.get_robot_state().state.base_tool_pose.position.z_mm
    assert after > before + 1.0, (before, after)


def test_trigger_profile_with_its_latched_pose(cell: CellClient) -> None:
    with cell.lease("pytest-trigger"):
        response = cell.trigger_profile(wait_for_pose=True)
        plain = cell.trigger_profile()
    profile, pose = response.profile, response.latched_pose
    assert profile.sequence > 0 and pose.sequence == profile.sequence
    assert len(profile.y_mm) == len(profile.z_mm) == len(profile.valid) > 0
    start = profile.exposure_start_cell_time.ToNanoseconds()
    end = profile.exposure_end_cell_time.ToNanoseconds()
    assert pose.cell_time.ToNanoseconds() == start + (end - start) // 2
    assert len(pose.joint_positions_deg) == 6
    assert plain.profile.sequence == profile.sequence + 1
    assert not plain.HasField("latched_pose")
    latest = cell.get_latest_profile()
    assert latest.profile.sequence == plain.profile.sequence
    assert latest.mode == sensor_service_pb2.SCANNER_MODE_IDLE


def test_scanner_start_and_stop_under_the_lease(cell: CellClient) -> None:
    with cell.lease("pytest-scanner"):
        assert cell.start_profile_scanner(100.0) == sensor_service_pb2.SCANNER_MODE_FREE_RUNNING
        with cell.stream_profiles(max_messages=3) as stream:
            sequences = [m.profile.sequence for m in stream]
        assert len(sequences) == 3 and sequences == sorted(sequences)
        assert cell.stop_profile_scanner() == sensor_service_pb2.SCANNER_MODE_IDLE


def test_camera_image_is_a_png(cell: CellClient) -> None:
    image = cell.get_camera_image("overhead")
    assert image.png_data.startswith(b"\x89PNG\r\n\x1a\n")
    assert (image.width_px, image.height_px) == (1280, 1024)
    with pytest.raises(CellError) as caught:
        cell.get_camera_image("")
    assert caught.value.field == "camera_id"


def test_sim_service(cell: CellClient) -> None:
    clock = cell.get_sim_clock()
    assert clock.real_time_factor == pytest.approx(REAL_TIME_FACTOR)
    assert clock.cycles > 0
    truth = cell.get_robot_truth()
    assert 0.0 < truth.flange_position_error_mm < 5.0
    sensors = cell.get_sensor_truth()
    assert {c.camera_id for c in sensors.cameras} == {"tool_a", "tool_b", "overhead"}
    curve = cell.get_feature_curve()
    assert len(curve.world_curves) == 1 and len(curve.world_curves[0].points) > 100
    placed = cell.place_part(random_seed=3)
    assert placed == cell.get_sensor_truth().world_part_pose
    cell.place_part(world_part_pose=sensors.world_part_pose)
    cell.inject_scanner_fault("NOISE_LEVEL", noise_sigma_mm=-1.0)  # restores the configured
    # A latency spike changes nothing the controller reports.
    state = cell.inject_robot_fault("LATENCY_SPIKE", latency_ms=10, window_ms=10)
    assert state.mode == robot_service_pb2.ROBOT_MODE_IDLE
    with pytest.raises(ValueError):
        cell.inject_robot_fault("NO_SUCH_FAULT")
    with pytest.raises(CellError) as caught:
        cell.inject_robot_fault("LATENCY_SPIKE", latency_ms=0, window_ms=10)
    assert caught.value.code == grpc.StatusCode.INVALID_ARGUMENT


def test_sim_clock_pause_and_step(cell: CellClient) -> None:
    try:
        paused = cell.set_sim_clock(real_time_factor=0.0)
        assert paused.real_time_factor == 0.0
        stepped = cell.step_sim_clock(25)
        assert stepped.cycles == paused.cycles + 25
    finally:
        cell.set_sim_clock(real_time_factor=REAL_TIME_FACTOR)
    assert sim_service_pb2.SimClock  # the module is the one the client uses


def test_a_stream_failure_is_a_cell_error(cell: CellClient) -> None:
    with pytest.raises(CellError) as caught:
        list(cell.stream_robot_state(decimation=1000))
    assert caught.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert caught.value.field == "decimation"
    with Recorder(cell.stream_robot_state()) as recorder:
        assert recorder.wait_for(lambda items: len(items) >= 3, timeout_s=10.0)
    assert recorder.error is None, recorder.error  # cancelling is not a failure
