#pragma once

// The wire form of operations (operation.proto) and the registry of their result types.
//
// Each service registers the conversion of the result types of the operations it starts
// (RegisterResults); the server checks at start-up that every kind the Cell can start
// (Cell::OperationKinds) has one, so a result without a wire form fails the server's start and
// its test, never a client's call.

#include <any>
#include <functional>
#include <map>
#include <typeindex>
#include <vector>

#include <google/protobuf/any.pb.h>

#include "cell/v1/operation.pb.h"
#include "cellsrv/cell/cell.h"

namespace cellsrv::api {

class OperationResults {
 public:
  /// Registers how a `Result` (the core's type) becomes its wire message. Registering one type
  /// twice is a programming error (throws std::logic_error).
  template <typename Result, typename Message>
  void Register(std::function<Message(const Result&)> convert) {
    Add(typeid(Result),
        [convert = std::move(convert)](const std::any& value, google::protobuf::Any* out) {
          out->PackFrom(convert(std::any_cast<const Result&>(value)));
        });
  }

  bool Has(std::type_index type) const { return packers_.count(type) != 0; }
  /// Throws Error kInternal (UNREGISTERED_RESULT) naming every kind whose result type has no
  /// conversion.
  void CheckCovers(const std::vector<OperationKind>& kinds) const;

  /// The wire form of an operation; a done one carries its error or its packed result.
  cell::v1::Operation ToProto(const OperationSnapshot& op) const;

 private:
  using Packer = std::function<void(const std::any&, google::protobuf::Any*)>;
  void Add(std::type_index type, Packer packer);

  std::map<std::type_index, Packer> packers_;
};

}  // namespace cellsrv::api
