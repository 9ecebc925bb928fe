#pragma once

// to_proto of the cell's own vocabulary (cell_service.proto).

#include "cell/v1/cell_service.pb.h"
#include "cellsrv/cell/cell.h"

namespace cellsrv::api {

cell::v1::CellKind ToProto(CellKind kind);
cell::v1::CellMode ToProto(CellMode mode);
cell::v1::LifecycleState ToProto(Lifecycle state);
cell::v1::DriverInfo ToProto(const DriverStatus& driver);
/// The state with the drivers, holds and lease; never the lease id.
cell::v1::CellState ToProto(const CellStatus& status, const std::vector<DriverStatus>& drivers);

}  // namespace cellsrv::api
