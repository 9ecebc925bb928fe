#pragma once

// Execution's wire forms (cell.v1 execution_service.proto) to and from the core's.

#include <span>

#include "cell/v1/execution_service.pb.h"
#include "cellsrv/cell/execution.h"

namespace cellsrv::api {

/// Throws kInvalidArgument naming the field (an enum value the proto does not define, a bad
/// resource name, a non-unit pose).
ExecuteRequest FromProto(const cell::v1::ExecutePathRequest& request);

cell::v1::TrackingErrorSample ToProto(const storage::TrackingErrorSample& sample);
/// The run, with `samples` as its series (empty: none on the wire).
cell::v1::Run ToProto(const storage::Run& run,
                      std::span<const storage::TrackingErrorSample> samples);
cell::v1::ExecutePathResult ToProto(const ExecuteResult& result);

}  // namespace cellsrv::api
