"""``CellClient``: a thin, typed wrapper around the generated cell.v1 gRPC stubs."""

from __future__ import annotations

import contextlib
import functools
import os
import socket
from typing import (
    Any, Callable, Generic, Iterator, List, Mapping, Optional, Sequence, Tuple, Type, TypeVar,
    Union)

import grpc
from google.protobuf import duration_pb2
from google.protobuf.message import Message

from ._proto import (
    calibration_service_pb2,
    calibration_service_pb2_grpc,
    cell_service_pb2,
    cell_service_pb2_grpc,
    execution_service_pb2,
    execution_service_pb2_grpc,
    geometry_pb2,
    health_pb2,
    health_pb2_grpc,
    localisation_service_pb2,
    localisation_service_pb2_grpc,
    operation_pb2,
    operations_service_pb2,
    operations_service_pb2_grpc,
    robot_service_pb2,
    robot_service_pb2_grpc,
    sensor_service_pb2,
    sensor_service_pb2_grpc,
    sim_service_pb2,
    sim_service_pb2_grpc,
    teaching_service_pb2,
    teaching_service_pb2_grpc,
)
from .errors import CellError
from .lease import LEASE_DETACH_METADATA, LEASE_ID_METADATA, Lease
from .path_export import PATH_EXPORT_FORMATS, write_path

#: Address used when none is given; the server's default listen address.
DEFAULT_ADDRESS = "127.0.0.1:50051"

#: A pose as a message or as the 7 numbers x, y, z [mm], qw, qx, qy, qz.
PoseLike = Union["geometry_pb2.Pose", Sequence[float]]
#: A position as a message or as the 3 numbers x, y, z [mm].
VectorLike = Union["geometry_pb2.Vector3Mm", Sequence[float]]
#: A path given in full: a ``GivenPath`` message, or its label and its poses T_base_feature.
GivenPathLike = Union["execution_service_pb2.GivenPath", Tuple[str, Sequence[PoseLike]]]
#: Called with each state of an operation while a blocking call waits for it (its
#: ``metadata.stage`` and ``metadata.progress_percent``), e.g. a :class:`ProgressPrinter`.
ProgressCallback = Callable[["operation_pb2.Operation"], None]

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


def make_pose(
    x_mm: float, y_mm: float, z_mm: float,
    qw: float = 1.0, qx: float = 0.0, qy: float = 0.0, qz: float = 0.0,
) -> "geometry_pb2.Pose":
    """A ``cell.v1.Pose`` from a position [mm] and a unit quaternion (w, x, y, z)."""
    return geometry_pb2.Pose(
        position=geometry_pb2.Vector3Mm(x_mm=x_mm, y_mm=y_mm, z_mm=z_mm),
        orientation=geometry_pb2.Quaternion(w=qw, x=qx, y=qy, z=qz))


def _pose(value: PoseLike, name: str) -> "geometry_pb2.Pose":
    if isinstance(value, geometry_pb2.Pose):
        return value
    numbers = list(value)
    if len(numbers) != 7:
        raise ValueError(f"{name} needs 7 numbers (x, y, z, qw, qx, qy, qz), got {numbers}")
    return make_pose(*numbers)


def _vector(value: VectorLike, name: str) -> "geometry_pb2.Vector3Mm":
    if isinstance(value, geometry_pb2.Vector3Mm):
        return value
    numbers = list(value)
    if len(numbers) != 3:
        raise ValueError(f"{name} needs 3 numbers (x, y, z) [mm], got {numbers}")
    return geometry_pb2.Vector3Mm(x_mm=numbers[0], y_mm=numbers[1], z_mm=numbers[2])


def _calibration_kind(value: Union[int, str, None]) -> int:
    """A ``CalibrationKind`` from its number or name (``"LASER"``, ``"tool"``,
    ``"CALIBRATION_KIND_OVERHEAD_CAMERA"``; ``"overhead"`` too); None is UNSPECIFIED."""
    if value is None:
        return int(calibration_service_pb2.CALIBRATION_KIND_UNSPECIFIED)
    if isinstance(value, str) and value.upper() == "OVERHEAD":
        value = "OVERHEAD_CAMERA"
    return _enum(calibration_service_pb2.CalibrationKind, "CALIBRATION_KIND_", value)


def calibration_name(name_or_id: str) -> str:
    """``"calibrations/{id}"`` from a resource name (returned as is) or a bare id."""
    return name_or_id if "/" in name_or_id else f"calibrations/{name_or_id}"


def edge_model_name(name_or_id: str) -> str:
    """``"edgeModels/{id}"`` from a resource name (returned as is) or a bare id."""
    return name_or_id if "/" in name_or_id else f"edgeModels/{name_or_id}"


def session_name(name_or_id: str) -> str:
    """``"teachingSessions/{id}"`` for an id; a full name as it is."""
    return name_or_id if "/" in name_or_id else f"teachingSessions/{name_or_id}"


def path_name(name_or_id: str) -> str:
    """``"paths/{id}"`` from a resource name (returned as is) or a bare id."""
    return name_or_id if "/" in name_or_id else f"paths/{name_or_id}"


def reference_part_name(name_or_id: str) -> str:
    """``"referenceParts/{id}"`` from a resource name (returned as is) or a bare id."""
    return name_or_id if "/" in name_or_id else f"referenceParts/{name_or_id}"


def localisation_name(name_or_id: str) -> str:
    """``"localisations/{id}"`` from a resource name (returned as is) or a bare id."""
    return name_or_id if "/" in name_or_id else f"localisations/{name_or_id}"


def run_name(name_or_id: str) -> str:
    """``"runs/{id}"`` from a resource name (returned as is) or a bare id."""
    return name_or_id if "/" in name_or_id else f"runs/{name_or_id}"


def operation_name(operation: Union[str, "operation_pb2.Operation"]) -> str:
    """``"operations/{id}"`` from an ``Operation``, a resource name (returned as is) or a bare
    id."""
    if isinstance(operation, operation_pb2.Operation):
        return operation.name
    return operation if "/" in operation else f"operations/{operation}"


def _given_path(value: GivenPathLike) -> "execution_service_pb2.GivenPath":
    if isinstance(value, execution_service_pb2.GivenPath):
        return value
    label, poses = value
    return execution_service_pb2.GivenPath(
        label=label,
        feature_poses=[_pose(p, f"given_path pose {i}") for i, p in enumerate(poses)])


def make_key_area(
    key_area_id: str,
    laser_pose: PoseLike,
    *,
    length_mm: float = 0.0,
    spacing_mm: float = 0.0,
    depth_window_mm: float = 0.0,
    standoff_mm: float = 0.0,
) -> "localisation_service_pb2.KeyArea":
    """A ``cell.v1.KeyArea``: a straight sweep of the laser along its own x, centred on
    ``laser_pose`` (T_part_laser, in the part frame; its z is the view), ``length_mm`` long
    (0, 100] (0: 16), a profile every ``spacing_mm`` [0.02, 2] (0: 0.2); points farther than
    ``depth_window_mm`` (0, 50] (0: 20) from the stand-off ``standoff_mm`` (0: 105) along the
    view are not the part's. ``key_area_id``: ``[a-z][a-z0-9-]{0,62}``, unique within the part.
    """
    return localisation_service_pb2.KeyArea(
        key_area_id=key_area_id, laser_pose=_pose(laser_pose, "laser_pose"),
        length_mm=length_mm, spacing_mm=spacing_mm, depth_window_mm=depth_window_mm,
        standoff_mm=standoff_mm)


def _words(value: Union[int, str, None], words: Mapping[str, str]) -> Union[int, str, None]:
    """cellctl's words for an enum value (``"+x"``, ``"stop-and-look"``) as the value's name."""
    if isinstance(value, str):
        return words.get(value.lower(), value.replace("-", "_"))
    return value


def _enum(enum_type: Any, prefix: str, value: Union[int, str]) -> int:
    """An enum value from its number or its name, with or without ``prefix``
    (``"LATENCY_SPIKE"`` and ``"ROBOT_FAULT_LATENCY_SPIKE"`` alike)."""
    if isinstance(value, int):
        return value
    name = value.upper()
    if not name.startswith(prefix):
        name = prefix + name
    try:
        return int(enum_type.Value(name))
    except ValueError:
        raise ValueError(
            f"{value!r} is not one of {', '.join(enum_type.keys())}") from None


def _duration(seconds: float) -> "duration_pb2.Duration":
    duration = duration_pb2.Duration()
    duration.FromMilliseconds(int(round(seconds * 1000)))
    return duration


def default_client_name() -> str:
    """``"cellclient@<hostname>"``: the lease holder's name when none is given."""
    return f"cellclient@{socket.gethostname()}"


class Stream(Generic[_M]):
    """A server stream as an iterator: ``for message in stream: ...``.

    The call starts when the stream is created (so that, e.g., a ``StreamScan`` is open before
    the scan it should record starts), not at the first ``next()``. Iteration ends when the
    server ends the stream; a failure raises :class:`CellError`. ``cancel()`` (or leaving a
    ``with`` block, or garbage collection) cancels the call; iteration then just ends.
    """

    def __init__(self, call: Any) -> None:
        self._call = call
        self._cancelled = False

    def __iter__(self) -> "Stream[_M]":
        return self

    def __next__(self) -> _M:
        try:
            return next(self._call)
        except grpc.RpcError as exc:
            if self._cancelled and exc.code() == grpc.StatusCode.CANCELLED:
                raise StopIteration from None
            raise CellError.from_rpc_error(exc) from None

    def cancel(self) -> None:
        """Cancels the call (no-op once it has ended)."""
        self._cancelled = True
        self._call.cancel()

    close = cancel

    def __enter__(self) -> "Stream[_M]":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.cancel()

    def __del__(self) -> None:
        try:
            self._call.cancel()
        except Exception:  # interpreter shutdown
            pass


class CellClient:
    """Client of one cell server.

    Every method returns the generated protobuf message of the answer and raises
    :class:`CellError` when the call fails. A method returns the response's one payload
    (``CellInfo``, ``Operation``, ``RobotState`` ...) when the response has one field, else
    the whole response (``GetRobotStateResponse``, ``StopResponse`` ...).

    Commands that move the robot or change a device need the control lease: hold it with
    :meth:`lease`, and every such command made through this client meanwhile carries it::

        with CellClient("127.0.0.1:50051") as cell, cell.lease("my-script"):
            op = cell.move_to(joints_deg=[0, 20, 100, 0, 60, 0])
            cell.wait_operation(op.name)

    Args:
        address: ``host:port`` of the server.
        timeout_s: Deadline of each unary call in seconds (and of the wait for a lease
            grant). Waiting calls add their own wait time on top of it.
    """

    def __init__(self, address: str = DEFAULT_ADDRESS, timeout_s: float = 10.0) -> None:
        if timeout_s <= 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        self.address = address
        self.timeout_s = timeout_s
        # No limit on what the server sends: a reference part's scans (get_reference_part with
        # include_scans) are megabytes, above gRPC's default of 4 MiB.
        self._channel = grpc.insecure_channel(
            address, options=[("grpc.max_receive_message_length", -1)])
        self._cell = cell_service_pb2_grpc.CellServiceStub(self._channel)
        self._ops = operations_service_pb2_grpc.OperationsServiceStub(self._channel)
        self._robot = robot_service_pb2_grpc.RobotServiceStub(self._channel)
        self._sensor = sensor_service_pb2_grpc.SensorServiceStub(self._channel)
        self._sim = sim_service_pb2_grpc.SimServiceStub(self._channel)
        self._calibration = calibration_service_pb2_grpc.CalibrationServiceStub(self._channel)
        self._teaching = teaching_service_pb2_grpc.TeachingServiceStub(self._channel)
        self._localisation = localisation_service_pb2_grpc.LocalisationServiceStub(
            self._channel)
        self._execution = execution_service_pb2_grpc.ExecutionServiceStub(self._channel)
        self._health = health_pb2_grpc.HealthStub(self._channel)
        self._lease: Optional[Lease] = None

    # -- lifetime -------------------------------------------------------------------------

    def close(self) -> None:
        """Releases a held lease and closes the channel; calls in progress are cancelled."""
        if self._lease is not None:
            self._lease.release()
            self._lease = None
        self._channel.close()

    def __enter__(self) -> "CellClient":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"CellClient({self.address!r}, timeout_s={self.timeout_s})"

    # -- the control lease ----------------------------------------------------------------

    @contextlib.contextmanager
    def lease(self, client_name: Optional[str] = None) -> Iterator[Lease]:
        """Holds the cell's control lease for the ``with`` block.

        Heartbeats run on a thread; the commands made through this client meanwhile carry the
        lease id (metadata ``cell-lease-id``). At the end the lease is released: the server
        stops the robot and cancels operations started under it (not detached ones), so wait
        for a move inside the block.

        Args:
            client_name: Who takes control; default :func:`default_client_name`.

        Raises:
            CellError: at the start, FAILED_PRECONDITION ``LEASE_HELD`` (the message names the
                holder) or UNAVAILABLE; at the end of a block that raised nothing else, the
                error that ended the lease early (:attr:`Lease.lost`), e.g. ``LEASE_EXPIRED``.
            RuntimeError: this client already holds a lease.
        """
        if self._lease is not None:
            raise RuntimeError(f"this client already holds the lease ({self._lease!r})")
        lease = Lease(self._cell, client_name or default_client_name(), self.timeout_s)
        self._lease = lease
        try:
            yield lease
        finally:
            self._lease = None
            lost = lease.release()
        if lost is not None:
            raise lost

    @property
    def current_lease(self) -> Optional[Lease]:
        """The lease held through :meth:`lease`, or None."""
        return self._lease

    def _command_metadata(self, detach: bool = False) -> tuple:
        metadata = []
        lease = self._lease
        if lease is not None and lease.lease_id:
            metadata.append((LEASE_ID_METADATA, lease.lease_id))
        if detach:
            metadata.append((LEASE_DETACH_METADATA, "true"))
        return tuple(metadata)

    # -- CellService ----------------------------------------------------------------------

    @_translate_errors
    def get_cell_info(self) -> "cell_service_pb2.CellInfo":
        """What the server and cell are: version, kind, drivers, database path and schema."""
        request = cell_service_pb2.GetCellInfoRequest()
        return self._cell.GetCellInfo(request, timeout=self.timeout_s).info

    @_translate_errors
    def get_cell_state(self) -> "cell_service_pb2.CellState":
        """The cell's mode, drivers, running operations, device holds and the lease."""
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
        request = operations_service_pb2.GetOperationRequest(name=name)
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
        request = operations_service_pb2.ListOperationsRequest(filter=filter, page_size=page_size)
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
        request = operations_service_pb2.CancelOperationRequest(name=name)
        return self._ops.CancelOperation(request, timeout=self.timeout_s).operation

    @_translate_errors
    def wait_operation(self, name: str, timeout_s: float = 60.0) -> "operation_pb2.Operation":
        """Waits up to ``timeout_s`` (at most 600) for the operation to finish.

        Returns the latest state: ``done`` is still False when the time ran out.
        """
        if timeout_s < 0:
            raise ValueError(f"timeout_s must not be negative, got {timeout_s}")
        request = operations_service_pb2.WaitOperationRequest(
            name=name, timeout=_duration(timeout_s))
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
        request = operations_service_pb2.WatchOperationRequest(name=name)
        stream = self._ops.WatchOperation(request, timeout=timeout_s)
        try:
            for message in stream:
                yield message.operation
        except grpc.RpcError as exc:
            raise CellError.from_rpc_error(exc) from None
        finally:
            stream.cancel()  # no-op once the stream has ended

    def await_operation(
        self,
        operation: "operation_pb2.Operation",
        result_type: Type[_M],
        progress: Optional[ProgressCallback] = None,
        timeout_s: Optional[float] = None,
    ) -> _M:
        """Watches ``operation`` to its end and returns its typed result (:func:`unpack_response`).

        ``progress`` is called with every state the watch sees. Whatever ends the wait before
        the operation does (KeyboardInterrupt, the ``timeout_s`` of the watch passing, a failing
        ``progress``, a broken stream) first asks the server to cancel the operation, then
        propagates.

        Raises:
            CellError: the operation failed (its ``error``: e.g. FAILED_PRECONDITION with the
                gate's reason, CANCELLED), or the watch did (DEADLINE_EXCEEDED after
                ``timeout_s``, UNAVAILABLE).
        """
        last = operation
        try:
            for state in self.watch_operation(operation.name, timeout_s=timeout_s):
                last = state
                if progress is not None:
                    progress(state)
        except BaseException:
            if not last.done:
                try:
                    self.cancel_operation(operation.name)
                except CellError:  # the server is gone, or the operation with it
                    pass
            raise
        return unpack_response(last, result_type)

    # -- RobotService ---------------------------------------------------------------------

    @_translate_errors
    def get_robot_state(self) -> "robot_service_pb2.GetRobotStateResponse":
        """The latest controller cycle (``state``) and the arm's ``settle_time``."""
        request = robot_service_pb2.GetRobotStateRequest()
        return self._robot.GetRobotState(request, timeout=self.timeout_s)

    def stream_robot_state(
        self, decimation: int = 0, max_messages: int = 0, timeout_s: Optional[float] = None
    ) -> "Stream[robot_service_pb2.StreamRobotStateResponse]":
        """Every controller cycle's state (or every ``decimation``-th), without gaps.

        Args:
            decimation: 1 to 250; 0 means every cycle (250 Hz on the mock cell).
            max_messages: Stop after this many; 0 streams until cancelled.
            timeout_s: Deadline of the whole stream; None streams without one.
        """
        request = robot_service_pb2.StreamRobotStateRequest(
            decimation=decimation, max_messages=max_messages)
        return Stream(self._robot.StreamRobotState(request, timeout=timeout_s))

    @_translate_errors
    def move_to(
        self,
        joints_deg: Optional[Sequence[float]] = None,
        base_tool_pose: Optional[PoseLike] = None,
        linear: bool = False,
        speed_fraction: float = 0.0,
        speed_mm_per_s: float = 0.0,
        detach: bool = False,
    ) -> "operation_pb2.Operation":
        """Starts a move to joints or a tool pose; returns the ``move_to`` operation.

        Needs the lease. Exactly one of ``joints_deg`` (six joints [deg]) and
        ``base_tool_pose`` (T_base_tool). ``linear`` moves the tool in a straight line (pose
        targets only, at ``speed_mm_per_s``, 0 meaning 50); a joint move runs at
        ``speed_fraction`` of each joint's maximum (0 meaning 0.25). ``detach`` keeps the move
        running when the lease ends (where the server allows it). The finished operation's
        response is a ``robot_service_pb2.MoveToResult``.
        """
        if (joints_deg is None) == (base_tool_pose is None):
            raise ValueError("give exactly one of joints_deg and base_tool_pose")
        request = robot_service_pb2.MoveToRequest(
            kind=(robot_service_pb2.MOTION_KIND_LINEAR if linear
                  else robot_service_pb2.MOTION_KIND_JOINT),
            speed_fraction=speed_fraction,
            speed_mm_per_s=speed_mm_per_s)
        if joints_deg is not None:
            request.joints.positions_deg.extend(joints_deg)
        else:
            request.base_tool_pose.CopyFrom(_pose(base_tool_pose, "base_tool_pose"))
        return self._robot.MoveTo(
            request, timeout=self.timeout_s, metadata=self._command_metadata(detach)).operation

    @_translate_errors
    def jog(
        self,
        frame: Union[int, str] = "BASE",
        linear_mm_per_s: Sequence[float] = (0.0, 0.0, 0.0),
        angular_deg_per_s: Sequence[float] = (0.0, 0.0, 0.0),
        joint_speeds_deg_per_s: Optional[Sequence[float]] = None,
        hold_ms: int = 0,
    ) -> "robot_service_pb2.RobotState":
        """Hold-to-run motion for ``hold_ms`` (0 means 200) unless refreshed; needs the lease.

        ``frame`` is ``"BASE"``, ``"TOOL"`` (a twist: ``linear_mm_per_s`` and
        ``angular_deg_per_s`` along the frame's axes) or ``"JOINT"``
        (``joint_speeds_deg_per_s``). Returns the state when the jog was accepted.
        """
        request = robot_service_pb2.JogRequest(
            frame=_enum(robot_service_pb2.JogFrame, "JOG_FRAME_", frame), hold_ms=hold_ms)
        if joint_speeds_deg_per_s is not None:
            request.joint_speeds_deg_per_s.extend(joint_speeds_deg_per_s)
        else:
            vx, vy, vz = linear_mm_per_s
            wx, wy, wz = angular_deg_per_s
            request.linear_velocity.CopyFrom(
                geometry_pb2.LinearVelocity(x_mm_per_s=vx, y_mm_per_s=vy, z_mm_per_s=vz))
            request.angular_velocity.CopyFrom(
                geometry_pb2.AngularVelocity(x_deg_per_s=wx, y_deg_per_s=wy, z_deg_per_s=wz))
        return self._robot.Jog(
            request, timeout=self.timeout_s, metadata=self._command_metadata()).state

    @_translate_errors
    def stop(self) -> "robot_service_pb2.StopResponse":
        """Controlled stop (category 2); cancels the motion operation. Never needs the lease."""
        return self._robot.Stop(robot_service_pb2.StopRequest(), timeout=self.timeout_s)

    @_translate_errors
    def reset_protective_stop(self) -> "robot_service_pb2.RobotState":
        """Leaves a protective stop once the robot is at rest; needs the lease."""
        return self._robot.ResetProtectiveStop(
            robot_service_pb2.ResetProtectiveStopRequest(), timeout=self.timeout_s,
            metadata=self._command_metadata()).state

    @_translate_errors
    def set_tool(self, wrist_tool_pose: PoseLike) -> "robot_service_pb2.RobotState":
        """Selects the active tool T_wrist_tool; needs the lease."""
        request = robot_service_pb2.SetToolRequest(
            wrist_tool_pose=_pose(wrist_tool_pose, "wrist_tool_pose"))
        return self._robot.SetTool(
            request, timeout=self.timeout_s, metadata=self._command_metadata()).state

    # -- SensorService --------------------------------------------------------------------

    @_translate_errors
    def get_latest_profile(self) -> "sensor_service_pb2.GetLatestProfileResponse":
        """The scanner's most recent ``profile`` and its ``mode``; NOT_FOUND (``NO_PROFILE``)
        before the first exposure."""
        request = sensor_service_pb2.GetLatestProfileRequest()
        return self._sensor.GetLatestProfile(request, timeout=self.timeout_s)

    def stream_profiles(
        self, decimation: int = 0, max_messages: int = 0, timeout_s: Optional[float] = None
    ) -> "Stream[sensor_service_pb2.StreamProfilesResponse]":
        """Profiles for operator views (not lossless: see :meth:`stream_scan`)."""
        request = sensor_service_pb2.StreamProfilesRequest(
            decimation=decimation, max_messages=max_messages)
        return Stream(self._sensor.StreamProfiles(request, timeout=timeout_s))

    @_translate_errors
    def start_profile_scanner(self, rate_hz: float) -> int:
        """Starts the scanner free-running at ``rate_hz``; needs the lease. Returns the
        ``sensor_service_pb2.ScannerMode`` after the call."""
        request = sensor_service_pb2.StartProfileScannerRequest(rate_hz=rate_hz)
        return self._sensor.StartProfileScanner(
            request, timeout=self.timeout_s, metadata=self._command_metadata()).mode

    @_translate_errors
    def stop_profile_scanner(self) -> int:
        """Stops free-running after the exposure in progress; needs the lease. Returns the
        ``ScannerMode`` after the call."""
        return self._sensor.StopProfileScanner(
            sensor_service_pb2.StopProfileScannerRequest(), timeout=self.timeout_s,
            metadata=self._command_metadata()).mode

    @_translate_errors
    def trigger_profile(
        self, wait_for_pose: bool = False, pose_wait_s: float = 10.0
    ) -> "sensor_service_pb2.TriggerProfileResponse":
        """One stop-and-look exposure now (``profile``); with ``wait_for_pose`` also the pose
        latched at it (``latched_pose``; it comes 0.2 to 1 s later, ``pose_wait_s`` is added to
        the deadline for it). Needs the lease."""
        request = sensor_service_pb2.TriggerProfileRequest(wait_for_pose=wait_for_pose)
        timeout = self.timeout_s + (pose_wait_s if wait_for_pose else 0.0)
        return self._sensor.TriggerProfile(
            request, timeout=timeout, metadata=self._command_metadata())

    def stream_scan(
        self, max_messages: int = 0, timeout_s: Optional[float] = None
    ) -> "Stream[sensor_service_pb2.StreamScanResponse]":
        """The lossless data path: every profile from now on with its latched pose, in order.

        Each message has the ``profile``, its ``latched_pose`` (T_base_wrist and the joints at
        the exposure) or ``pose_missing``. The call starts at once, so open it before starting
        the scanner or a :meth:`scan`. A reader that falls behind the server's buffer gets
        RESOURCE_EXHAUSTED (``SCAN_READER_BEHIND``), never a gap.

        Args:
            max_messages: Stop after this many; 0 streams until cancelled.
            timeout_s: Deadline of the whole stream; None streams without one.
        """
        request = sensor_service_pb2.StreamScanRequest(max_messages=max_messages)
        return Stream(self._sensor.StreamScan(request, timeout=timeout_s))

    @_translate_errors
    def scan(
        self,
        base_tool_pose: PoseLike,
        speed_mm_per_s: float = 0.0,
        rate_hz: float = 0.0,
        detach: bool = False,
    ) -> "operation_pb2.Operation":
        """A linear scan: scanner on at ``rate_hz`` (0: 200), the tool in a straight line to
        ``base_tool_pose`` at ``speed_mm_per_s`` (0: 20), scanner off. Needs the lease; returns
        the ``scan`` operation (response ``sensor_service_pb2.ScanResult``). Read its profiles
        with :meth:`stream_scan`, opened before."""
        request = sensor_service_pb2.ScanRequest(
            base_tool_pose=_pose(base_tool_pose, "base_tool_pose"),
            speed_mm_per_s=speed_mm_per_s, rate_hz=rate_hz)
        return self._sensor.Scan(
            request, timeout=self.timeout_s, metadata=self._command_metadata(detach)).operation

    @_translate_errors
    def get_camera_image(self, camera_id: str) -> "sensor_service_pb2.GetCameraImageResponse":
        """One frame of the camera ``camera_id`` (``png_data``, size, time, sequence)."""
        request = sensor_service_pb2.GetCameraImageRequest(camera_id=camera_id)
        return self._sensor.GetCameraImage(request, timeout=self.timeout_s + 30.0)

    # -- CalibrationService ---------------------------------------------------------------

    @_translate_errors
    def _start_calibration(self, method: Any, request: Message, detach: bool) -> Any:
        return method(
            request, timeout=self.timeout_s, metadata=self._command_metadata(detach)).operation

    def calibrate_laser(
        self,
        *,
        calibration_id: str = "",
        display_name: str = "",
        ball_center_mm: Optional[VectorLike] = None,
        ball_diameter_mm: float = 0.0,
        field_positions: int = 0,
        orientations: int = 0,
        max_tilt_deg: float = 0.0,
        sweep_speed_mm_per_s: float = 0.0,
        scanner_rate_hz: float = 0.0,
        keep_current: bool = False,
        initial_wrist_laser_pose: Optional[PoseLike] = None,
        detach: bool = False,
        progress: Optional[ProgressCallback] = None,
        timeout_s: Optional[float] = None,
    ) -> "calibration_service_pb2.CalibrateLaserResult":
        """Calibrates T_wrist_laser by ball matching and waits for it; needs the lease.

        The arguments are ``CalibrateLaserRequest``'s (0, empty and None mean the server's
        defaults): ``ball_center_mm`` the ball's centre in the base frame within 10 mm (x, y, z),
        ``field_positions`` 3 to 9, ``orientations`` 3 to 16, ``max_tilt_deg`` 1 to 45,
        ``sweep_speed_mm_per_s`` 1 to 50, ``scanner_rate_hz`` 50 to the scanner's maximum;
        ``keep_current`` stores the version without activating it (the first of its kind is
        active anyway). ``detach``, ``progress``
        and ``timeout_s`` as in :meth:`await_operation`; an interrupted wait cancels the
        calibration.

        Returns the result: the stored ``calibration``, the measured ``ball_center_mm`` and
        every sweep.

        Raises:
            CellError: INVALID_ARGUMENT naming the field, before anything moves;
                FAILED_PRECONDITION for a quality gate (e.g. reason ``BALL_NOT_FOUND``; the
                message gives the figure and its limit) or ``LEASE_REQUIRED``; ABORTED when a
                device is busy; CANCELLED. A failed calibration stores nothing.
        """
        request = calibration_service_pb2.CalibrateLaserRequest(
            calibration_id=calibration_id, display_name=display_name,
            ball_diameter_mm=ball_diameter_mm, field_positions=field_positions,
            orientations=orientations, max_tilt_deg=max_tilt_deg,
            sweep_speed_mm_per_s=sweep_speed_mm_per_s, scanner_rate_hz=scanner_rate_hz,
            keep_current=keep_current)
        if ball_center_mm is not None:
            request.ball_center_mm.CopyFrom(_vector(ball_center_mm, "ball_center_mm"))
        if initial_wrist_laser_pose is not None:
            request.initial_wrist_laser_pose.CopyFrom(
                _pose(initial_wrist_laser_pose, "initial_wrist_laser_pose"))
        operation = self._start_calibration(self._calibration.CalibrateLaser, request, detach)
        return self.await_operation(
            operation, calibration_service_pb2.CalibrateLaserResult, progress, timeout_s)

    def calibrate_tool(
        self,
        *,
        calibration_id: str = "",
        display_name: str = "",
        station_mm: Optional[VectorLike] = None,
        small_rotations: int = 0,
        small_rotation_deg: float = 0.0,
        large_rotations: int = 0,
        large_rotation_deg: float = 0.0,
        servo_tolerance_px: float = 0.0,
        keep_current: bool = False,
        initial_wrist_tool_pose: Optional[PoseLike] = None,
        detach: bool = False,
        progress: Optional[ProgressCallback] = None,
        timeout_s: Optional[float] = None,
    ) -> "calibration_service_pb2.CalibrateToolResult":
        """Calibrates the tool tip T_wrist_tool with the two tool cameras and waits for it;
        needs the lease.

        The arguments are ``CalibrateToolRequest``'s (0, empty and None mean the server's
        defaults): ``station_mm`` where both cameras see the tip, ``small_rotations`` 3 to 12
        of ``small_rotation_deg`` 1 to 10, ``large_rotations`` 3 to 24 of
        ``large_rotation_deg`` 10 to 45, ``servo_tolerance_px`` 0.02 to 2. Activating the
        result (not ``keep_current``) also sets the controller's tool. ``detach``,
        ``progress`` and ``timeout_s`` as in :meth:`calibrate_laser`.

        Returns the stored ``calibration``, the ``reference_point_mm`` and every servoed pose.

        Raises:
            CellError: as :meth:`calibrate_laser` (gates: e.g. ``TIP_NOT_FOUND``,
                ``SERVO_NOT_CONVERGED``).
        """
        request = calibration_service_pb2.CalibrateToolRequest(
            calibration_id=calibration_id, display_name=display_name,
            small_rotations=small_rotations, small_rotation_deg=small_rotation_deg,
            large_rotations=large_rotations, large_rotation_deg=large_rotation_deg,
            servo_tolerance_px=servo_tolerance_px, keep_current=keep_current)
        if station_mm is not None:
            request.station_mm.CopyFrom(_vector(station_mm, "station_mm"))
        if initial_wrist_tool_pose is not None:
            request.initial_wrist_tool_pose.CopyFrom(
                _pose(initial_wrist_tool_pose, "initial_wrist_tool_pose"))
        operation = self._start_calibration(self._calibration.CalibrateTool, request, detach)
        return self.await_operation(
            operation, calibration_service_pb2.CalibrateToolResult, progress, timeout_s)

    def calibrate_overhead_camera(
        self,
        *,
        calibration_id: str = "",
        display_name: str = "",
        keep_current: bool = False,
        detach: bool = False,
        progress: Optional[ProgressCallback] = None,
        timeout_s: Optional[float] = None,
    ) -> "calibration_service_pb2.CalibrateOverheadCameraResult":
        """Calibrates the overhead camera's mapping to the table and waits for it: the tool tip
        of the active tool calibration presented at a grid of points. Needs the lease and an
        active tool calibration. Arguments as in :meth:`calibrate_laser`.

        Raises:
            CellError: as :meth:`calibrate_laser`; FAILED_PRECONDITION NO_TOOL_CALIBRATION
                without an active tool calibration.
        """
        request = calibration_service_pb2.CalibrateOverheadCameraRequest(
            calibration_id=calibration_id, display_name=display_name, keep_current=keep_current)
        operation = self._start_calibration(
            self._calibration.CalibrateOverheadCamera, request, detach)
        return self.await_operation(
            operation, calibration_service_pb2.CalibrateOverheadCameraResult, progress,
            timeout_s)

    def verify_calibration(
        self,
        name: Optional[str] = None,
        kind: Union[int, str, None] = None,
        tolerance_mm: Optional[float] = None,
        *,
        detach: bool = False,
        progress: Optional[ProgressCallback] = None,
        timeout_s: Optional[float] = None,
    ) -> "calibration_service_pb2.VerifyCalibrationResult":
        """Re-checks a calibration (``name``, or the active one of ``kind``: ``"LASER"`` or
        ``"TOOL"``) and waits for the verdict; needs the lease.

        ``tolerance_mm``: the largest drift for it to hold (None: the server's, 0.1 mm). The
        result says whether it ``holds``, the ``drift_mm``, the figures and a ``summary``; a
        calibration that no longer holds is a result, not an error. ``detach``, ``progress``
        and ``timeout_s`` as in :meth:`calibrate_laser`.

        Raises:
            CellError: INVALID_ARGUMENT without name or kind (``REQUIRED_FIELD_MISSING``) or
                for an overhead camera calibration; NOT_FOUND; FAILED_PRECONDITION when the
                artefact is not found where the calibration measured it.
        """
        if name is not None and kind is not None:
            raise ValueError("give name or kind, not both")
        request = calibration_service_pb2.VerifyCalibrationRequest(
            name=calibration_name(name) if name is not None else "",
            kind=_calibration_kind(kind), tolerance_mm=tolerance_mm or 0.0)
        operation = self._start_calibration(self._calibration.VerifyCalibration, request, detach)
        return self.await_operation(
            operation, calibration_service_pb2.VerifyCalibrationResult, progress, timeout_s)

    @_translate_errors
    def get_calibration(self, name: str) -> "calibration_service_pb2.Calibration":
        """The calibration ``name`` (``"calibrations/{id}"`` or the id)."""
        request = calibration_service_pb2.GetCalibrationRequest(name=calibration_name(name))
        return self._calibration.GetCalibration(request, timeout=self.timeout_s).calibration

    def iter_calibrations(
        self, kind: Union[int, str, None] = None, page_size: int = 0
    ) -> Iterator["calibration_service_pb2.Calibration"]:
        """Yields the calibrations, oldest first, optionally of one ``kind`` (``"LASER"``,
        ``"TOOL"``, ``"OVERHEAD_CAMERA"``), fetching further pages as needed.

        Args:
            page_size: Calibrations per request, 1 to 1000; 0 lets the server choose (50).
        """
        request = calibration_service_pb2.ListCalibrationsRequest(
            kind=_calibration_kind(kind), page_size=page_size)
        while True:
            try:
                page = self._calibration.ListCalibrations(request, timeout=self.timeout_s)
            except grpc.RpcError as exc:
                raise CellError.from_rpc_error(exc) from None
            yield from page.calibrations
            if not page.next_page_token:
                return
            request.page_token = page.next_page_token

    def list_calibrations(
        self, kind: Union[int, str, None] = None, page_size: int = 0
    ) -> List["calibration_service_pb2.Calibration"]:
        """All calibrations (of ``kind``), oldest first, following page tokens; see
        :meth:`iter_calibrations`."""
        return list(self.iter_calibrations(kind=kind, page_size=page_size))

    @_translate_errors
    def activate_calibration(self, name: str) -> "calibration_service_pb2.Calibration":
        """Makes the calibration ``name`` the active one of its kind and returns it.

        A tool calibration also sets the controller's tool: that needs the lease and a robot
        no operation holds (FAILED_PRECONDITION ``LEASE_REQUIRED`` without it).
        """
        request = calibration_service_pb2.ActivateCalibrationRequest(
            name=calibration_name(name))
        return self._calibration.ActivateCalibration(
            request, timeout=self.timeout_s, metadata=self._command_metadata()).calibration

    @_translate_errors
    def delete_calibration(self, name: str) -> None:
        """Deletes the calibration ``name``; FAILED_PRECONDITION for the active one of its
        kind or one that a path, run or reference part used."""
        request = calibration_service_pb2.DeleteCalibrationRequest(name=calibration_name(name))
        self._calibration.DeleteCalibration(request, timeout=self.timeout_s)

    # -- TeachingService -------------------------------------------------------------------

    @_translate_errors
    def create_edge_model(
        self,
        type: Union[int, str],
        region_y_min_mm: float,
        region_y_max_mm: float,
        *,
        edge_model_id: str = "",
        display_name: str = "",
        profile: Optional["sensor_service_pb2.Profile"] = None,
    ) -> "teaching_service_pb2.EdgeModel":
        """Learns an edge model from a profile and the y range of it that holds the feature
        and some of its faces [mm], stores it and returns it (with its sample profile).

        Args:
            type: ``"FILLET"``, ``"CORNER"``, ``"STEP"``, ``"GROOVE"`` or ``"LAP"`` (any case,
                with or without ``EDGE_TYPE_``), or the enum's number.
            region_y_min_mm, region_y_max_mm: The region, ``region_y_max_mm`` above the min.
            edge_model_id: ``[a-z][a-z0-9-]{0,62}``; empty: ``"edge-"`` and the time.
            display_name: A name for people; empty: the id.
            profile: The sample profile; None: the scanner's latest.

        It moves nothing, so it needs no lease.

        Raises:
            CellError: INVALID_ARGUMENT naming the field (``INVALID_ENUM_VALUE`` for a type the
                proto does not define, an empty region); FAILED_PRECONDITION
                ``FEATURE_NOT_LEARNED`` when the region has not the type's shape (the message
                says why); NOT_FOUND ``NO_PROFILE`` before the scanner's first profile;
                ALREADY_EXISTS for an id in use.
        """
        request = teaching_service_pb2.CreateEdgeModelRequest(
            edge_model_id=edge_model_id, display_name=display_name,
            type=_enum(teaching_service_pb2.EdgeType, "EDGE_TYPE_", type),
            region_y_min_mm=region_y_min_mm, region_y_max_mm=region_y_max_mm)
        if profile is not None:
            request.profile.CopyFrom(profile)
        return self._teaching.CreateEdgeModel(request, timeout=self.timeout_s).edge_model

    @_translate_errors
    def get_edge_model(self, name: str) -> "teaching_service_pb2.EdgeModel":
        """The edge model ``name`` (``"edgeModels/{id}"`` or the id), with its sample profile."""
        request = teaching_service_pb2.GetEdgeModelRequest(name=edge_model_name(name))
        return self._teaching.GetEdgeModel(request, timeout=self.timeout_s).edge_model

    def iter_edge_models(self, page_size: int = 0) -> Iterator["teaching_service_pb2.EdgeModel"]:
        """Yields the edge models, oldest first (without their sample profiles), fetching
        further pages as needed.

        Args:
            page_size: Edge models per request, 1 to 1000; 0 lets the server choose (50).
        """
        request = teaching_service_pb2.ListEdgeModelsRequest(page_size=page_size)
        while True:
            try:
                page = self._teaching.ListEdgeModels(request, timeout=self.timeout_s)
            except grpc.RpcError as exc:
                raise CellError.from_rpc_error(exc) from None
            yield from page.edge_models
            if not page.next_page_token:
                return
            request.page_token = page.next_page_token

    def list_edge_models(self, page_size: int = 0) -> List["teaching_service_pb2.EdgeModel"]:
        """All edge models, oldest first, following page tokens; see :meth:`iter_edge_models`."""
        return list(self.iter_edge_models(page_size=page_size))

    @_translate_errors
    def delete_edge_model(self, name: str) -> None:
        """Deletes the edge model ``name``; FAILED_PRECONDITION for one a path was taught with."""
        request = teaching_service_pb2.DeleteEdgeModelRequest(name=edge_model_name(name))
        self._teaching.DeleteEdgeModel(request, timeout=self.timeout_s)

    @_translate_errors
    def locate_edge(
        self,
        edge_model: str,
        profile: Optional["sensor_service_pb2.Profile"] = None,
        search_y_mm: Optional[Tuple[float, float]] = None,
    ) -> "teaching_service_pb2.LocateEdgeResponse":
        """Locates the edge model ``edge_model`` (name or id) in ``profile`` (None: the
        scanner's latest), optionally only in the window ``search_y_mm`` = (y_min, y_max) [mm].

        Returns the response: ``status`` (``EDGE_LOCATE_STATUS_FOUND``, ``NOT_FOUND``,
        ``AMBIGUOUS``, ``OUT_OF_RANGE``; not found is a result, not an error) with ``message``,
        the feature point ``point_y_mm``, ``point_z_mm`` in the laser plane, its
        ``orientation_deg`` and ``score``, every candidate (best first) and the
        ``profile_sequence``.

        Raises:
            CellError: NOT_FOUND for an unknown edge model; INVALID_ARGUMENT naming the field.
        """
        request = teaching_service_pb2.LocateEdgeRequest(edge_model=edge_model_name(edge_model))
        if profile is not None:
            request.profile.CopyFrom(profile)
        if search_y_mm is not None:
            y_min, y_max = search_y_mm
            if not y_max > y_min:
                raise ValueError(f"search_y_mm needs y_min < y_max, got {search_y_mm}")
            request.search_y_min_mm, request.search_y_max_mm = y_min, y_max
        return self._teaching.LocateEdge(request, timeout=self.timeout_s)

    @_translate_errors
    def _start_teaching(self, method: Any, request: Message, detach: bool) -> Any:
        return method(
            request, timeout=self.timeout_s, metadata=self._command_metadata(detach)).operation

    def teach_coarse_path(
        self,
        edge_model: str,
        *,
        path_id: str = "",
        display_name: str = "",
        start_tool_pose: Optional[PoseLike] = None,
        direction: Union[int, str, None] = None,
        spacing_mm: float = 0.0,
        max_length_mm: float = 0.0,
        step_speed_fraction: float = 0.0,
        detach: bool = False,
        progress: Optional[ProgressCallback] = None,
        timeout_s: Optional[float] = None,
    ) -> "teaching_service_pb2.TeachCoarsePathResult":
        """Teaches a coarse path stop and look along the feature ``edge_model`` finds, and
        waits for it; needs the lease and an active laser calibration.

        The arguments are ``TeachCoarsePathRequest``'s (0, empty and None mean the server's
        defaults): ``start_tool_pose`` T_base_tool of the first look (None: where the robot is),
        ``direction`` ``"PLUS_X"`` or ``"MINUS_X"`` (also ``"+x"``, ``"-x"``) along the laser's
        x, ``spacing_mm`` 1 to 50 (10), ``max_length_mm`` up to 10000 (2000),
        ``step_speed_fraction`` (0, 1] (0.25). ``detach``, ``progress`` and ``timeout_s`` as in
        :meth:`await_operation`; an interrupted wait cancels the teach.

        Returns the result: the stored ``path`` (without poses; :meth:`get_path` has them),
        every point as seen, ``stop_reason`` and ``stop_detail``, ``length_mm``, ``cell_time``.

        Raises:
            CellError: INVALID_ARGUMENT naming the field, before anything moves;
                FAILED_PRECONDITION without a laser calibration, for the feature not found at
                the start (``FEATURE_NOT_FOUND``) or without the lease (``LEASE_REQUIRED``);
                NOT_FOUND for an unknown edge model; ABORTED when a device is busy; CANCELLED.
                A failed or cancelled teach stores nothing.
        """
        request = teaching_service_pb2.TeachCoarsePathRequest(
            path_id=path_id, display_name=display_name, edge_model=edge_model_name(edge_model),
            direction=_enum(teaching_service_pb2.TravelDirection, "TRAVEL_DIRECTION_",
                            _words(direction, {"+x": "PLUS_X", "-x": "MINUS_X"}) or 0),
            spacing_mm=spacing_mm, max_length_mm=max_length_mm,
            step_speed_fraction=step_speed_fraction)
        if start_tool_pose is not None:
            request.start_tool_pose.CopyFrom(_pose(start_tool_pose, "start_tool_pose"))
        operation = self._start_teaching(self._teaching.TeachCoarsePath, request, detach)
        return self.await_operation(
            operation, teaching_service_pb2.TeachCoarsePathResult, progress, timeout_s)

    def teach_fine_path(
        self,
        coarse_path: str,
        *,
        path_id: str = "",
        display_name: str = "",
        mode: Union[int, str, None] = None,
        speed_mm_per_s: float = 0.0,
        rate_hz: float = 0.0,
        spacing_mm: float = 0.0,
        smoothing_mm: float = 0.0,
        look_spacing_mm: float = 0.0,
        direction: Union[int, str, None] = None,
        detach: bool = False,
        progress: Optional[ProgressCallback] = None,
        timeout_s: Optional[float] = None,
    ) -> "teaching_service_pb2.TeachFinePathResult":
        """Teaches a fine path along the coarse path ``coarse_path`` (name or id) and waits for
        it; needs the lease and an active laser calibration.

        The arguments are ``TeachFinePathRequest``'s (0, empty and None mean the server's
        defaults): ``mode`` ``"CONTINUOUS"`` (default; blended motion, the scanner
        free-running, paired scans) or ``"STOP_AND_LOOK"`` (also ``"stop-and-look"``);
        continuous: ``speed_mm_per_s`` (0, 100] (10), ``rate_hz`` (500); ``spacing_mm`` of the
        fine poses (0.01, 50] (0.5), ``smoothing_mm`` (spacing, 50]; stop and look:
        ``look_spacing_mm`` [0.1, 10] (0.5); ``direction`` of the laser's x along the path,
        ``"PLUS_X"`` (default) or ``"MINUS_X"``: as the coarse path was taught. ``detach``,
        ``progress`` and ``timeout_s`` as in :meth:`teach_coarse_path`.

        Returns the result: the stored ``path`` (without poses), the profiles' counts (paired,
        unpaired, dropped, located, outliers), the residuals, the largest gap, ``length_mm``,
        ``max_pose_delay``, ``cell_time`` and ``measuring_time``.

        Raises:
            CellError: as :meth:`teach_coarse_path`; UNAVAILABLE when the scanner fails on the
                way; UNIMPLEMENTED from a server without fine teaching.
        """
        request = teaching_service_pb2.TeachFinePathRequest(
            path_id=path_id, display_name=display_name, coarse_path=path_name(coarse_path),
            mode=_enum(teaching_service_pb2.FineTeachMode, "FINE_TEACH_MODE_",
                       _words(mode, {}) or 0),
            speed_mm_per_s=speed_mm_per_s, rate_hz=rate_hz, spacing_mm=spacing_mm,
            smoothing_mm=smoothing_mm, look_spacing_mm=look_spacing_mm,
            direction=_enum(teaching_service_pb2.TravelDirection, "TRAVEL_DIRECTION_",
                            _words(direction, {"+x": "PLUS_X", "-x": "MINUS_X"}) or 0))
        operation = self._start_teaching(self._teaching.TeachFinePath, request, detach)
        return self.await_operation(
            operation, teaching_service_pb2.TeachFinePathResult, progress, timeout_s)

    # -- manual teaching ---------------------------------------------------------------------

    @_translate_errors
    def create_teaching_session(
        self, edge_model: str, session_id: str = ""
    ) -> "teaching_service_pb2.TeachingSession":
        """Starts a manual teaching session (``teachingSessions/{id}``, in the server's memory)
        with the edge model ``edge_model``; needs an active laser calibration."""
        request = teaching_service_pb2.CreateTeachingSessionRequest(
            teaching_session_id=session_id, edge_model=edge_model_name(edge_model))
        return self._teaching.CreateTeachingSession(
            request, timeout=self.timeout_s).teaching_session

    @_translate_errors
    def get_teaching_session(self, name: str) -> "teaching_service_pb2.TeachingSession":
        """The session ``name`` with its recorded points and its last look."""
        request = teaching_service_pb2.GetTeachingSessionRequest(name=session_name(name))
        return self._teaching.GetTeachingSession(request, timeout=self.timeout_s).teaching_session

    @_translate_errors
    def delete_teaching_session(self, name: str) -> None:
        """Abandons the session ``name``; nothing is stored."""
        request = teaching_service_pb2.DeleteTeachingSessionRequest(name=session_name(name))
        self._teaching.DeleteTeachingSession(request, timeout=self.timeout_s)

    @_translate_errors
    def locate_in_session(self, name: str) -> "teaching_service_pb2.SessionLook":
        """Takes a profile now with its latched pose and locates the feature: the session's
        look (``status``, every candidate in the laser plane and the base frame,
        ``chosen_candidate``, -1 while an ambiguous look waits for :meth:`choose_candidate`).
        Needs the lease."""
        request = teaching_service_pb2.LocateInSessionRequest(name=session_name(name))
        return self._teaching.LocateInSession(
            request, timeout=self.timeout_s, metadata=self._command_metadata()).look

    @_translate_errors
    def choose_candidate(self, name: str, candidate_index: int) -> "teaching_service_pb2.SessionLook":
        """Chooses candidate ``candidate_index`` of the session's last look."""
        request = teaching_service_pb2.ChooseCandidateRequest(
            name=session_name(name), candidate_index=candidate_index)
        return self._teaching.ChooseCandidate(request, timeout=self.timeout_s).look

    def align_sensor(
        self,
        name: str,
        *,
        pass_half_length_mm: float = 0.0,
        keep_position: bool = False,
        progress: Optional[ProgressCallback] = None,
        timeout_s: Optional[float] = None,
    ) -> "teaching_service_pb2.AlignSensorResult":
        """Aligns the sensor so that the laser plane is perpendicular to the path (a short
        pass along the laser's x, ``pass_half_length_mm`` each way, 0 meaning 4) and waits; the
        laser turns about its y and z and, unless ``keep_position``, moves the feature to the
        edge model's sample place. Needs the lease. The result's ``look`` is the session's."""
        request = teaching_service_pb2.AlignSensorRequest(
            name=session_name(name), pass_half_length_mm=pass_half_length_mm,
            keep_position=keep_position)
        operation = self._start_teaching(self._teaching.AlignSensor, request, False)
        return self.await_operation(
            operation, teaching_service_pb2.AlignSensorResult, progress, timeout_s)

    @_translate_errors
    def record_point(
        self,
        name: str,
        orientation: Union[int, str, None] = None,
        rotation_deg: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> "teaching_service_pb2.RecordPointResponse":
        """Records the last look's feature point (its chosen candidate), keeping the
        ``orientation`` ``"FEATURE"`` (default) or ``"TOOL"``, turned by ``rotation_deg`` about
        its x, then y, then z."""
        rx, ry, rz = rotation_deg
        request = teaching_service_pb2.RecordPointRequest(
            name=session_name(name),
            orientation=_enum(teaching_service_pb2.RecordOrientation, "RECORD_ORIENTATION_",
                              orientation or 0),
            rotation_x_deg=rx, rotation_y_deg=ry, rotation_z_deg=rz)
        return self._teaching.RecordPoint(request, timeout=self.timeout_s)

    @_translate_errors
    def finish_teaching_session(
        self, name: str, path_id: str = "", display_name: str = ""
    ) -> "teaching_service_pb2.Path":
        """Stores the session's points as a coarse path (returned with its poses) and ends
        the session."""
        request = teaching_service_pb2.FinishTeachingSessionRequest(
            name=session_name(name), path_id=path_id, display_name=display_name)
        return self._teaching.FinishTeachingSession(request, timeout=self.timeout_s).path

    @_translate_errors
    def get_path(self, name: str) -> "teaching_service_pb2.Path":
        """The path ``name`` (``"paths/{id}"`` or the id) with its poses (``feature_poses``,
        T_base_feature)."""
        request = teaching_service_pb2.GetPathRequest(name=path_name(name))
        return self._teaching.GetPath(request, timeout=self.timeout_s + 30.0).path

    def iter_paths(
        self, kind: Union[int, str, None] = None, page_size: int = 0
    ) -> Iterator["teaching_service_pb2.Path"]:
        """Yields the paths, oldest first (without their poses), optionally of one ``kind``
        (``"COARSE"`` or ``"FINE"``), fetching further pages as needed.

        Args:
            page_size: Paths per request, 1 to 1000; 0 lets the server choose (50).
        """
        request = teaching_service_pb2.ListPathsRequest(
            kind=_enum(teaching_service_pb2.PathKind, "PATH_KIND_", kind or 0),
            page_size=page_size)
        while True:
            try:
                page = self._teaching.ListPaths(request, timeout=self.timeout_s)
            except grpc.RpcError as exc:
                raise CellError.from_rpc_error(exc) from None
            yield from page.paths
            if not page.next_page_token:
                return
            request.page_token = page.next_page_token

    def list_paths(
        self, kind: Union[int, str, None] = None, page_size: int = 0
    ) -> List["teaching_service_pb2.Path"]:
        """All paths (of ``kind``), oldest first, following page tokens; see
        :meth:`iter_paths`."""
        return list(self.iter_paths(kind=kind, page_size=page_size))

    @_translate_errors
    def delete_path(self, name: str) -> None:
        """Deletes the path ``name``; FAILED_PRECONDITION for one a run executed."""
        request = teaching_service_pb2.DeletePathRequest(name=path_name(name))
        self._teaching.DeletePath(request, timeout=self.timeout_s)

    def export_path(
        self, name: str, format: str, out_path: Union[str, "os.PathLike[str]"]
    ) -> "teaching_service_pb2.Path":
        """Writes the path ``name`` with its poses to the file ``out_path`` in ``format``
        (``"csv"``, ``"json"`` or ``"ply"``: :mod:`cellclient.path_export`, the same files as
        ``cellctl path export``) and returns the path.

        Raises:
            CellError: NOT_FOUND for an unknown path.
            ValueError: another format (before anything is fetched or written).
            OSError: the file cannot be written.
        """
        if format.lower() not in PATH_EXPORT_FORMATS:
            raise ValueError(
                f"format {format!r} is not one of {', '.join(PATH_EXPORT_FORMATS)}")
        path = self.get_path(name)
        with open(out_path, "w", encoding="utf-8", newline="\n") as out:
            write_path(path, format, out)
        return path

    # -- LocalisationService -----------------------------------------------------------------

    @_translate_errors
    def _start_localisation(self, method: Any, request: Message, detach: bool) -> Any:
        return method(
            request, timeout=self.timeout_s, metadata=self._command_metadata(detach)).operation

    def create_reference_part(
        self,
        *,
        reference_part_id: str = "",
        display_name: str = "",
        paths: Sequence[str] = (),
        part_pose: Optional[PoseLike] = None,
        key_areas: Sequence["localisation_service_pb2.KeyArea"] = (),
        sweep_speed_mm_per_s: float = 0.0,
        detach: bool = False,
        progress: Optional[ProgressCallback] = None,
        timeout_s: Optional[float] = None,
    ) -> "localisation_service_pb2.CreateReferencePartResult":
        """Teaches a reference part (``referenceParts/{id}``) on the sample part and waits for
        it: its key areas are swept with the laser, every profile paired with its latched pose,
        and the scans stored in the part frame. Needs the lease and an active laser calibration.

        The arguments are ``CreateReferencePartRequest``'s (0, empty and None mean the server's
        defaults): ``reference_part_id`` ``[a-z][a-z0-9-]{0,62}`` (empty: ``"part-"`` and the
        time); ``paths`` taught on the part (names or ids), none with a reference part yet: they
        are linked to it, and the first gives the defaults; ``part_pose`` T_base_part (None: at
        the first path's first point, z up, x towards its last point); ``key_areas`` 2 to 4
        (:func:`make_key_area`; none: ``"start"``, ``"middle"`` and ``"end"`` along the first
        path); ``paths`` may be empty when both ``part_pose`` and ``key_areas`` are given;
        ``sweep_speed_mm_per_s`` [1, 100] (20). ``detach``, ``progress`` and ``timeout_s`` as in
        :meth:`await_operation`; an interrupted wait cancels the teach.

        Returns the result: the stored ``reference_part`` (without its scans), each key area as
        scanned (``scans``: profiles, unpaired, points), the ``linked_paths``, the
        ``condition`` (the key areas' weakest direction against the strongest) and the
        ``cell_time``.

        Raises:
            CellError: INVALID_ARGUMENT naming the field (``REQUIRED_FIELD_MISSING`` for
                ``paths``, ``INVALID_KEY_AREA``), before anything moves; FAILED_PRECONDITION
                without a laser calibration, without the lease (``LEASE_REQUIRED``), for a path
                linked already (``PATH_HAS_REFERENCE_PART``), an area out of reach
                (``KEY_AREA_UNREACHABLE``), one that saw too little of the part
                (``KEY_AREA_NOT_SEEN``) or areas that leave the part free
                (``KEY_AREAS_DEGENERATE``); NOT_FOUND for an unknown path; ALREADY_EXISTS for
                an id in use; ABORTED when a device is busy; CANCELLED. A cancelled or failed
                teach stores nothing.
        """
        request = localisation_service_pb2.CreateReferencePartRequest(
            reference_part_id=reference_part_id, display_name=display_name,
            paths=[path_name(p) for p in paths], key_areas=list(key_areas),
            sweep_speed_mm_per_s=sweep_speed_mm_per_s)
        if part_pose is not None:
            request.part_pose.CopyFrom(_pose(part_pose, "part_pose"))
        operation = self._start_localisation(
            self._localisation.CreateReferencePart, request, detach)
        return self.await_operation(
            operation, localisation_service_pb2.CreateReferencePartResult, progress, timeout_s)

    @_translate_errors
    def get_reference_part(
        self, name: str, include_scans: bool = False
    ) -> "localisation_service_pb2.ReferencePart":
        """The reference part ``name`` (``"referenceParts/{id}"`` or the id) with its key areas;
        with ``include_scans`` also its ``reference_scans`` (the stored "CSCN" form, megabytes:
        the client takes messages of any size)."""
        request = localisation_service_pb2.GetReferencePartRequest(
            name=reference_part_name(name), include_scans=include_scans)
        timeout = self.timeout_s + (30.0 if include_scans else 0.0)
        return self._localisation.GetReferencePart(request, timeout=timeout).reference_part

    def iter_reference_parts(
        self, page_size: int = 0
    ) -> Iterator["localisation_service_pb2.ReferencePart"]:
        """Yields the reference parts, oldest first (without their scans), fetching further
        pages as needed.

        Args:
            page_size: Reference parts per request, 1 to 1000; 0 lets the server choose (50).
        """
        request = localisation_service_pb2.ListReferencePartsRequest(page_size=page_size)
        while True:
            try:
                page = self._localisation.ListReferenceParts(request, timeout=self.timeout_s)
            except grpc.RpcError as exc:
                raise CellError.from_rpc_error(exc) from None
            yield from page.reference_parts
            if not page.next_page_token:
                return
            request.page_token = page.next_page_token

    def list_reference_parts(
        self, page_size: int = 0
    ) -> List["localisation_service_pb2.ReferencePart"]:
        """All reference parts, oldest first, following page tokens; see
        :meth:`iter_reference_parts`."""
        return list(self.iter_reference_parts(page_size=page_size))

    @_translate_errors
    def delete_reference_part(self, name: str) -> None:
        """Deletes the reference part ``name``; FAILED_PRECONDITION for one a path or a
        localisation refers to."""
        request = localisation_service_pb2.DeleteReferencePartRequest(
            name=reference_part_name(name))
        self._localisation.DeleteReferencePart(request, timeout=self.timeout_s)

    def localise_part(
        self,
        reference_part: str,
        *,
        localisation_id: str = "",
        coarse_part_pose: Optional[PoseLike] = None,
        max_rms_mm: float = 0.0,
        min_inlier_fraction: float = 0.0,
        min_area_inlier_fraction: float = 0.0,
        min_condition: float = 0.0,
        sweep_speed_mm_per_s: float = 0.0,
        max_rounds: int = 0,
        rescan_threshold_mm: float = 0.0,
        detach: bool = False,
        progress: Optional[ProgressCallback] = None,
        timeout_s: Optional[float] = None,
    ) -> "localisation_service_pb2.LocalisePartResult":
        """Localises the part against the reference part ``reference_part`` (name or id) and
        waits for it: the key areas swept from the coarse pose, registered to the reference's
        scans, swept again from the found pose when it moved them, the quality gate, and the
        record (``localisations/{id}``) stored. Needs the lease and an active laser
        calibration.

        The arguments are ``LocalisePartRequest``'s (0, empty and None mean the server's
        defaults): ``localisation_id`` ``[a-z][a-z0-9-]{0,62}`` (empty: ``"loc-"`` and the
        time); ``coarse_part_pose`` where the part frame is believed to be, T_base_part (X, Y
        and the rotation about Z matter; None: the overhead camera gives it); the gate:
        ``max_rms_mm`` (0, 10] (0.08), ``min_inlier_fraction`` [0, 1] (0.5),
        ``min_area_inlier_fraction`` [0, 1] (0.6), ``min_condition`` (0, 1) (0.001);
        ``sweep_speed_mm_per_s`` [1, 100] (20); ``max_rounds`` [1, 4] (2) of scan and
        registration, a further one when the last moved a key area by more than
        ``rescan_threshold_mm`` (0.3). ``detach``, ``progress`` and ``timeout_s`` as in
        :meth:`await_operation`; an interrupted wait cancels the localisation.

        Returns the result: the stored ``localisation`` (``part_pose`` found, ``rms_mm``,
        ``inlier_fraction``, ``iterations``, ``condition``, the correction of the coarse pose,
        ``coarse_source`` and ``coarse_score``), every round and each key area's fit
        (``key_area_fits``), and the ``cell_time``.

        Raises:
            CellError: INVALID_ARGUMENT naming the field, before anything moves; NOT_FOUND for
                an unknown reference part; FAILED_PRECONDITION without the lease
                (``LEASE_REQUIRED``), without a laser calibration, without a coarse pose the
                camera could give (``COARSE_POSE_UNAVAILABLE``), for a sweep out of reach
                (``KEY_AREA_UNREACHABLE``), scans that do not register
                (``LOCALISATION_FAILED``) or a match that fails the gate
                (``LOCALISATION_POOR_MATCH``, the figures in the message); ABORTED when a
                device is busy; CANCELLED. Nothing is stored unless it succeeds.
        """
        request = localisation_service_pb2.LocalisePartRequest(
            localisation_id=localisation_id, reference_part=reference_part_name(reference_part),
            gate=localisation_service_pb2.LocalisationGate(
                max_rms_mm=max_rms_mm, min_inlier_fraction=min_inlier_fraction,
                min_area_inlier_fraction=min_area_inlier_fraction, min_condition=min_condition),
            sweep_speed_mm_per_s=sweep_speed_mm_per_s, max_rounds=max_rounds,
            rescan_threshold_mm=rescan_threshold_mm)
        if coarse_part_pose is not None:
            request.coarse_part_pose.CopyFrom(_pose(coarse_part_pose, "coarse_part_pose"))
        operation = self._start_localisation(self._localisation.LocalisePart, request, detach)
        return self.await_operation(
            operation, localisation_service_pb2.LocalisePartResult, progress, timeout_s)

    @_translate_errors
    def get_localisation(self, name: str) -> "localisation_service_pb2.Localisation":
        """The localisation record ``name`` (``"localisations/{id}"`` or the id)."""
        request = localisation_service_pb2.GetLocalisationRequest(name=localisation_name(name))
        return self._localisation.GetLocalisation(request, timeout=self.timeout_s).localisation

    @_translate_errors
    def delete_localisation(self, name: str) -> None:
        """Deletes the localisation record ``name``; FAILED_PRECONDITION for one a run was
        moved by."""
        request = localisation_service_pb2.DeleteLocalisationRequest(name=localisation_name(name))
        self._localisation.DeleteLocalisation(request, timeout=self.timeout_s)

    def iter_localisations(
        self, reference_part: Optional[str] = None, page_size: int = 0
    ) -> Iterator["localisation_service_pb2.Localisation"]:
        """Yields the localisation records, oldest first, optionally only those of
        ``reference_part`` (name or id), fetching further pages as needed.

        Args:
            page_size: Records per request, 1 to 1000; 0 lets the server choose (50).
        """
        request = localisation_service_pb2.ListLocalisationsRequest(
            reference_part=reference_part_name(reference_part) if reference_part else "",
            page_size=page_size)
        while True:
            try:
                page = self._localisation.ListLocalisations(request, timeout=self.timeout_s)
            except grpc.RpcError as exc:
                raise CellError.from_rpc_error(exc) from None
            yield from page.localisations
            if not page.next_page_token:
                return
            request.page_token = page.next_page_token

    def list_localisations(
        self, reference_part: Optional[str] = None, page_size: int = 0
    ) -> List["localisation_service_pb2.Localisation"]:
        """All localisation records (of ``reference_part``), oldest first, following page
        tokens; see :meth:`iter_localisations`."""
        return list(self.iter_localisations(reference_part=reference_part, page_size=page_size))

    def transfer_path(
        self,
        path: str,
        localisation: str,
        out_path: Optional[Union[str, "os.PathLike[str]"]] = None,
    ) -> List["geometry_pb2.Pose"]:
        """The path ``path`` (name or id), taught on a reference part, moved onto the part of
        the localisation ``localisation`` (name or id, against that reference part): its poses
        T_base_feature in the base frame. With ``out_path`` they are also written there as a
        csv (:mod:`cellclient.path_export`; the same file as ``cellctl part transfer --out``).

        Raises:
            CellError: NOT_FOUND for an unknown path or localisation; FAILED_PRECONDITION
                ``PATH_NOT_ON_REFERENCE_PART`` when the path was not taught on the
                localisation's reference part.
            OSError: the file cannot be written.
        """
        request = localisation_service_pb2.TransferPathRequest(
            path=path_name(path), localisation=localisation_name(localisation))
        try:
            response = self._localisation.TransferPath(request, timeout=self.timeout_s + 30.0)
        except grpc.RpcError as exc:
            raise CellError.from_rpc_error(exc) from None
        poses = list(response.feature_poses)
        if out_path is not None:
            moved = teaching_service_pb2.Path(
                name=request.path, pose_count=len(poses), feature_poses=poses)
            with open(out_path, "w", encoding="utf-8", newline="\n") as out:
                write_path(moved, "csv", out)
        return poses

    def capture_table_background(
        self,
        *,
        table_background_id: str = "",
        detach: bool = False,
        progress: Optional[ProgressCallback] = None,
        timeout_s: Optional[float] = None,
    ) -> "localisation_service_pb2.CaptureTableBackgroundResult":
        """Takes the overhead camera's image of the empty table (the tool parked out of view),
        the background the overhead camera's coarse pose tells the part from, and waits for it;
        the newest one is used. Needs the lease and an active overhead calibration.
        ``table_background_id``: ``[a-z][a-z0-9-]{0,62}`` (empty: ``"bg-"`` and the time);
        ``detach``, ``progress`` and ``timeout_s`` as in :meth:`await_operation`.

        Returns the result: the stored ``table_background`` (name, image size, calibration).

        Raises:
            CellError: FAILED_PRECONDITION without an active overhead calibration or the lease;
                ABORTED when the robot is busy; CANCELLED; UNIMPLEMENTED from a server without
                it.
        """
        request = localisation_service_pb2.CaptureTableBackgroundRequest(
            table_background_id=table_background_id)
        operation = self._start_localisation(
            self._localisation.CaptureTableBackground, request, detach)
        return self.await_operation(
            operation, localisation_service_pb2.CaptureTableBackgroundResult, progress,
            timeout_s)

    # -- ExecutionService ------------------------------------------------------------------

    @_translate_errors
    def _start_execution(self, request: Message, detach: bool) -> "operation_pb2.Operation":
        # A given path can be many poses, and every target is checked for reach before the
        # operation starts.
        return self._execution.ExecutePath(
            request, timeout=self.timeout_s + 30.0,
            metadata=self._command_metadata(detach)).operation

    def execute_path(
        self,
        path: Optional[str] = None,
        *,
        given_path: Optional[GivenPathLike] = None,
        localisation: Optional[str] = None,
        speed_mm_per_s: float = 0.0,
        mode: Union[int, str, None] = None,
        tool: Union[int, str, None] = None,
        blend_radius_mm: float = 0.0,
        approach_mm: float = 0.0,
        rate_hz: float = 0.0,
        edge_model: Optional[str] = None,
        run_id: str = "",
        wait: bool = True,
        progress: Optional[ProgressCallback] = None,
        detach: bool = False,
        timeout_s: Optional[float] = None,
    ) -> Union["execution_service_pb2.ExecutePathResult", "operation_pb2.Operation"]:
        """Executes a path with the tool while the laser, looking ahead of it, measures the
        tracking error, and (``wait``) waits for it. Needs the lease and an active laser
        calibration; the run (``runs/{id}``) is stored whatever its end once the tool moved.

        Exactly one of ``path``, a taught path (name or id), and ``given_path``, a path given in
        full: a ``GivenPath`` or ``(label, poses)``, the poses T_base_feature (messages or 7
        numbers each; 2 to 100000, at most 50 mm apart), in the base frame.

        The other arguments are ``ExecutePathRequest``'s (0, empty and None mean the server's
        defaults): ``localisation`` (name or id) moves a taught path onto that localised part
        (not with a given path); ``speed_mm_per_s`` of the tool tip (0, 100] (10); ``mode``
        ``"BLENDED"`` (default) or ``"POINT_TO_POINT"`` (also ``"point-to-point"``); ``tool``
        ``"CALIBRATION"`` (default: the active tool calibration) or ``"DRAWING"``;
        ``blend_radius_mm`` [0, 25] (a third of the poses' median spacing, at most 3 mm);
        ``approach_mm`` [5, 200] (30); ``rate_hz`` of the measurement (the speed over 0.1 mm,
        within [10, 250]); ``edge_model`` (name or id; None: the path's own); ``run_id``
        ``[a-z][a-z0-9-]{0,62}`` (empty: ``"run-"`` and the time). ``progress``, ``detach`` and
        ``timeout_s`` as in :meth:`await_operation`; an interrupted wait cancels the execution.

        Returns, with ``wait``, the result: the stored ``run`` with its samples (the tracking
        error along the path, ordered by ``s_mm``) and its ``tracking_error`` summary, and the
        ``profile_count``, ``located_count`` and ``unpaired_count``; without, the
        ``execute_path`` operation at once (its response an ``ExecutePathResult``: follow it with
        :meth:`stream_tracking_error` and :meth:`await_operation`, inside the lease's block unless
        ``detach``).

        Raises:
            ValueError: neither or both of ``path`` and ``given_path``.
            CellError: INVALID_ARGUMENT naming the field, before anything moves; NOT_FOUND for
                an unknown path, localisation or edge model; FAILED_PRECONDITION without the
                lease (``LEASE_REQUIRED``), without a laser or tool calibration, for a path out
                of reach (``PATH_UNREACHABLE``, naming the first unreachable pose); ABORTED when
                a device is busy; CANCELLED.
        """
        if (path is None) == (given_path is None):
            raise ValueError("give exactly one of path and given_path")
        request = execution_service_pb2.ExecutePathRequest(
            run_id=run_id,
            localisation=localisation_name(localisation) if localisation else "",
            mode=_enum(execution_service_pb2.MotionMode, "MOTION_MODE_", _words(mode, {}) or 0),
            speed_mm_per_s=speed_mm_per_s,
            tool=_enum(execution_service_pb2.ToolSource, "TOOL_SOURCE_", _words(tool, {}) or 0),
            blend_radius_mm=blend_radius_mm, approach_mm=approach_mm, rate_hz=rate_hz,
            edge_model=edge_model_name(edge_model) if edge_model else "")
        if path is not None:
            request.path = path_name(path)
        else:
            request.given_path.CopyFrom(_given_path(given_path))  # type: ignore[arg-type]
        operation = self._start_execution(request, detach)
        if not wait:
            return operation
        return self.await_operation(
            operation, execution_service_pb2.ExecutePathResult, progress, timeout_s)

    @_translate_errors
    def get_run(self, name: str, include_samples: bool = False) -> "execution_service_pb2.Run":
        """The run ``name`` (``"runs/{id}"`` or the id): what was executed with what, how it
        ended and its ``tracking_error`` summary; with ``include_samples`` also its series
        (``samples``, ordered by ``s_mm``)."""
        request = execution_service_pb2.GetRunRequest(
            name=run_name(name), include_samples=include_samples)
        timeout = self.timeout_s + (30.0 if include_samples else 0.0)
        return self._execution.GetRun(request, timeout=timeout).run

    def iter_runs(
        self, path: Optional[str] = None, page_size: int = 0
    ) -> Iterator["execution_service_pb2.Run"]:
        """Yields the runs, oldest first (without their series), optionally only those of
        ``path`` (name or id), fetching further pages as needed.

        Args:
            page_size: Runs per request, 1 to 1000; 0 lets the server choose (50).
        """
        request = execution_service_pb2.ListRunsRequest(
            path=path_name(path) if path else "", page_size=page_size)
        while True:
            try:
                page = self._execution.ListRuns(request, timeout=self.timeout_s)
            except grpc.RpcError as exc:
                raise CellError.from_rpc_error(exc) from None
            yield from page.runs
            if not page.next_page_token:
                return
            request.page_token = page.next_page_token

    def list_runs(
        self, path: Optional[str] = None, page_size: int = 0
    ) -> List["execution_service_pb2.Run"]:
        """All runs (of ``path``), oldest first, following page tokens; see
        :meth:`iter_runs`."""
        return list(self.iter_runs(path=path, page_size=page_size))

    def stream_tracking_error(
        self,
        operation: Union[str, "operation_pb2.Operation", None] = None,
        timeout_s: Optional[float] = None,
    ) -> Iterator["execution_service_pb2.StreamTrackingErrorResponse"]:
        """Yields the running execution's tracking error as it is measured: each response has
        the ``samples`` measured since the last (every sample once, in order of ``s_mm``), the
        arc length the tool reached (``tool_s_mm``) and the ``path_length_mm``. It ends when the
        execution ends. Breaking out of the loop or closing the generator cancels the stream.

        The call starts at the first ``next()``; the server sends every sample from the
        execution's start, so nothing is missed by starting it after :meth:`execute_path`
        returned its operation.

        Args:
            operation: The execution's operation (an ``Operation``, its name or its id); None:
                the one running.
            timeout_s: Deadline of the whole stream; None streams without one.

        Raises:
            CellError: NOT_FOUND (``NO_EXECUTION_RUNNING``) when no execution runs or the
                operation is not a running one; INVALID_ARGUMENT for a malformed name.
        """
        named = "" if operation is None or operation == "" else operation_name(operation)
        request = execution_service_pb2.StreamTrackingErrorRequest(operation=named)
        stream = self._execution.StreamTrackingError(request, timeout=timeout_s)
        try:
            for message in stream:
                yield message
        except grpc.RpcError as exc:
            raise CellError.from_rpc_error(exc) from None
        finally:
            stream.cancel()  # no-op once the stream has ended

    # -- SimService (the mock cell only) --------------------------------------------------

    @_translate_errors
    def get_robot_truth(self) -> "sim_service_pb2.GetRobotTruthResponse":
        """The simulated arm's true flange and tool pose beside the reported state."""
        return self._sim.GetRobotTruth(
            sim_service_pb2.GetRobotTruthRequest(), timeout=self.timeout_s)

    @_translate_errors
    def inject_robot_fault(
        self,
        fault: Union[int, str],
        latency_ms: int = 0,
        window_ms: int = 0,
        reason: str = "",
    ) -> "robot_service_pb2.RobotState":
        """Injects a robot fault: ``"PROTECTIVE_STOP"`` (with ``reason``),
        ``"EMERGENCY_STOP_PRESS"``, ``"EMERGENCY_STOP_RELEASE"``, ``"LINK_LOSS"``,
        ``"LINK_RESTORE"`` or ``"LATENCY_SPIKE"`` (latched poses ``latency_ms`` late for
        ``window_ms``). Returns the controller's state after it."""
        request = sim_service_pb2.InjectRobotFaultRequest(
            fault=_enum(sim_service_pb2.RobotFault, "ROBOT_FAULT_", fault),
            latency_ms=latency_ms, window_ms=window_ms, reason=reason)
        return self._sim.InjectRobotFault(request, timeout=self.timeout_s).state

    @_translate_errors
    def get_sim_clock(self) -> "sim_service_pb2.SimClock":
        """The simulated clock: time, cycles, rate."""
        return self._sim.GetSimClock(
            sim_service_pb2.GetSimClockRequest(), timeout=self.timeout_s).clock

    @_translate_errors
    def set_sim_clock(
        self, real_time_factor: float = 1.0, free_running: bool = False
    ) -> "sim_service_pb2.SimClock":
        """Sets the simulated clock's rate (0 pauses it) or lets it run ``free_running``."""
        request = sim_service_pb2.SetSimClockRequest(
            real_time_factor=real_time_factor, free_running=free_running)
        return self._sim.SetSimClock(request, timeout=self.timeout_s).clock

    @_translate_errors
    def step_sim_clock(self, cycles: int) -> "sim_service_pb2.SimClock":
        """Advances a paused clock by ``cycles`` controller cycles."""
        request = sim_service_pb2.StepSimClockRequest(cycles=cycles)
        return self._sim.StepSimClock(request, timeout=self.timeout_s + 60.0).clock

    @_translate_errors
    def get_sensor_truth(self) -> "sim_service_pb2.GetSensorTruthResponse":
        """True mountings, camera poses and intrinsics, the part pose and the ball."""
        return self._sim.GetSensorTruth(
            sim_service_pb2.GetSensorTruthRequest(), timeout=self.timeout_s)

    @_translate_errors
    def get_feature_curve(self) -> "sim_service_pb2.GetFeatureCurveResponse":
        """The placed part's true feature curve(s), in the part frame and the world."""
        return self._sim.GetFeatureCurve(
            sim_service_pb2.GetFeatureCurveRequest(), timeout=self.timeout_s)

    @_translate_errors
    def place_part(
        self, world_part_pose: Optional[PoseLike] = None, random_seed: Optional[int] = None
    ) -> "geometry_pb2.Pose":
        """Puts the part at ``world_part_pose`` or at a seeded random pose; returns
        T_world_part."""
        if (world_part_pose is None) == (random_seed is None):
            raise ValueError("give exactly one of world_part_pose and random_seed")
        request = sim_service_pb2.PlacePartRequest()
        if world_part_pose is not None:
            request.world_part_pose.CopyFrom(_pose(world_part_pose, "world_part_pose"))
        else:
            request.random_seed = random_seed  # type: ignore[assignment]
        return self._sim.PlacePart(request, timeout=self.timeout_s).world_part_pose

    @_translate_errors
    def inject_scanner_fault(
        self, fault: Union[int, str], duration_ms: int = 0, noise_sigma_mm: float = 0.0
    ) -> None:
        """Injects a scanner fault: ``"DISCONNECT"``, ``"RECONNECT"``, ``"DROPOUT_BURST"``
        (``duration_ms``) or ``"NOISE_LEVEL"`` (``noise_sigma_mm``; negative restores)."""
        request = sim_service_pb2.InjectScannerFaultRequest(
            fault=_enum(sim_service_pb2.ScannerFault, "SCANNER_FAULT_", fault),
            duration_ms=duration_ms, noise_sigma_mm=noise_sigma_mm)
        self._sim.InjectScannerFault(request, timeout=self.timeout_s)
