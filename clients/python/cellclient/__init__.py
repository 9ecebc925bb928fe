"""Python client of the robot cell server (gRPC API ``cell.v1``).

Quick start::

    from cellclient import CellClient, CellError, unpack_response
    from cell.v1 import cell_service_pb2, robot_service_pb2

    with CellClient("127.0.0.1:50051") as cell:
        print(cell.get_cell_info().server_version)
        op = cell.wait_operation(cell.backup_database().name, timeout_s=30)
        result = unpack_response(op, cell_service_pb2.BackupDatabaseResult)
        print(result.path, result.size_bytes)

        with cell.lease("my-script"):          # the control lease, for commands
            op = cell.move_to(joints_deg=[0, 20, 100, 0, 60, 0])
            op = cell.wait_operation(op.name)  # inside the block: the lease must outlive it
            print(unpack_response(op, robot_service_pb2.MoveToResult).position_error_mm)

Calibrations (``with cell.lease():``; each call waits for its operation)::

    from cellclient import ProgressPrinter, calibration_report

    with CellClient() as cell, cell.lease():
        result = cell.calibrate_laser(progress=ProgressPrinter())
        print(calibration_report(result.calibration))
        print(cell.verify_calibration(kind="LASER").summary)

Teaching (edge models need no lease; the teaching calls wait for their operation)::

    with CellClient() as cell:
        model = cell.create_edge_model("FILLET", -12.0, 12.0, edge_model_id="fillet")
        found = cell.locate_edge("fillet")       # in the scanner's latest profile
        print(found.status, found.point_y_mm, found.point_z_mm, found.orientation_deg)
        with cell.lease():
            coarse = cell.teach_coarse_path("fillet", max_length_mm=100,
                                            progress=ProgressPrinter())
        cell.export_path(coarse.path.name, "csv", "coarse.csv")

Localisation (the reference part and the localisations need the lease and wait)::

    with CellClient() as cell:
        with cell.lease():
            reference = cell.create_reference_part(reference_part_id="block",
                                                   paths=["seam"], progress=ProgressPrinter())
            found = cell.localise_part(
                "block", coarse_part_pose=reference.reference_part.part_pose)
        print(found.localisation.part_pose, found.localisation.rms_mm)
        poses = cell.transfer_path("seam", found.localisation.name)  # T_base_feature

Execution (the lease; ``execute_path`` waits for its operation unless ``wait=False``)::

    from cellclient import plot_tracking_error

    with CellClient() as cell:
        with cell.lease():
            result = cell.execute_path("seam", localisation=found.localisation.name,
                                       speed_mm_per_s=10, progress=ProgressPrinter())
        e = result.run.tracking_error
        print(e.rms_mm, e.max_mm, e.p95_mm, e.covered_length_mm)
        print([r.name for r in cell.list_runs("seam")])
        plot_tracking_error(result.run, "seam.png")    # matplotlib

The generated modules (``cell.v1.*_pb2``, ``google.rpc.*_pb2``, ``grpc_std.*``) come from the
CMake target ``cell_proto_python``; put ``<build>/python`` on ``PYTHONPATH``.
"""

from .client import (
    DEFAULT_ADDRESS,
    CellClient,
    Stream,
    calibration_name,
    default_client_name,
    edge_model_name,
    localisation_name,
    make_key_area,
    make_pose,
    operation_name,
    path_name,
    reference_part_name,
    run_name,
    unpack_response,
)
from .errors import STATUS_DETAILS_KEY, CellError, status_code_from_number
from .lease import LEASE_DETACH_METADATA, LEASE_ID_METADATA, Lease
from .path_export import PATH_EXPORT_FORMATS, POSE_COLUMNS, PoseRow, path_rows, write_path
from .report import (
    ProgressPrinter,
    calibration_report,
    plot_tracking_error,
    rpy_deg,
    standard_deviations,
    verification_report,
)

__all__ = [
    "DEFAULT_ADDRESS",
    "LEASE_DETACH_METADATA",
    "LEASE_ID_METADATA",
    "PATH_EXPORT_FORMATS",
    "POSE_COLUMNS",
    "STATUS_DETAILS_KEY",
    "CellClient",
    "CellError",
    "Lease",
    "PoseRow",
    "ProgressPrinter",
    "Stream",
    "calibration_name",
    "calibration_report",
    "default_client_name",
    "edge_model_name",
    "localisation_name",
    "make_key_area",
    "make_pose",
    "operation_name",
    "path_name",
    "path_rows",
    "plot_tracking_error",
    "reference_part_name",
    "rpy_deg",
    "run_name",
    "standard_deviations",
    "status_code_from_number",
    "unpack_response",
    "verification_report",
    "write_path",
]
