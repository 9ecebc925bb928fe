#include "cellsrv/storage/resources.h"

#include <chrono>

#include <fmt/format.h>

#include "cellsrv/storage/errors.h"

namespace cellsrv::storage {
namespace {

bool IsLowerLetter(char c) { return c >= 'a' && c <= 'z'; }
bool IsDigit(char c) { return c >= '0' && c <= '9'; }

// Quotes a value for an error message, cut short so a megabyte of garbage stays readable.
std::string Quoted(std::string_view value) {
  constexpr std::size_t kShown = 80;
  if (value.size() <= kShown) {
    return fmt::format("\"{}\"", value);
  }
  return fmt::format("\"{}...\" ({} characters)", value.substr(0, kShown), value.size());
}

}  // namespace

bool IsValidResourceId(std::string_view id) {
  if (id.empty() || id.size() > kMaxResourceIdLength || !IsLowerLetter(id.front())) {
    return false;
  }
  for (char c : id) {
    if (!IsLowerLetter(c) && !IsDigit(c) && c != '-') {
      return false;
    }
  }
  return true;
}

void ValidateResourceId(std::string_view field, std::string_view id) {
  if (!IsValidResourceId(id)) {
    throw InvalidArgumentError(
        std::string(field),
        fmt::format("{} {} is not a valid resource id: it must match [a-z][a-z0-9-]{{0,62}} (a "
                    "lower-case letter, then up to 62 lower-case letters, digits or '-')",
                    field, Quoted(id)));
  }
}

std::int64_t NowUnixMicros() {
  return std::chrono::duration_cast<std::chrono::microseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

}  // namespace cellsrv::storage
