"""The one exception type of the client, built from gRPC's rich error model.

The cell server puts a ``google.rpc.Status`` into the ``grpc-status-details-bin`` trailer of
every failed call. It carries one ``google.rpc.ErrorInfo`` whose ``reason`` is an UPPER_SNAKE
word (``INVALID_RESOURCE_NAME``, ``REQUIRED_FIELD_MISSING``, ...), whose ``domain`` is
``cell.v1`` and whose ``metadata["field"]`` names the offending request field, if any.
Failed operations carry the same ``google.rpc.Status`` in ``Operation.error``.

The control lease's reasons, for example: ``LEASE_REQUIRED`` (a command without the lease),
``LEASE_HELD`` (another client holds it; the message names the holder), ``LEASE_EXPIRED``
(heartbeats came late), and ``LEASE_ENDED`` on an operation cancelled because its lease ended.
"""

from __future__ import annotations

from typing import Dict, Mapping, Optional

import grpc

from ._proto import error_details_pb2, status_pb2

#: Trailer that carries the serialised ``google.rpc.Status``.
STATUS_DETAILS_KEY = "grpc-status-details-bin"

_CODES_BY_NUMBER: Dict[int, grpc.StatusCode] = {code.value[0]: code for code in grpc.StatusCode}


def status_code_from_number(number: int) -> grpc.StatusCode:
    """Returns the ``grpc.StatusCode`` with the numeric value ``number`` (UNKNOWN if none)."""
    return _CODES_BY_NUMBER.get(number, grpc.StatusCode.UNKNOWN)


class CellError(Exception):
    """A call to the cell server failed, or an operation ended with an error.

    Attributes:
        code: The gRPC status code, e.g. ``grpc.StatusCode.INVALID_ARGUMENT``.
        message: The server's human-readable message.
        reason: ``ErrorInfo.reason`` (e.g. ``"INVALID_RESOURCE_NAME"``); empty when the error
            carried no ``ErrorInfo`` (typically transport errors such as UNAVAILABLE).
        field: ``ErrorInfo.metadata["field"]``, the request field at fault; empty if none.
        domain: ``ErrorInfo.domain``, ``"cell.v1"`` for errors raised by the server itself.
        metadata: All of ``ErrorInfo.metadata``.
    """

    def __init__(
        self,
        code: grpc.StatusCode,
        message: str,
        reason: str = "",
        field: str = "",
        domain: str = "",
        metadata: Optional[Mapping[str, str]] = None,
    ) -> None:
        self.code = code
        self.message = message
        self.reason = reason
        self.field = field
        self.domain = domain
        self.metadata: Dict[str, str] = dict(metadata or {})
        super().__init__(str(self))

    @property
    def code_name(self) -> str:
        """The status code's name, e.g. ``"NOT_FOUND"``."""
        return str(self.code.name)

    def __str__(self) -> str:
        extra = []
        if self.reason:
            extra.append(f"reason {self.reason}")
        if self.field:
            extra.append(f"field {self.field}")
        suffix = f" ({', '.join(extra)})" if extra else ""
        return f"{self.code_name}: {self.message}{suffix}"

    def __repr__(self) -> str:
        return (
            f"CellError(code={self.code_name}, message={self.message!r}, "
            f"reason={self.reason!r}, field={self.field!r})"
        )

    @classmethod
    def from_status(cls, status: "status_pb2.Status") -> "CellError":
        """Builds the error from a ``google.rpc.Status`` (e.g. ``Operation.error``)."""
        error = cls(status_code_from_number(status.code), status.message)
        for detail in status.details:
            if detail.Is(error_details_pb2.ErrorInfo.DESCRIPTOR):
                info = error_details_pb2.ErrorInfo()
                detail.Unpack(info)
                error.reason = info.reason
                error.domain = info.domain
                error.metadata = dict(info.metadata)
                error.field = info.metadata.get("field", "")
                error.args = (str(error),)
                break
        return error

    @classmethod
    def from_rpc_error(cls, exc: grpc.RpcError) -> "CellError":
        """Builds the error from a failed gRPC call, reading its rich status details.

        The code and message come from the call itself; reason, field and domain from the
        ``google.rpc.Status`` in the ``grpc-status-details-bin`` trailer when present.
        """
        code = grpc.StatusCode.UNKNOWN
        message = str(exc)
        trailers = ()
        if isinstance(exc, grpc.Call):
            code = exc.code()
            message = exc.details() or ""
            trailers = exc.trailing_metadata() or ()
        for key, value in trailers:
            if key == STATUS_DETAILS_KEY and isinstance(value, bytes):
                status = status_pb2.Status()
                try:
                    status.ParseFromString(value)
                except Exception:  # a malformed trailer: keep the plain code and message
                    break
                error = cls.from_status(status)
                # The call's own code and message are authoritative.
                error.code, error.message = code, message
                error.args = (str(error),)
                return error
        return cls(code, message)
