#include "cellsrv/api/operation_results.h"

#include <stdexcept>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "cellsrv/api/convert_geometry.h"
#include "cellsrv/api/status.h"

namespace cellsrv::api {

void OperationResults::Add(std::type_index type, Packer packer) {
  if (!packers_.emplace(type, std::move(packer)).second) {
    throw std::logic_error(fmt::format("result type {} registered twice", type.name()));
  }
}

void OperationResults::CheckCovers(const std::vector<OperationKind>& kinds) const {
  std::vector<std::string> missing;
  for (const auto& k : kinds) {
    if (!Has(k.result_type)) {
      missing.push_back(fmt::format("{} ({})", k.kind, k.result_type.name()));
    }
  }
  if (!missing.empty()) {
    throw Error(ErrorCode::kInternal, "UNREGISTERED_RESULT",
                fmt::format("no service registers the result of operation kind(s): {}",
                            fmt::join(missing, ", ")));
  }
}

cell::v1::Operation OperationResults::ToProto(const OperationSnapshot& op) const {
  cell::v1::Operation out;
  out.set_name(op.name());
  out.set_done(op.done);
  auto* m = out.mutable_metadata();
  m->set_kind(op.kind);
  m->set_stage(op.stage);
  m->set_progress_percent(op.progress_percent);
  *m->mutable_create_time() = api::ToProto(op.create_time);
  *m->mutable_update_time() = api::ToProto(op.update_time);
  if (op.end_time) *m->mutable_end_time() = api::ToProto(*op.end_time);
  m->set_cancel_requested(op.cancel_requested);
  m->set_moves_robot(op.moves_robot);
  m->set_target(op.target);
  for (const auto& d : op.held_devices) m->add_held_devices(d);
  m->set_detached(op.detached);
  if (!op.done) return out;
  if (op.error) {
    *out.mutable_error() = ToRpcStatus(*op.error);
    return out;
  }
  static const std::any kNone;
  const std::any& response = op.response ? *op.response : kNone;
  const auto it = packers_.find(response.type());
  if (it == packers_.end()) {
    // CheckCovers at start-up makes this unreachable; say so rather than send nothing.
    *out.mutable_error() = ToRpcStatus(
        {ErrorCode::kInternal, "UNREGISTERED_RESULT",
         fmt::format("operation {} of kind {} has a result of type {} with no wire form", op.name(),
                     op.kind, response.type().name()),
         ""});
    return out;
  }
  it->second(response, out.mutable_response());
  return out;
}

}  // namespace cellsrv::api
