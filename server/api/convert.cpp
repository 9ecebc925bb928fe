#include "server/api/convert.h"

#include <google/protobuf/empty.pb.h>
#include <google/protobuf/util/time_util.h>
#include <spdlog/spdlog.h>

#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "server/api/status.h"

namespace cellsrv::api {

google::protobuf::Timestamp ToProto(SystemTime time) {
  return google::protobuf::util::TimeUtil::NanosecondsToTimestamp(
      std::chrono::duration_cast<std::chrono::nanoseconds>(time.time_since_epoch()).count());
}

namespace {

// Each operation kind's result type, packed into the Operation's `response` Any.
void PackResponse(const OperationSnapshot& op, google::protobuf::Any* out) {
  if (!op.response.has_value()) {
    out->PackFrom(google::protobuf::Empty());
  } else if (const auto* backup = std::any_cast<BackupResult>(&op.response)) {
    cell::v1::BackupDatabaseResult r;
    r.set_path(backup->path);
    r.set_size_bytes(backup->size_bytes);
    r.set_page_count(backup->page_count);
    out->PackFrom(r);
  } else {
    // A result type without a wire form is a server bug; say so rather than send nothing.
    spdlog::error("operation {} of kind {} has a result of type {} with no wire form", op.name(),
                  op.kind, op.response.type().name());
    out->PackFrom(google::protobuf::Empty());
  }
}

}  // namespace

cell::v1::Operation ToProto(const OperationSnapshot& op) {
  cell::v1::Operation out;
  out.set_name(op.name());
  out.set_done(op.done);
  auto* m = out.mutable_metadata();
  m->set_kind(op.kind);
  m->set_stage(op.stage);
  m->set_progress_percent(op.progress_percent);
  *m->mutable_create_time() = ToProto(op.create_time);
  *m->mutable_update_time() = ToProto(op.update_time);
  if (op.end_time) *m->mutable_end_time() = ToProto(*op.end_time);
  m->set_cancel_requested(op.cancel_requested);
  m->set_moves_robot(op.moves_robot);
  m->set_target(op.target);
  if (op.done) {
    if (op.error) {
      google::rpc::ErrorInfo info;
      info.set_reason(op.error->reason);
      info.set_domain(kErrorDomain);
      auto* status = out.mutable_error();
      status->set_code(static_cast<int>(ToGrpcCode(op.error->code)));
      status->set_message(op.error->message);
      status->add_details()->PackFrom(info);
    } else {
      PackResponse(op, out.mutable_response());
    }
  }
  return out;
}

cell::v1::CellKind ToProto(CellKind kind) {
  return kind == CellKind::kMock ? cell::v1::CELL_KIND_MOCK : cell::v1::CELL_KIND_HARDWARE;
}

cell::v1::CellMode ToProto(CellMode mode) {
  switch (mode) {
    case CellMode::kIdle:
      return cell::v1::CELL_MODE_IDLE;
    case CellMode::kBusy:
      return cell::v1::CELL_MODE_BUSY;
    case CellMode::kFault:
      return cell::v1::CELL_MODE_FAULT;
    case CellMode::kShuttingDown:
      return cell::v1::CELL_MODE_SHUTTING_DOWN;
  }
  return cell::v1::CELL_MODE_UNSPECIFIED;
}

}  // namespace cellsrv::api
