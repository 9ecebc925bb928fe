#include "cellsrv/api/service_context.h"

#include <fmt/format.h>

namespace cellsrv::api {

namespace {

std::string Metadata(const grpc::ServerContext& context, const char* key) {
  const auto& metadata = context.client_metadata();
  const auto it = metadata.find(key);
  return it == metadata.end() ? std::string() : std::string(it->second.data(), it->second.size());
}

}  // namespace

CommandContext CommandFrom(const grpc::ServerContext& context) {
  CommandContext command;
  command.lease_id = Metadata(context, kLeaseIdMetadata);
  const std::string detach = Metadata(context, kLeaseDetachMetadata);
  if (detach == "true" || detach == "1") {
    command.detach = true;
  } else if (!detach.empty() && detach != "false" && detach != "0") {
    throw Error(
        ErrorCode::kInvalidArgument, "INVALID_METADATA",
        fmt::format("metadata {} must be true or false, got '{}'", kLeaseDetachMetadata, detach),
        kLeaseDetachMetadata);
  }
  return command;
}

std::int64_t StreamLimit(std::int64_t max_messages) {
  if (max_messages < 0) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_MAX_MESSAGES",
                fmt::format("max_messages must not be negative, got {}", max_messages),
                "max_messages");
  }
  return max_messages;
}

storage::PageRequest PageOf(std::int32_t page_size, const std::string& page_token) {
  if (page_size < 0) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_PAGE_SIZE",
                fmt::format("page_size must not be negative, got {}", page_size), "page_size");
  }
  storage::PageRequest page;
  page.page_size = page_size;
  page.page_token = page_token;
  return page;
}

void ThrowShuttingDown(const std::string& what) {
  throw Error(
      ErrorCode::kUnavailable, "SHUTTING_DOWN",
      fmt::format("the server is shutting down; {} ended (call again after it restarts)", what));
}

}  // namespace cellsrv::api
