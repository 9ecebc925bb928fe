#include "cellsrv/api/operations_service.h"

#include <algorithm>
#include <optional>
#include <regex>

#include <fmt/format.h>
#include <google/protobuf/util/time_util.h>

namespace cellsrv::api {

namespace {

using std::chrono::steady_clock;

constexpr auto kDefaultWait = std::chrono::seconds(60);
constexpr auto kMaxWait = std::chrono::seconds(600);
// How often a blocked call wakes to notice that its client went away.
constexpr auto kPollClient = std::chrono::milliseconds(100);

struct OperationFilter {
  std::optional<bool> done;
  std::optional<std::string> kind;

  bool Matches(const OperationSnapshot& op) const {
    return (!done || op.done == *done) && (!kind || op.kind == *kind);
  }
};

// The AIP-160 subset documented on ListOperationsRequest.filter.
OperationFilter ParseFilter(const std::string& text) {
  OperationFilter filter;
  if (text.find_first_not_of(" \t") == std::string::npos) return filter;
  static const std::regex kTerm(R"re(\s*(done|kind)\s*=\s*(true|false|"([a-z0-9_]*)")\s*)re");
  static const std::regex kAnd(R"(\s+AND\s+)");
  std::sregex_token_iterator it(text.begin(), text.end(), kAnd, -1), end;
  for (; it != end; ++it) {
    const std::string term = *it;
    std::smatch m;
    const bool ok =
        std::regex_match(term, m, kTerm) && (m[1] == "done" ? !m[3].matched : m[3].matched);
    if (!ok) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_FILTER",
                  fmt::format("filter term '{}' is not understood; use done = true|false or "
                              "kind = \"name\", joined by AND",
                              term),
                  "filter");
    }
    if (m[1] == "done") {
      filter.done = m[2] == "true";
    } else {
      filter.kind = m[3].str();
    }
  }
  return filter;
}

steady_clock::time_point WaitDeadline(const cell::v1::WaitOperationRequest& request) {
  std::chrono::milliseconds timeout = kDefaultWait;
  if (request.has_timeout()) {
    const auto ms = google::protobuf::util::TimeUtil::DurationToMilliseconds(request.timeout());
    if (ms < 0) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_TIMEOUT",
                  fmt::format("timeout must not be negative, got {} ms", ms), "timeout");
    }
    if (ms > std::chrono::duration_cast<std::chrono::milliseconds>(kMaxWait).count()) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_TIMEOUT",
                  fmt::format("timeout must be at most 600 s, got {} ms", ms), "timeout");
    }
    if (ms > 0) timeout = std::chrono::milliseconds(ms);
  }
  return steady_clock::now() + timeout;
}

}  // namespace

grpc::Status OperationsServiceImpl::GetOperation(grpc::ServerContext*,
                                                 const cell::v1::GetOperationRequest* request,
                                                 cell::v1::GetOperationResponse* response) {
  return Handle("OperationsService.GetOperation", ctx_.gate, [&] {
    const auto id = ParseResourceName(request->name(), "operations", "name");
    *response->mutable_operation() = ctx_.results.ToProto(ctx_.cell.operations().Get(id));
  });
}

grpc::Status OperationsServiceImpl::ListOperations(grpc::ServerContext*,
                                                   const cell::v1::ListOperationsRequest* request,
                                                   cell::v1::ListOperationsResponse* response) {
  return Handle("OperationsService.ListOperations", ctx_.gate, [&] {
    if (request->page_size() < 0) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_PAGE_SIZE",
                  fmt::format("page_size must not be negative, got {}", request->page_size()),
                  "page_size");
    }
    const int page_size = request->page_size() == 0 ? 100 : std::min(request->page_size(), 1000);
    const OperationFilter filter = ParseFilter(request->filter());
    const auto all = ctx_.cell.operations().List();  // newest first
    auto it = all.begin();
    if (!request->page_token().empty()) {
      // The token is the id of the last operation of the previous page.
      it = std::find_if(all.begin(), all.end(), [&](const OperationSnapshot& op) {
        return op.id == request->page_token();
      });
      if (it == all.end()) {
        throw Error(ErrorCode::kInvalidArgument, "INVALID_PAGE_TOKEN",
                    "page_token is not from a previous ListOperations call, or has expired",
                    "page_token");
      }
      ++it;
    }
    for (; it != all.end(); ++it) {
      if (!filter.Matches(*it)) continue;
      if (response->operations_size() == page_size) {
        response->set_next_page_token(response->operations().rbegin()->name().substr(11));
        break;
      }
      *response->add_operations() = ctx_.results.ToProto(*it);
    }
  });
}

grpc::Status OperationsServiceImpl::CancelOperation(grpc::ServerContext*,
                                                    const cell::v1::CancelOperationRequest* request,
                                                    cell::v1::CancelOperationResponse* response) {
  return Handle("OperationsService.CancelOperation", ctx_.gate, [&] {
    const auto id = ParseResourceName(request->name(), "operations", "name");
    *response->mutable_operation() = ctx_.results.ToProto(ctx_.cell.operations().Cancel(id));
  });
}

grpc::Status OperationsServiceImpl::WaitOperation(grpc::ServerContext* context,
                                                  const cell::v1::WaitOperationRequest* request,
                                                  cell::v1::WaitOperationResponse* response) {
  return Handle("OperationsService.WaitOperation", ctx_.gate, [&] {
    const auto id = ParseResourceName(request->name(), "operations", "name");
    const auto deadline = WaitDeadline(*request);
    auto& ops = ctx_.cell.operations();
    OperationSnapshot op = ops.Get(id);
    while (!op.done && !context->IsCancelled() && !ops.shutting_down() &&
           steady_clock::now() < deadline) {
      op = ops.WaitDone(id, std::min(deadline, steady_clock::now() + kPollClient));
    }
    if (context->IsCancelled()) {
      throw Error(ErrorCode::kCancelled, "CLIENT_CANCELLED", "the client cancelled the wait");
    }
    if (!op.done && ops.shutting_down()) ThrowShuttingDown("the wait");
    *response->mutable_operation() = ctx_.results.ToProto(op);
  });
}

grpc::Status OperationsServiceImpl::WatchOperation(
    grpc::ServerContext* context, const cell::v1::WatchOperationRequest* request,
    grpc::ServerWriter<cell::v1::WatchOperationResponse>* writer) {
  return Handle("OperationsService.WatchOperation", ctx_.gate, [&] {
    const auto id = ParseResourceName(request->name(), "operations", "name");
    auto& ops = ctx_.cell.operations();
    OperationSnapshot op = ops.Get(id);
    std::uint64_t sent_version = 0;
    while (!context->IsCancelled()) {
      if (op.version != sent_version) {
        cell::v1::WatchOperationResponse message;
        *message.mutable_operation() = ctx_.results.ToProto(op);
        if (!writer->Write(message)) return;  // the client went away
        sent_version = op.version;
      }
      if (op.done) return;
      if (ops.shutting_down()) ThrowShuttingDown("the watch");
      op = ops.WaitForChange(id, sent_version, steady_clock::now() + kPollClient);
    }
  });
}

}  // namespace cellsrv::api
