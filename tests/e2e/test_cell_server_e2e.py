"""End-to-end test of the cell-server process, its health and reflection services, and both
clients (the C++ ``cellctl`` and the Python ``cellclient``): cellctl's commands under the control
lease, and ``cellctl scanner record`` / ``scanner scan --out`` against the Python client's own
``StreamScan``.

Environment (set by CTest): ``CELL_SERVER`` and ``CELLCTL`` are the binaries under test;
``PYTHONPATH`` holds ``<build>/python`` and ``clients/python``.
"""

from __future__ import annotations

import csv
import json
import math
import os
import queue
import re
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path
from typing import Dict, Iterator, List, Sequence, Tuple

import grpc
import pytest
from google.protobuf import descriptor_pb2

from cellclient import CellClient
from cellclient.testing import Recorder, ServerProcess, write_mock_cell_config
from cell.v1 import cell_service_pb2, robot_service_pb2, sensor_service_pb2
from grpc_std.health.v1 import health_pb2, health_pb2_grpc
from grpc_std.reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

SERVING = health_pb2.HealthCheckResponse.SERVING
NOT_SERVING = health_pb2.HealthCheckResponse.NOT_SERVING
EXPECTED_SERVICES = {
    "cell.v1.CellService", "cell.v1.OperationsService", "cell.v1.RobotService",
    "cell.v1.SensorService", "cell.v1.SimService", "grpc.health.v1.Health"}
#: The mock cell of the cellctl command tests runs 5 times faster than real time.
REAL_TIME_FACTOR = 5.0
#: The nominal laser mounting T_wrist_laser: as the tool, tool poses are laser poses.
WRIST_LASER = "0,60,40,1,0,0,0"
#: The laser straight down at (400, y, 105) mm, its x along base +y.
def laser_down(y_mm: float) -> str:
    return f"400,{y_mm},105,0,{math.sqrt(0.5)!r},{math.sqrt(0.5)!r},0"
#: The issue's bound on shutdown: SIGTERM to exit.
SHUTDOWN_LIMIT_S = 5.0


def binary(variable: str) -> Path:
    """The binary named by environment ``variable``; a missing one fails, never skips."""
    value = os.environ.get(variable, "")
    if not value or not Path(value).is_file():
        pytest.fail(f"set {variable} to the binary under test (got {value!r})")
    return Path(value)


def start_server(work: Path) -> ServerProcess:
    return ServerProcess(binary("CELL_SERVER"), work / "data", work).start()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """A cell-server shared by the read-only tests of this module."""
    process = start_server(tmp_path_factory.mktemp("e2e"))
    try:
        yield process
    finally:
        code = process.stop(timeout_s=10.0)
        assert code == 0, f"cell-server exited with {code}:\n{process.log()}"


@pytest.fixture
def channel(server: ServerProcess) -> Iterator[grpc.Channel]:
    with grpc.insecure_channel(server.address) as ch:
        yield ch


def cellctl_env() -> Dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in ("CELLCTL_ADDRESS", "CELLCTL_LEASE_ID")}


def cellctl(*args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
    """Runs cellctl with ``args`` and returns the finished process (output captured)."""
    return subprocess.run(
        [str(binary("CELLCTL")), *args],
        capture_output=True, text=True, timeout=timeout_s, env=cellctl_env(), check=False)


def cellctl_start(*args: str) -> "subprocess.Popen[str]":
    """Starts cellctl with ``args`` in the background (stdout and stderr piped)."""
    return subprocess.Popen(
        [str(binary("CELLCTL")), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, env=cellctl_env())


def wait_until(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"{what} within {timeout_s} s"
        time.sleep(0.01)


def test_health_is_serving(channel: grpc.Channel) -> None:
    stub = health_pb2_grpc.HealthStub(channel)
    response = stub.Check(health_pb2.HealthCheckRequest(service=""), timeout=10)
    assert response.status == SERVING


def test_reflection_lists_services(channel: grpc.Channel) -> None:
    stub = reflection_pb2_grpc.ServerReflectionStub(channel)
    requests = [
        reflection_pb2.ServerReflectionRequest(list_services=""),
        reflection_pb2.ServerReflectionRequest(file_containing_symbol="cell.v1.CellService"),
    ]
    listed, described = list(stub.ServerReflectionInfo(iter(requests), timeout=10))

    assert listed.WhichOneof("message_response") == "list_services_response", listed
    names = {s.name for s in listed.list_services_response.service}
    assert EXPECTED_SERVICES <= names, names

    # A generic client can also fetch the descriptors it needs to call the API.
    assert described.WhichOneof("message_response") == "file_descriptor_response", described
    files = [descriptor_pb2.FileDescriptorProto.FromString(raw)
             for raw in described.file_descriptor_response.file_descriptor_proto]
    methods = {(f.package, s.name, m.name) for f in files for s in f.service for m in s.method}
    assert ("cell.v1", "CellService", "GetCellInfo") in methods, methods


def test_cell_info_from_both_clients(server: ServerProcess) -> None:
    run = cellctl("--address", server.address, "--json", "info")
    assert run.returncode == 0, run.stderr
    from_cpp = json.loads(run.stdout)["info"]

    with CellClient(server.address) as cell:
        from_python = cell.get_cell_info()

    assert from_python.server_version
    assert from_cpp["serverVersion"] == from_python.server_version
    assert from_cpp["cellKind"] == "CELL_KIND_MOCK"
    assert from_cpp["databasePath"] == from_python.database_path
    assert from_cpp["databaseSchemaVersion"] == from_python.database_schema_version


def test_cellctl_bad_operation_name_exits_1(server: ServerProcess) -> None:
    run = cellctl("--address", server.address, "ops", "get", "bogus")
    assert run.returncode == 1, (run.stdout, run.stderr)
    assert "INVALID_ARGUMENT" in run.stderr
    assert "field name" in run.stderr


def test_cellctl_unreachable_exits_3() -> None:
    # A bound socket that does not listen refuses connections, and nobody else can take it.
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        run = cellctl("--address", f"127.0.0.1:{port}", "--timeout-s", "5", "info")
    assert run.returncode == 3, (run.stdout, run.stderr)
    assert "UNAVAILABLE" in run.stderr


def test_sigterm_when_idle_exits_0(tmp_path: Path) -> None:
    server = start_server(tmp_path)
    try:
        sent = time.monotonic()
        server.send_signal(signal.SIGTERM)
        code = server.wait(timeout_s=SHUTDOWN_LIMIT_S + 5.0)
        elapsed = time.monotonic() - sent
        assert code == 0, f"exit status {code}:\n{server.log()}"
        assert elapsed < SHUTDOWN_LIMIT_S, f"exit took {elapsed:.2f} s:\n{server.log()}"
    finally:
        server.kill()


def test_sigterm_goes_not_serving_then_exits_0(tmp_path: Path) -> None:
    server = start_server(tmp_path)
    try:
        with grpc.insecure_channel(server.address) as channel:
            stub = health_pb2_grpc.HealthStub(channel)
            stream = stub.Watch(health_pb2.HealthCheckRequest(service=""), timeout=30)
            # A reader thread collects the stream ("status", value) then ("end", code), so the
            # main thread stays free to time the exit. Only the running server can send a
            # status, so NOT_SERVING on the stream shows it went NOT_SERVING before it exited.
            seen: "queue.Queue[Tuple[str, int]]" = queue.Queue()

            def read() -> None:
                try:
                    for message in stream:
                        seen.put(("status", message.status))
                    seen.put(("end", 0))
                except grpc.RpcError as exc:
                    seen.put(("end", exc.code().value[0]))

            reader = threading.Thread(target=read, daemon=True)
            reader.start()
            assert seen.get(timeout=10) == ("status", SERVING)

            sent = time.monotonic()
            server.send_signal(signal.SIGTERM)
            code = server.wait(timeout_s=SHUTDOWN_LIMIT_S + 5.0)
            elapsed = time.monotonic() - sent
            reader.join(timeout=10)
            assert not reader.is_alive(), "the health stream did not end after the exit"

        events: List[Tuple[str, int]] = []
        while not seen.empty():
            events.append(seen.get())
        statuses = [value for kind, value in events if kind == "status"]
        assert NOT_SERVING in statuses, f"no NOT_SERVING on the health stream: {events}"
        assert statuses[-1] == NOT_SERVING, f"serving again after NOT_SERVING: {events}"
        assert code == 0, f"exit status {code}:\n{server.log()}"
        assert elapsed < SHUTDOWN_LIMIT_S, f"exit took {elapsed:.2f} s:\n{server.log()}"
    finally:
        server.kill()


# -- cellctl commands under the control lease (a mock cell at 5 x real time) ------------------


@pytest.fixture(scope="module")
def cell_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """A cell-server for the commands that move the robot and the scanner."""
    work = tmp_path_factory.mktemp("e2e-cell")
    config = write_mock_cell_config(work / "mock-cell.toml", REAL_TIME_FACTOR)
    process = ServerProcess(binary("CELL_SERVER"), work / "data", work,
                            extra_args=["--mock-cell-config", str(config)]).start()
    try:
        yield process
    finally:
        code = process.stop(timeout_s=10.0)
        assert code == 0, f"cell-server exited with {code}:\n{process.log()}"


@pytest.fixture
def cell(cell_server: ServerProcess) -> Iterator[CellClient]:
    with CellClient(cell_server.address) as client:
        yield client


def joints_arg(joints: Sequence[float]) -> str:
    return ",".join(repr(q) for q in joints)


def test_cellctl_robot_move_holds_the_lease_until_the_move_is_done(
        cell_server: ServerProcess, cell: CellClient) -> None:
    start = list(cell.get_robot_state().state.joint_positions_deg)
    target = [q + (20.0 if i == 0 else 0.0) for i, q in enumerate(start)]
    mover = cellctl_start("--address", cell_server.address, "--client-name", "e2e-mover",
                          "robot", "move", "--joints-deg", joints_arg(target),
                          "--speed-fraction", "0.1")
    held_while_moving = []

    def moving_under_the_lease() -> bool:
        state = cell.get_cell_state()
        if state.motion_operation:
            held_while_moving.append(state.lease.client_name)
        return mover.poll() is not None

    wait_until(moving_under_the_lease, 60.0, "cellctl robot move did not end")
    out, err = mover.communicate()
    assert mover.returncode == 0, (out, err)
    assert held_while_moving and set(held_while_moving) == {"e2e-mover"}, held_while_moving
    assert re.search(r"^operations/\S+  move_to  DONE", out, re.M), out
    assert "%" in out.splitlines()[0], out  # progress first
    assert "position error" in out
    end = cell.get_cell_state().last_lease_end
    assert (end.client_name, end.reason) == (
        "e2e-mover", cell_service_pb2.LEASE_END_REASON_RELEASED)
    assert list(end.cancelled_operations) == []
    reached = cell.get_robot_state().state.joint_positions_deg
    assert max(abs(a - b) for a, b in zip(reached, target)) < 0.01
    # And back, in JSON: the last operation, done.
    run = cellctl("--address", cell_server.address, "--json", "robot", "move", "--joints-deg",
                  joints_arg(start), "--speed-fraction", "0.5", timeout_s=60)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["done"] is True


def test_cellctl_lease_hold_shuts_out_other_clients_but_shares_its_id(
        cell_server: ServerProcess, cell: CellClient) -> None:
    address = cell_server.address
    holder = cellctl_start("--address", address, "--client-name", "e2e-holder", "lease", "hold")
    try:
        assert holder.stdout is not None
        grant = holder.stdout.readline()
        match = re.match(r"lease (\S+) granted to e2e-holder \(timeout 200 ms\); holding until "
                         r"interrupted", grant)
        assert match, grant
        lease_id = match.group(1)
        status = cellctl("--address", address, "lease", "status")
        assert status.returncode == 0, status.stderr
        assert "held by e2e-holder" in status.stdout, status.stdout

        here = list(cell.get_robot_state().state.joint_positions_deg)
        refused = cellctl("--address", address, "robot", "move", "--joints-deg", joints_arg(here))
        assert refused.returncode == 1, (refused.stdout, refused.stderr)
        assert refused.stderr.startswith("cellctl: FAILED_PRECONDITION: "), refused.stderr
        assert "e2e-holder" in refused.stderr and "(reason LEASE_HELD)" in refused.stderr
        refused = cellctl("--address", address, "scanner", "trigger")
        assert refused.returncode == 1 and "LEASE_HELD" in refused.stderr, refused.stderr

        # Stop never needs the lease.
        stopped = cellctl("--address", address, "robot", "stop")
        assert stopped.returncode == 0, stopped.stderr
        # The held lease's id, given to another cellctl, is the lease.
        shared = cellctl("--address", address, "--lease-id", lease_id, "robot", "move",
                         "--joints-deg", joints_arg(here), timeout_s=60)
        assert shared.returncode == 0, shared.stderr
        wrong = cellctl("--address", address, "--lease-id", "not-the-lease", "scanner", "stop")
        assert wrong.returncode == 1 and "(reason LEASE_REQUIRED)" in wrong.stderr, wrong.stderr
        state = cellctl("--address", address, "state")
        assert "held by e2e-holder" in state.stdout, state.stdout
    finally:
        holder.send_signal(signal.SIGTERM)
        out, err = holder.communicate(timeout=10)
    assert holder.returncode == 0, (out, err)
    assert "lease released after" in out, out
    end = cell.get_cell_state().last_lease_end
    assert (end.client_name, end.reason) == (
        "e2e-holder", cell_service_pb2.LEASE_END_REASON_RELEASED)
    status = cellctl("--address", address, "lease", "status")
    assert "(free)" in status.stdout and "e2e-holder: LEASE_END_REASON_RELEASED" in status.stdout


def test_cellctl_lease_hold_for_seconds(cell_server: ServerProcess) -> None:
    started = time.monotonic()
    run = cellctl("--address", cell_server.address, "--client-name", "e2e-brief", "lease",
                  "hold", "--seconds", "0.5")
    took = time.monotonic() - started
    assert run.returncode == 0, run.stderr
    assert "granted to e2e-brief" in run.stdout and "holding for" in run.stdout
    assert 0.5 <= took < 5.0, took
    heartbeats = int(re.search(r"released after (\d+) heartbeats", run.stdout).group(1))
    assert heartbeats >= 5, run.stdout  # every 50 ms for 0.5 s


@pytest.mark.parametrize("args", [
    ["robot", "move", "--joints-deg", "0,0,90,0,90,0", "--no-wait"],
    ["robot", "move", "--pose", "1,2,3"],
    ["scanner", "scan", "--to", "400,0,105,1,0,0,0", "--format", "jsonl"],
    ["scanner", "record", "--out", "x.csv", "--format", "xml"],
])
def test_cellctl_usage_errors_exit_2(cell_server: ServerProcess, args: List[str]) -> None:
    run = cellctl("--address", cell_server.address, *args)
    assert run.returncode == 2, (run.stdout, run.stderr)


def test_cellctl_detached_move_is_refused_by_default(cell_server: ServerProcess) -> None:
    run = cellctl("--address", cell_server.address, "robot", "move", "--joints-deg",
                  "0,0,90,0,90,0", "--detach", "--no-wait")
    assert run.returncode == 1, (run.stdout, run.stderr)
    assert "(reason DETACH_NOT_ALLOWED)" in run.stderr, run.stderr


def test_cellctl_detached_move_outlives_its_lease(tmp_path: Path) -> None:
    config = write_mock_cell_config(tmp_path / "mock-cell.toml", REAL_TIME_FACTOR)
    with ServerProcess(binary("CELL_SERVER"), tmp_path / "data", tmp_path, extra_args=[
            "--mock-cell-config", str(config), "--allow-detached-operations"]) as server:
        with CellClient(server.address) as cell:
            start = list(cell.get_robot_state().state.joint_positions_deg)
            far = [q + (30.0 if i == 0 else 0.0) for i, q in enumerate(start)]
            run = cellctl("--address", server.address, "--json", "--client-name", "e2e-mes",
                          "robot", "move", "--joints-deg", joints_arg(far), "--speed-fraction",
                          "0.05", "--detach", "--no-wait")
            assert run.returncode == 0, run.stderr
            op = json.loads(run.stdout)
            assert op["metadata"]["detached"] is True and op["done"] is False
            state = cell.get_cell_state()
            assert not state.HasField("lease"), "cellctl kept the lease"
            assert state.last_lease_end.client_name == "e2e-mes"
            assert list(state.last_lease_end.cancelled_operations) == []
            done = cell.wait_operation(op["name"], timeout_s=60)
            assert done.done and done.WhichOneof("result") == "response", done.error
    assert server.returncode == 0


def test_cellctl_robot_jog_for_a_duration_then_stops(
        cell_server: ServerProcess, cell: CellClient) -> None:
    before = cell.get_robot_state().state.base_tool_pose.position.z_mm
    # The jog's hold is cell time: at 5 x real time 1000 ms hold 200 ms of wall time, longer than
    # cellctl's 100 ms between refreshes (the default 200 ms would run out; see below).
    run = cellctl("--address", cell_server.address, "--client-name", "e2e-jogger", "robot",
                  "jog", "--frame", "base", "--axis", "z", "--speed", "5", "--duration-s", "0.5",
                  "--hold-ms", "1000")
    assert run.returncode == 0, (run.stdout, run.stderr)
    jogs = int(re.search(r"jogged\s+(\d+) command", run.stdout).group(1))
    assert 4 <= jogs <= 7, run.stdout  # every ~100 ms for 0.5 s
    wait_until(lambda: cell.get_robot_state().state.mode == robot_service_pb2.ROBOT_MODE_IDLE,
               10.0, "the jog did not end")
    after = cell.get_robot_state().state.base_tool_pose.position.z_mm
    # 0.5 s of wall time is 2.5 s of cell time: about 12 mm at 5 mm/s, less the ramps.
    assert 5.0 < after - before < 15.0, (before, after)
    end = cell.get_cell_state().last_lease_end
    assert end.client_name == "e2e-jogger"


def test_cellctl_robot_jog_whose_hold_runs_out_between_refreshes_fails(
        cell_server: ServerProcess, cell: CellClient) -> None:
    run = cellctl("--address", cell_server.address, "robot", "jog", "--frame", "base", "--axis",
                  "z", "--speed", "-5", "--duration-s", "0.5")
    assert run.returncode == 1, (run.stdout, run.stderr)
    assert "ran out before its refresh" in run.stderr and "--hold-ms" in run.stderr
    wait_until(lambda: cell.get_robot_state().state.mode == robot_service_pb2.ROBOT_MODE_IDLE,
               10.0, "the jog did not end")


def test_cellctl_state_shows_the_device_holds_and_the_lease(
        cell_server: ServerProcess, cell: CellClient) -> None:
    start = list(cell.get_robot_state().state.joint_positions_deg)
    far = [q + (30.0 if i == 0 else 0.0) for i, q in enumerate(start)]
    with cell.lease("e2e-python"):
        # Slow enough to be still moving when cellctl, started only now, asks (seconds on a
        # loaded machine); stopped right after.
        op = cell.move_to(joints_deg=far, speed_fraction=0.01)
        state = cellctl("--address", cell_server.address, "state")
        cell.stop()
        cell.wait_operation(op.name, timeout_s=30)
        cell.wait_operation(cell.move_to(joints_deg=start, speed_fraction=0.5).name, 60)
    assert state.returncode == 0, state.stderr
    assert f"robot: {op.name}" in state.stdout, state.stdout
    assert "held by e2e-python" in state.stdout, state.stdout
    assert "mode              CELL_MODE_BUSY" in state.stdout


def _ns(text: str) -> int:
    """Exact cell time [ns] from cellctl's "12.345678901"."""
    whole, fraction = text.split(".")
    return int(whole) * 1_000_000_000 + int(fraction)


def _number(text: str) -> float:
    return math.nan if text in ("nan", "null", "None") else float(text)


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def _check_rows_match(rows: List[dict], samples: List["sensor_service_pb2.StreamScanResponse"],
                      split) -> None:
    """Each row is the sample of the same sequence, every number exact."""
    by_sequence = {s.profile.sequence: s for s in samples}
    for row in rows:
        sample = by_sequence[int(row["sequence"])]
        profile, pose = sample.profile, sample.latched_pose
        assert _ns(row["exposure_start_s"]) == profile.exposure_start_cell_time.ToNanoseconds()
        assert _ns(row["exposure_end_s"]) == profile.exposure_end_cell_time.ToNanoseconds()
        assert row["pose_missing"] in ("false", False) and not sample.pose_missing
        assert _ns(row["pose_cell_time_s"]) == pose.cell_time.ToNanoseconds()
        assert [float(row[f"j{i}_deg"]) for i in range(1, 7)] == list(pose.joint_positions_deg)
        p, q = pose.base_wrist_pose.position, pose.base_wrist_pose.orientation
        assert [float(row[k]) for k in ("wrist_x_mm", "wrist_y_mm", "wrist_z_mm", "wrist_qw",
                                        "wrist_qx", "wrist_qy", "wrist_qz")] == [
            p.x_mm, p.y_mm, p.z_mm, q.w, q.x, q.y, q.z]
        assert int(row["valid_count"]) == profile.valid_count
        ys, zs = split(row["y_mm"]), split(row["z_mm"])
        assert len(ys) == len(zs) == len(profile.y_mm) > 0
        assert all(_same(a, b) for a, b in zip(ys, profile.y_mm))
        assert all(_same(a, b) for a, b in zip(zs, profile.z_mm))
        invalid = [i for i, v in enumerate(profile.valid) if not v]
        assert all(math.isnan(zs[i]) for i in invalid)


@pytest.mark.parametrize("file_format", ["csv", "jsonl"])
def test_cellctl_scanner_record_writes_one_row_per_profile(
        cell_server: ServerProcess, cell: CellClient, tmp_path: Path, file_format: str) -> None:
    count = 120
    out = tmp_path / f"scan.{file_format}"
    with Recorder(cell.stream_scan()) as reference:
        recorder = cellctl_start("--address", cell_server.address, "scanner", "record", "--out",
                                 str(out), "--count", str(count), "--format", file_format)
        time.sleep(1.0)  # cellctl starts and opens its StreamScan
        with cell.lease("e2e-scanner"):
            cell.start_profile_scanner(200.0)
            try:
                stdout, stderr = recorder.communicate(timeout=60)
            finally:
                cell.stop_profile_scanner()
        assert recorder.returncode == 0, (stdout, stderr)
        assert reference.wait_for(lambda items: len(items) >= count, timeout_s=30.0)
    samples = reference.items
    first = samples[0].profile.sequence
    assert f"wrote {count} profiles to {out} (sequences {first}..{first + count - 1}, " \
           f"0 without pose, 0 missing sequence numbers)" in stdout, stdout

    if file_format == "csv":
        with out.open(newline="") as f:
            reader = csv.DictReader(f)
            rows = list(reader)
            columns = reader.fieldnames
        assert columns == [
            "sequence", "exposure_start_s", "exposure_end_s", "pose_missing", "pose_cell_time_s",
            "j1_deg", "j2_deg", "j3_deg", "j4_deg", "j5_deg", "j6_deg", "wrist_x_mm",
            "wrist_y_mm", "wrist_z_mm", "wrist_qw", "wrist_qx", "wrist_qy", "wrist_qz",
            "valid_count", "y_mm", "z_mm"]
        split = lambda text: [_number(v) for v in text.split(" ")]  # noqa: E731
    else:
        # Numbers as their text, so that times compare to the nanosecond.
        rows = [json.loads(line, parse_float=str, parse_int=str)
                for line in out.read_text().splitlines()]
        split = lambda values: [_number(v) if v is not None else math.nan  # noqa: E731
                                for v in values]
    assert [int(r["sequence"]) for r in rows] == list(range(first, first + count))
    _check_rows_match(rows, samples, split)


def test_cellctl_scanner_scan_records_the_scan_operation(
        cell_server: ServerProcess, cell: CellClient, tmp_path: Path) -> None:
    address = cell_server.address
    assert cellctl("--address", address, "robot", "tool", "--pose", WRIST_LASER).returncode == 0
    run = cellctl("--address", address, "robot", "move", "--pose", laser_down(-30.0),
                  "--speed-fraction", "0.5", timeout_s=60)
    assert run.returncode == 0, run.stderr
    out = tmp_path / "scan.csv"
    run = cellctl("--address", address, "--client-name", "e2e-scan", "scanner", "scan",
                  "--to", laser_down(30.0), "--speed-mm-per-s", "30", "--rate-hz", "100",
                  "--out", str(out), timeout_s=120)
    assert run.returncode == 0, (run.stdout, run.stderr)
    scanned = re.search(r"scanned\s+(\d+) profiles \(sequences (\d+)\.\.(\d+)\), 0 without pose",
                        run.stdout)
    assert scanned, run.stdout
    count, first, last = (int(g) for g in scanned.groups())
    assert count >= 190 and last - first + 1 == count  # 60 mm at 30 mm/s, 100 Hz, and ramps
    with out.open(newline="") as f:
        rows = list(csv.DictReader(f))
    sequences = [int(r["sequence"]) for r in rows]
    assert sequences[0] <= first and sequences[-1] >= last
    assert sequences == list(range(sequences[0], sequences[-1] + 1))
    assert all(r["pose_missing"] == "false" for r in rows)
    ys = [float(r["wrist_y_mm"]) for r in rows if first <= int(r["sequence"]) <= last]
    assert ys == sorted(ys) and ys[-1] - ys[0] > 50.0
    assert cell.get_cell_state().last_lease_end.client_name == "e2e-scan"


def test_cellctl_scanner_trigger_waits_for_the_pose(cell_server: ServerProcess) -> None:
    run = cellctl("--address", cell_server.address, "scanner", "trigger", "--wait-for-pose")
    assert run.returncode == 0, run.stderr
    sequence = int(re.search(r"^sequence\s+(\d+)", run.stdout, re.M).group(1))
    assert f"latched    sequence {sequence} at t = " in run.stdout, run.stdout
    run = cellctl("--address", cell_server.address, "--json", "scanner", "trigger",
                  "--wait-for-pose")
    response = json.loads(run.stdout)
    assert response["latchedPose"]["sequence"] == response["profile"]["sequence"]
