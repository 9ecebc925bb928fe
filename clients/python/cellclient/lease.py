"""``Lease``: the cell's control lease, kept alive on a thread (``CellService.KeepControl``).

Commands that move the robot or change a device need the lease: the server answers
FAILED_PRECONDITION (reason ``LEASE_REQUIRED``) without it. A client takes it by opening the
bidirectional ``KeepControl`` stream with its name; the server grants it (a lease id and the
lease timeout, 200 ms by default) or ends the stream at once with FAILED_PRECONDITION
(``LEASE_HELD``, the message naming the holder). The client then sends a heartbeat at least once
per lease timeout (this class: every quarter of it) and reads each acknowledgement. When the
lease ends (released, the stream broken, heartbeats late), the server stops the robot and
cancels the operations started under it, so keep the lease until the command is over.

Use it through :meth:`cellclient.CellClient.lease`, which also adds the lease id to the
commands made through that client::

    with cell.lease("my-script"):
        op = cell.move_to(joints_deg=[0, 20, 100, 0, 60, 0])
        cell.wait_operation(op.name)
"""

from __future__ import annotations

import threading
import time
from typing import Iterator, Optional

import grpc

from ._proto import cell_service_pb2, cell_service_pb2_grpc
from .errors import CellError

#: Request metadata that carries the lease id on commands.
LEASE_ID_METADATA = "cell-lease-id"
#: Request metadata that starts a long operation detached from the lease (value ``"true"``).
LEASE_DETACH_METADATA = "cell-lease-detach"


class Lease:
    """A held control lease; heartbeats run on a thread until :meth:`release`.

    Taking it blocks until the server grants it.

    Args:
        stub: The ``CellService`` stub.
        client_name: Who takes control, 1 to 100 printable characters (shown in
            ``CellState.lease`` and in other clients' ``LEASE_HELD`` errors).
        grant_timeout_s: How long to wait for the grant.

    Raises:
        CellError: the server refused (``LEASE_HELD``, an invalid name), cannot be reached
            (UNAVAILABLE), or did not answer within ``grant_timeout_s`` (DEADLINE_EXCEEDED).

    Attributes:
        client_name: The name given.
        lease_id: The id the server granted.
        timeout_s: The server's lease timeout [s]; heartbeats go out every quarter of it.
        heartbeats: Heartbeats the server acknowledged so far.
    """

    def __init__(
        self,
        stub: "cell_service_pb2_grpc.CellServiceStub",
        client_name: str,
        grant_timeout_s: float = 10.0,
    ) -> None:
        self.client_name = client_name
        self.lease_id = ""
        self.timeout_s = 0.0
        self.heartbeats = 0
        self._granted = threading.Event()
        self._release = threading.Event()
        self._ended = threading.Event()
        self._error: Optional[CellError] = None
        self._call = stub.KeepControl(self._requests())
        self._reader = threading.Thread(
            target=self._read, name=f"lease-{client_name}", daemon=True)
        self._reader.start()
        if not self._wait_for_grant(grant_timeout_s):
            self._call.cancel()
            self._reader.join()
            raise CellError(
                grpc.StatusCode.DEADLINE_EXCEEDED,
                f"the server did not grant the control lease within {grant_timeout_s} s")
        if not self._granted.is_set():
            self._reader.join()
            assert self._error is not None
            raise self._error

    def __repr__(self) -> str:
        state = "held" if self.held else "ended"
        return f"Lease({self.client_name!r}, {state}, heartbeats={self.heartbeats})"

    @property
    def held(self) -> bool:
        """True until the lease is released or lost."""
        return self._granted.is_set() and not self._ended.is_set()

    @property
    def lost(self) -> Optional[CellError]:
        """Why the lease ended before :meth:`release` (e.g. FAILED_PRECONDITION
        ``LEASE_EXPIRED`` when heartbeats came late, UNAVAILABLE when the server went away);
        None while it is held or after a clean release."""
        return self._error

    def check(self) -> None:
        """Raises :attr:`lost` if the lease was lost."""
        if self._error is not None:
            raise self._error

    def release(self, timeout_s: float = 5.0) -> Optional[CellError]:
        """Ends the lease (``release: true``) and the stream; idempotent.

        The server stops the robot and cancels the operations started under the lease, as for
        any lease end. Returns :attr:`lost` (None after a clean release).
        """
        self._release.set()
        if not self._ended.wait(timeout_s):
            self._call.cancel()
        self._reader.join()
        return self._error

    # -- the stream -----------------------------------------------------------------------

    def _wait_for_grant(self, timeout_s: float) -> bool:
        """True once granted or refused, False when ``timeout_s`` passed first."""
        deadline = time.monotonic() + timeout_s
        while not (self._granted.wait(0.01) or self._ended.is_set()):
            if time.monotonic() > deadline:
                return False
        return True

    def _requests(self) -> Iterator["cell_service_pb2.KeepControlRequest"]:
        """The request stream, consumed by gRPC's own thread: the name, heartbeats, release."""
        yield cell_service_pb2.KeepControlRequest(client_name=self.client_name)
        while not self._granted.wait(0.01):
            if self._ended.is_set() or self._release.is_set():
                return
        period_s = max(self.timeout_s / 4.0, 0.001)
        while not self._release.wait(period_s):
            if self._ended.is_set():
                return
            yield cell_service_pb2.KeepControlRequest()
        if not self._ended.is_set():
            yield cell_service_pb2.KeepControlRequest(release=True)

    def _read(self) -> None:
        """Reads the grant and the acknowledgements until the stream ends."""
        try:
            for response in self._call:
                if not self._granted.is_set():
                    self.lease_id = response.lease_id
                    self.timeout_s = response.lease_timeout.ToTimedelta().total_seconds()
                    self._granted.set()
                else:
                    self.heartbeats = response.heartbeats
            if not self._release.is_set():
                self._error = CellError(
                    grpc.StatusCode.UNAVAILABLE, "the server ended the control lease stream")
        except grpc.RpcError as exc:
            cancelled_by_us = self._release.is_set() and (
                isinstance(exc, grpc.Call) and exc.code() == grpc.StatusCode.CANCELLED)
            if not cancelled_by_us:
                self._error = CellError.from_rpc_error(exc)
        finally:
            self._ended.set()
