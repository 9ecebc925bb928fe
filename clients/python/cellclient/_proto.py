"""Imports of the generated protobuf and gRPC modules.

The modules are generated at build time by the ``cell_proto_python`` CMake target into
``<build>/python``; that directory must be on ``sys.path`` (usually through ``PYTHONPATH``).
This module is the one place that imports them, so a missing build gives one clear error.
"""

from __future__ import annotations

try:
    from cell.v1 import (
        calibration_service_pb2,
        calibration_service_pb2_grpc,
        cell_service_pb2,
        cell_service_pb2_grpc,
        execution_service_pb2,
        execution_service_pb2_grpc,
        geometry_pb2,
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
    from google.rpc import error_details_pb2, status_pb2
    from grpc_std.health.v1 import health_pb2, health_pb2_grpc
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError(
        "cellclient needs the generated cell.v1 modules: build the CMake target "
        "'cell_proto_python' and put <build>/python on PYTHONPATH "
        f"(original error: {exc})"
    ) from exc

__all__ = [
    "calibration_service_pb2",
    "calibration_service_pb2_grpc",
    "cell_service_pb2",
    "cell_service_pb2_grpc",
    "error_details_pb2",
    "execution_service_pb2",
    "execution_service_pb2_grpc",
    "geometry_pb2",
    "health_pb2",
    "health_pb2_grpc",
    "localisation_service_pb2",
    "localisation_service_pb2_grpc",
    "operation_pb2",
    "operations_service_pb2",
    "operations_service_pb2_grpc",
    "robot_service_pb2",
    "robot_service_pb2_grpc",
    "sensor_service_pb2",
    "sensor_service_pb2_grpc",
    "sim_service_pb2",
    "sim_service_pb2_grpc",
    "status_pb2",
    "teaching_service_pb2",
    "teaching_service_pb2_grpc",
]
