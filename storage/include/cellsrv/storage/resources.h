#pragma once

// Conventions every repository shares: resource ids, resource names, times and paging (AIP-122,
// AIP-158).

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace cellsrv::storage {

/// Longest resource id: 63 characters, so an id fits a DNS label (AIP-122).
inline constexpr std::size_t kMaxResourceIdLength = 63;

/// True if `id` matches [a-z][a-z0-9-]{0,62}.
bool IsValidResourceId(std::string_view id);

/// Throws InvalidArgumentError naming `field` and quoting `id` unless IsValidResourceId(id).
void ValidateResourceId(std::string_view field, std::string_view id);

/// Microseconds since the Unix epoch, UTC: how every time is stored.
std::int64_t NowUnixMicros();

/// List paging (AIP-158). Results are ordered by (create_time_us, id) ascending, so a page
/// sequence is stable: records created while paging appear at the end, deleted ones drop out,
/// none repeats.
struct PageRequest {
  /// Items per page; 0 picks kDefaultPageSize, values above kMaxPageSize are clamped.
  int page_size = 0;
  /// Empty for the first page, else a `next_page_token` from the previous page of the same
  /// List with the same filter. Opaque; do not build one.
  std::string page_token;
};

inline constexpr int kDefaultPageSize = 50;
inline constexpr int kMaxPageSize = 1000;

/// One page of a List. `next_page_token` is empty on the last page.
template <typename T>
struct Page {
  std::vector<T> items;
  std::string next_page_token;
};

}  // namespace cellsrv::storage
