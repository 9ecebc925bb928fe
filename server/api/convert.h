#pragma once

// to_proto / from_proto between the server core's types and the wire (cell.v1). The only file
// pair that knows both sides.

#include <google/protobuf/timestamp.pb.h>

#include "cell/v1/cell_service.pb.h"
#include "cell/v1/operation.pb.h"
#include "server/cell/cell.h"

namespace cellsrv::api {

google::protobuf::Timestamp ToProto(SystemTime time);
cell::v1::Operation ToProto(const OperationSnapshot& op);
cell::v1::CellKind ToProto(CellKind kind);
cell::v1::CellMode ToProto(CellMode mode);

}  // namespace cellsrv::api
