#pragma once

// Internal: the packed form of poses and tracking-error samples, and the SQL functions that read
// it.
//
// A pose is 7 IEEE-754 doubles, little-endian whatever the host: x_mm, y_mm, z_mm, qw, qx, qy,
// qz (the wire order). Poses follow each other with no padding, so pose i of a chunk starts at
// byte 56 * i. A tracking-error sample is 2 doubles: s_mm, error_mm. A run's per-sample speeds
// are 1 double a sample and its per-sample profile sequences 1 little-endian int64 a sample.

#include <cstddef>
#include <cstdint>
#include <span>

#include "cellsrv/drivers/pose.h"

struct sqlite3;

namespace cellsrv::storage::internal {

inline constexpr std::size_t kPoseComponents = 7;
inline constexpr std::size_t kPackedPoseBytes = kPoseComponents * sizeof(double);
inline constexpr std::size_t kSampleComponents = 2;
inline constexpr std::size_t kPackedSampleBytes = kSampleComponents * sizeof(double);
inline constexpr std::size_t kPackedSpeedBytes = sizeof(double);
inline constexpr std::size_t kPackedSequenceBytes = sizeof(std::int64_t);

/// Writes `poses` packed into `out`, which holds poses.size() * kPackedPoseBytes bytes.
void EncodePoses(std::span<const Pose> poses, std::uint8_t* out);

/// Reads `out.size()` packed poses from `in`.
void DecodePoses(const std::uint8_t* in, std::span<Pose> out);

/// Writes `values` as little-endian doubles into `out` (values.size() * 8 bytes).
void EncodeDoubles(std::span<const double> values, std::uint8_t* out);

/// Reads `out.size()` little-endian doubles from `in`.
void DecodeDoubles(const std::uint8_t* in, std::span<double> out);

/// Writes `values` as little-endian two's-complement int64 into `out` (values.size() * 8 bytes).
void EncodeInt64s(std::span<const std::int64_t> values, std::uint8_t* out);

/// Reads `out.size()` little-endian int64 from `in`.
void DecodeInt64s(const std::uint8_t* in, std::span<std::int64_t> out);

/// Registers on `db` the deterministic SQL functions over packed data:
///   pose_x(data, i), pose_y, pose_z, pose_qw, pose_qx, pose_qy, pose_qz -> REAL
///       component of pose i (0-based) of a packed pose blob;
///   sample_s(data, i), sample_error(data, i) -> REAL
///       s_mm and error_mm of sample i of a packed tracking-error blob;
///   sample_speed(data, i) -> REAL
///       value i of a packed double blob (runs.tracking_speeds);
///   sample_sequence(data, i) -> INTEGER
///       value i of a packed int64 blob (runs.tracking_sequences).
/// NULL arguments give NULL; a blob of the wrong size or an index out of range is an SQL error.
/// @returns an SQLite result code (SQLITE_OK on success).
int RegisterPackedDataFunctions(sqlite3* db);

}  // namespace cellsrv::storage::internal
