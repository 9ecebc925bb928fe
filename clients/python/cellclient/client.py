"""``CellClient``: a thin, typed wrapper around the generated cell.v1 gRPC stubs."""

from __future__ import annotations

import functools
from typing import Any, Callable, Iterator, List, Optional, Type, TypeVar

import grpc
from google.protobuf import duration_pb2
from google.protobuf.message import Message

from ._proto import (
    cell_service_pb2,
    cell_service_pb2_grpc,
    health_pb2,
    health_pb2_grpc,
    operation_pb2,
    operation_pb2_grpc,
)
from .errors import CellError

#: Address used when none is given; the server's default listen address.
DEFAULT_ADDRESS = "127.0.0.1:50051"

_F = TypeVar("_F", bound=Callable[..., Any])
_M = TypeVar("_M", bound=Message)


def _translate_errors(method: _F) -> _F:
    """Decorator: re-raises ``grpc.RpcError`` from a unary call as ``CellError``."""

    @functools.wraps(method)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return method(*args, **kwargs)
        except grpc.RpcError as exc:
            raise CellError.from_rpc_error(exc) from None

    return wrapper  # type: ignore[return-value]


def unpack_response(operation: "operation_pb2.Operation", message_type: Type[_M]) -> _M:
    """Returns the typed result of a finished, successful operation.

    Args:
        operation: An operation with ``done`` set.
        message_type: The expected result type, e.g. ``cell_service_pb2.BackupDatabaseResult``.

    Raises:
        CellError: the operation failed (its ``error`` status), or is not done yet
            (FAILED_PRECONDITION).
        TypeError: the response is not a ``message_type``.
    """
    if not operation.done:
        raise CellError(
            grpc.StatusCode.FAILED_PRECONDITION, f"operation {operation.name} is not done yet"
        )
    if operation.HasField("error"):
        raise CellError.from_status(operation.error)
    result = message_type()
    if not operation.response.Unpack(result):
        raise TypeError(
            f"operation {operation.name} has a {operation.response.type_url} response, "
            f"not a {message_type.DESCRIPTOR.full_name}"
        )
    return result


class CellClient:
    """Client of one cell server.

    Every method returns the generated protobuf message of the answer (``CellInfo``,
    ``CellState``, ``Operation``, ...) and raises :class:`CellError` when the call fails.

    Use it as a context manager so that the channel is closed::

        with CellClient("127.0.0.1:50051") as cell:
            print(cell.get_cell_info().server_version)

    Args:
        address: ``host:port`` of the server.
        timeout_s: Deadline of each unary call in seconds. Waiting calls add their own wait
            time on top of it.
    """

    def __init__(self, address: str = DEFAULT_ADDRESS, timeout_s: float = 10.0) -> None:
        if timeout_s <= 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        self.address = address
        self.timeout_s = timeout_s
        self._channel = grpc.insecure_channel(address)
        self._cell = cell_service_pb2_grpc.CellServiceStub(self._channel)
        self._ops = operation_pb2_grpc.OperationsServiceStub(self._channel)
        self._health = health_pb2_grpc.HealthStub(self._channel)

    # -- lifetime -------------------------------------------------------------------------

    def close(self) -> None:
        """Closes the channel; calls in progress are cancelled."""
        self._channel.close()

    def __enter__(self) -> "CellClient":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"CellClient({self.address!r}, timeout_s={self.timeout_s})"

    # -- CellService ----------------------------------------------------------------------

    @_translate_errors
    def get_cell_info(self) -> "cell_service_pb2.CellInfo":
        """What the server and cell are: version, kind, drivers, database path and schema."""
        request = cell_service_pb2.GetCellInfoRequest()
        return self._cell.GetCellInfo(request, timeout=self.timeout_s).info

    @_translate_errors
    def get_cell_state(self) -> "cell_service_pb2.CellState":
        """The cell's current mode, driver states and running operations."""
        request = cell_service_pb2.GetCellStateRequest()
        return self._cell.GetCellState(request, timeout=self.timeout_s).state

    @_translate_errors
    def backup_database(self, backup_id: str = "") -> "operation_pb2.Operation":
        """Starts an online backup of the cell database and returns its operation.

        Args:
            backup_id: File name stem of the copy, ``[a-z][a-z0-9-]{0,62}``; empty lets the
                server choose one from the time.

        The finished operation's response is a ``cell_service_pb2.BackupDatabaseResult``;
        see :func:`unpack_response`.
        """
        request = cell_service_pb2.BackupDatabaseRequest(backup_id=backup_id)
        return self._cell.BackupDatabase(request, timeout=self.timeout_s).operation

    # -- grpc.health.v1 -------------------------------------------------------------------

    @_translate_errors
    def health(self, service: str = "") -> str:
        """The serving status name (``"SERVING"``, ``"NOT_SERVING"``, ...) of ``service``.

        The empty service name is the server as a whole.
        """
        request = health_pb2.HealthCheckRequest(service=service)
        response = self._health.Check(request, timeout=self.timeout_s)
        return str(health_pb2.HealthCheckResponse.ServingStatus.Name(response.status))

    # -- OperationsService ----------------------------------------------------------------

    @_translate_errors
    def get_operation(self, name: str) -> "operation_pb2.Operation":
        """The latest state of the operation ``name`` (``"operations/{operation}"``)."""
        request = operation_pb2.GetOperationRequest(name=name)
        return self._ops.GetOperation(request, timeout=self.timeout_s).operation

    def iter_operations(
        self, filter: str = "", page_size: int = 0
    ) -> Iterator["operation_pb2.Operation"]:
        """Yields the operations, newest first, fetching further pages as needed.

        Args:
            filter: AIP-160 subset: ``done = true``, ``done = false``,
                ``kind = "backup_database"``, or both joined by ``AND``; empty yields all.
            page_size: Operations per request, 1 to 1000; 0 lets the server choose (100).
        """
        request = operation_pb2.ListOperationsRequest(filter=filter, page_size=page_size)
        while True:
            try:
                page = self._ops.ListOperations(request, timeout=self.timeout_s)
            except grpc.RpcError as exc:
                raise CellError.from_rpc_error(exc) from None
            yield from page.operations
            if not page.next_page_token:
                return
            request.page_token = page.next_page_token

    def list_operations(
        self, filter: str = "", page_size: int = 0
    ) -> List["operation_pb2.Operation"]:
        """All operations matching ``filter``, newest first, following page tokens.

        See :meth:`iter_operations` for the arguments.
        """
        return list(self.iter_operations(filter=filter, page_size=page_size))

    @_translate_errors
    def cancel_operation(self, name: str) -> "operation_pb2.Operation":
        """Asks a running operation to stop and returns its state after the request.

        Cancelling a finished operation changes nothing.
        """
        request = operation_pb2.CancelOperationRequest(name=name)
        return self._ops.CancelOperation(request, timeout=self.timeout_s).operation

    @_translate_errors
    def wait_operation(self, name: str, timeout_s: float = 60.0) -> "operation_pb2.Operation":
        """Waits up to ``timeout_s`` (at most 600) for the operation to finish.

        Returns the latest state: ``done`` is still False when the time ran out.
        """
        if timeout_s < 0:
            raise ValueError(f"timeout_s must not be negative, got {timeout_s}")
        timeout = duration_pb2.Duration()
        timeout.FromMilliseconds(int(round(timeout_s * 1000)))
        request = operation_pb2.WaitOperationRequest(name=name, timeout=timeout)
        # The server waits up to timeout_s; the call's deadline leaves room for the answer.
        response = self._ops.WaitOperation(request, timeout=timeout_s + self.timeout_s)
        return response.operation

    def watch_operation(
        self, name: str, timeout_s: Optional[float] = None
    ) -> Iterator["operation_pb2.Operation"]:
        """Yields the operation's state at once and after each change, until it is done.

        The iterator ends after the state with ``done`` set. Breaking out of the loop or
        closing the generator cancels the stream.

        Args:
            name: ``"operations/{operation}"``.
            timeout_s: Deadline of the whole stream; None (default) watches without one.
        """
        request = operation_pb2.WatchOperationRequest(name=name)
        stream = self._ops.WatchOperation(request, timeout=timeout_s)
        try:
            for message in stream:
                yield message.operation
        except grpc.RpcError as exc:
            raise CellError.from_rpc_error(exc) from None
        finally:
            stream.cancel()  # no-op once the stream has ended
