#include "cellsrv/api/convert_cell.h"

#include "cellsrv/api/convert_geometry.h"

namespace cellsrv::api {

namespace {

cell::v1::LeaseEndReason ToProto(LeaseEndReason reason) {
  switch (reason) {
    case LeaseEndReason::kReleased:
      return cell::v1::LEASE_END_REASON_RELEASED;
    case LeaseEndReason::kStreamEnded:
      return cell::v1::LEASE_END_REASON_STREAM_ENDED;
    case LeaseEndReason::kHeartbeatTimeout:
      return cell::v1::LEASE_END_REASON_HEARTBEAT_TIMEOUT;
    case LeaseEndReason::kShutdown:
      return cell::v1::LEASE_END_REASON_SHUTDOWN;
  }
  return cell::v1::LEASE_END_REASON_UNSPECIFIED;
}

}  // namespace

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

cell::v1::LifecycleState ToProto(Lifecycle state) {
  switch (state) {
    case Lifecycle::kUnconfigured:
      return cell::v1::LIFECYCLE_STATE_UNCONFIGURED;
    case Lifecycle::kInactive:
      return cell::v1::LIFECYCLE_STATE_INACTIVE;
    case Lifecycle::kActive:
      return cell::v1::LIFECYCLE_STATE_ACTIVE;
    case Lifecycle::kFault:
      return cell::v1::LIFECYCLE_STATE_FAULT;
  }
  return cell::v1::LIFECYCLE_STATE_UNSPECIFIED;
}

cell::v1::DriverInfo ToProto(const DriverStatus& driver) {
  cell::v1::DriverInfo out;
  out.set_id(driver.id);
  out.set_type(driver.type);
  out.set_model(driver.model);
  out.set_state(ToProto(driver.state));
  out.set_fault_reason(driver.fault_reason);
  return out;
}

cell::v1::CellState ToProto(const CellStatus& status, const std::vector<DriverStatus>& drivers) {
  cell::v1::CellState out;
  out.set_mode(ToProto(status.mode));
  for (const auto& d : drivers) *out.add_drivers() = ToProto(d);
  for (const auto& id : status.running_operations) out.add_running_operations("operations/" + id);
  if (!status.motion_operation.empty()) {
    out.set_motion_operation("operations/" + status.motion_operation);
  }
  for (const auto& [device, operation] : status.device_holds) {
    auto* hold = out.add_device_holds();
    hold->set_device(device);
    hold->set_operation("operations/" + operation);
  }
  if (status.lease) {
    auto* lease = out.mutable_lease();
    lease->set_client_name(status.lease->client_name);
    lease->set_peer(status.lease->peer);
    *lease->mutable_acquire_time() = ToProto(status.lease->acquire_time);
    *lease->mutable_last_heartbeat_cell_time() =
        ToProtoDuration(status.lease->last_heartbeat_cell_time);
    *lease->mutable_lease_timeout() = ToProtoDuration(status.lease_timeout);
  }
  if (status.last_lease_end) {
    const LeaseEnd& end = *status.last_lease_end;
    auto* e = out.mutable_last_lease_end();
    e->set_client_name(end.client_name);
    e->set_reason(ToProto(end.reason));
    *e->mutable_last_heartbeat_cell_time() = ToProtoDuration(end.last_heartbeat_cell_time);
    *e->mutable_end_cell_time() = ToProtoDuration(end.end_cell_time);
    e->set_robot_stopped(end.robot_stopped);
    for (const auto& id : end.cancelled_operations) e->add_cancelled_operations("operations/" + id);
  }
  return out;
}

}  // namespace cellsrv::api
