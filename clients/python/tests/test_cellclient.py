"""Tests of the cellclient package against a real cell-server process.

Environment: ``CELL_SERVER`` is the path of the cell-server binary; ``PYTHONPATH`` holds
``<build>/python`` (generated modules) and ``clients/python``. CTest sets both.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path
from typing import Iterator, List

import grpc
import pytest

from cellclient import CellClient, CellError, unpack_response
from cellclient.testing import ServerProcess
from cell.v1 import cell_service_pb2, operation_pb2
from google.rpc import error_details_pb2, status_pb2

BACKUP_KIND = "backup_database"


def server_binary() -> Path:
    """The cell-server under test, from $CELL_SERVER (a missing binary fails, never skips)."""
    value = os.environ.get("CELL_SERVER", "")
    if not value or not Path(value).is_file():
        pytest.fail(f"set CELL_SERVER to the cell-server binary (got {value!r})")
    return Path(value)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """One cell-server for this module, on a free port with its own data directory."""
    work = tmp_path_factory.mktemp("cellclient")
    process = ServerProcess(server_binary(), work / "data", work)
    process.start()
    try:
        yield process
    finally:
        code = process.stop(timeout_s=10.0)
        assert code == 0, f"cell-server exited with {code}:\n{process.log()}"


@pytest.fixture
def cell(server: ServerProcess) -> Iterator[CellClient]:
    with CellClient(server.address, timeout_s=10.0) as client:
        yield client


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
