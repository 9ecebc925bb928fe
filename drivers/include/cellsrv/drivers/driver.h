#pragma once

// The lifecycle every driver shares (after ros2_control's hardware_interface):
//
//   UNCONFIGURED --Configure()--> INACTIVE --Activate()--> ACTIVE
//        ^                          |  ^                     |
//        |                          |  +----Deactivate()-----+
//        |                          v
//        +-------- (none) ------  FAULT  <-- any error the device reports (e.g. e-stop)
//                                   |
//                                   +--Reset()--> INACTIVE (once the cause is cleared)
//
// - UNCONFIGURED: no connection; reads and commands throw DriverError(kNotConfigured).
// - INACTIVE: states can be read; commands (motion) are refused with kNotActive.
// - ACTIVE: states can be read and commands are accepted.
// - FAULT: states can be read; commands are refused; `fault_reason()` says why.
//
// Threading: implementations make every method safe to call from any thread.

#include <string>
#include <string_view>
#include <utility>

#include "cellsrv/drivers/errors.h"

namespace cellsrv {

enum class Lifecycle { kUnconfigured, kInactive, kActive, kFault };

/// UPPER_SNAKE name ("INACTIVE").
std::string_view LifecycleName(Lifecycle state);

/// Base of every driver (robot, scanner, camera): identity plus the lifecycle above.
class Driver {
 public:
  /// `id` is the instance name in the cell ("robot"), `type` the interface ("robot", "scanner"),
  /// `model` the device model ("Staubli TX60 (simulated)").
  Driver(std::string id, std::string type, std::string model)
      : id_(std::move(id)), type_(std::move(type)), model_(std::move(model)) {}
  virtual ~Driver() = default;
  Driver(const Driver&) = delete;
  Driver& operator=(const Driver&) = delete;

  const std::string& id() const { return id_; }
  const std::string& type() const { return type_; }
  const std::string& model() const { return model_; }

  virtual Lifecycle state() const = 0;
  /// Why the driver is in FAULT; empty otherwise.
  virtual std::string fault_reason() const = 0;

  /// Each transition throws DriverError(kInvalidTransition) when called from a state it does not
  /// leave (see the diagram), naming both states; Reset() throws the fault's own reason (e.g.
  /// kEmergencyStop) while its cause persists.
  virtual void Configure() = 0;
  virtual void Activate() = 0;
  /// Stops any motion with a controlled ramp and refuses further motion.
  virtual void Deactivate() = 0;
  virtual void Reset() = 0;

 private:
  std::string id_;
  std::string type_;
  std::string model_;
};

/// The transition rules of the diagram as a value type, for implementations to hold under their
/// own lock (so that the lifecycle and the device state change atomically together).
/// Not thread-safe by itself.
class LifecycleMachine {
 public:
  explicit LifecycleMachine(std::string driver_id) : driver_id_(std::move(driver_id)) {}

  Lifecycle state() const { return state_; }
  const std::string& fault_reason() const { return fault_reason_; }

  /// Each checks that the transition is allowed (else throws kInvalidTransition) and applies it.
  void Configure() { Transition("Configure", Lifecycle::kUnconfigured, Lifecycle::kInactive); }
  void Activate() { Transition("Activate", Lifecycle::kInactive, Lifecycle::kActive); }
  void Deactivate() { Transition("Deactivate", Lifecycle::kActive, Lifecycle::kInactive); }
  void Reset() {
    Transition("Reset", Lifecycle::kFault, Lifecycle::kInactive);
    fault_reason_.clear();
  }
  /// Enters FAULT from any state (the device reported an error).
  void Fault(std::string reason) {
    state_ = Lifecycle::kFault;
    fault_reason_ = std::move(reason);
  }

  /// Throws kNotConfigured in UNCONFIGURED.
  void RequireConfigured() const;
  /// Throws kNotActive unless ACTIVE (kNotConfigured in UNCONFIGURED), naming `what`.
  void RequireActive(std::string_view what) const;

 private:
  void Transition(std::string_view name, Lifecycle from, Lifecycle to);

  std::string driver_id_;
  Lifecycle state_ = Lifecycle::kUnconfigured;
  std::string fault_reason_;
};

}  // namespace cellsrv
