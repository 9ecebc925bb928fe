"""End-to-end test of the cell-server process, its health and reflection services, and both
clients (the C++ ``cellctl`` and the Python ``cellclient``).

Environment (set by CTest): ``CELL_SERVER`` and ``CELLCTL`` are the binaries under test;
``PYTHONPATH`` holds ``<build>/python`` and ``clients/python``.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path
from typing import Iterator, List, Tuple

import grpc
import pytest
from google.protobuf import descriptor_pb2

from cellclient import CellClient
from cellclient.testing import ServerProcess
from grpc_std.health.v1 import health_pb2, health_pb2_grpc
from grpc_std.reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

SERVING = health_pb2.HealthCheckResponse.SERVING
NOT_SERVING = health_pb2.HealthCheckResponse.NOT_SERVING
EXPECTED_SERVICES = {"cell.v1.CellService", "cell.v1.OperationsService", "grpc.health.v1.Health"}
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


def cellctl(*args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
    """Runs cellctl with ``args`` and returns the finished process (output captured)."""
    env = {k: v for k, v in os.environ.items() if k != "CELLCTL_ADDRESS"}
    return subprocess.run(
        [str(binary("CELLCTL")), *args],
        capture_output=True, text=True, timeout=timeout_s, env=env, check=False)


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
