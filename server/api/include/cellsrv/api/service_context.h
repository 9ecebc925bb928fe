#pragma once

// What every service handler shares: the Cell, the call gate (shutdown), the operation result
// registry, and the reading of request metadata.

#include <cstdint>
#include <string>

#include <grpcpp/grpcpp.h>

#include "cellsrv/api/operation_results.h"
#include "cellsrv/api/status.h"
#include "cellsrv/cell/cell.h"
#include "cellsrv/storage/resources.h"

namespace cellsrv::api {

/// Request metadata: the control lease id (from CellService.KeepControl).
inline constexpr char kLeaseIdMetadata[] = "cell-lease-id";
/// Request metadata: "true" or "1" starts a long operation detached from the lease (where the
/// configuration allows it).
inline constexpr char kLeaseDetachMetadata[] = "cell-lease-detach";

struct ServiceContext {
  Cell& cell;
  CallGate& gate;
  const OperationResults& results;
};

/// The lease id and detach flag of a request (empty and false when absent). Throws Error
/// kInvalidArgument (field `cell-lease-detach`) for a detach value other than true/false/1/0.
CommandContext CommandFrom(const grpc::ServerContext& context);

/// Validates a stream request's `max_messages` (0: unlimited; the whole int64 range is taken
/// as it is, never narrowed) and returns it.
std::int64_t StreamLimit(std::int64_t max_messages);
/// A List request's page; kInvalidArgument INVALID_PAGE_SIZE (field page_size) when negative.
storage::PageRequest PageOf(std::int32_t page_size, const std::string& page_token);

/// Throws Error kUnavailable (SHUTTING_DOWN): a stream or wait that the shutdown ends.
[[noreturn]] void ThrowShuttingDown(const std::string& what);

}  // namespace cellsrv::api
