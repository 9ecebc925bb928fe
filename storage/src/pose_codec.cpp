#include "pose_codec.h"

#include <bit>
#include <cstring>
#include <limits>

// Built twice: into the library against the SQLite core, and (CELLSRV_SQLITE_EXTENSION) into a
// loadable extension, so that the sqlite3 shell and other tools can read the same views. In the
// extension the sqlite3_* calls below go through the routine table SQLite hands the entry point.
#ifdef CELLSRV_SQLITE_EXTENSION
#include <sqlite3ext.h>
SQLITE_EXTENSION_INIT1
#else
#include <sqlite3.h>
#endif

namespace cellsrv::storage::internal {
namespace {

static_assert(std::numeric_limits<double>::is_iec559, "the packed format is IEEE-754 binary64");

std::uint64_t LittleEndian(std::uint64_t bits) {
  if constexpr (std::endian::native == std::endian::little) {
    return bits;
  } else {
    return __builtin_bswap64(bits);
  }
}

void StoreDouble(double value, std::uint8_t* out) {
  const std::uint64_t bits = LittleEndian(std::bit_cast<std::uint64_t>(value));
  std::memcpy(out, &bits, sizeof(bits));
}

double LoadDouble(const std::uint8_t* in) {
  std::uint64_t bits;
  std::memcpy(&bits, in, sizeof(bits));
  return std::bit_cast<double>(LittleEndian(bits));
}

std::int64_t LoadInt64(const std::uint8_t* in) {
  std::uint64_t bits;
  std::memcpy(&bits, in, sizeof(bits));
  return std::bit_cast<std::int64_t>(LittleEndian(bits));
}

// What a component is stored as.
enum class ComponentType { kDouble, kInt64 };

// One SQL function per component; the component's offset, the record size and the stored type
// travel as the function's user data.
struct PackedComponent {
  const char* name;
  std::size_t record_bytes;
  std::size_t offset;
  ComponentType type;
};

constexpr PackedComponent kPackedComponents[] = {
    {"pose_x", kPackedPoseBytes, 0 * sizeof(double), ComponentType::kDouble},
    {"pose_y", kPackedPoseBytes, 1 * sizeof(double), ComponentType::kDouble},
    {"pose_z", kPackedPoseBytes, 2 * sizeof(double), ComponentType::kDouble},
    {"pose_qw", kPackedPoseBytes, 3 * sizeof(double), ComponentType::kDouble},
    {"pose_qx", kPackedPoseBytes, 4 * sizeof(double), ComponentType::kDouble},
    {"pose_qy", kPackedPoseBytes, 5 * sizeof(double), ComponentType::kDouble},
    {"pose_qz", kPackedPoseBytes, 6 * sizeof(double), ComponentType::kDouble},
    {"sample_s", kPackedSampleBytes, 0 * sizeof(double), ComponentType::kDouble},
    {"sample_error", kPackedSampleBytes, 1 * sizeof(double), ComponentType::kDouble},
    {"sample_speed", kPackedSpeedBytes, 0, ComponentType::kDouble},
    {"sample_sequence", kPackedSequenceBytes, 0, ComponentType::kInt64},
};

void PackedComponentFunction(sqlite3_context* context, int /*argc*/, sqlite3_value** argv) {
  if (sqlite3_value_type(argv[0]) == SQLITE_NULL || sqlite3_value_type(argv[1]) == SQLITE_NULL) {
    sqlite3_result_null(context);
    return;
  }
  const auto* component = static_cast<const PackedComponent*>(sqlite3_user_data(context));
  if (sqlite3_value_type(argv[0]) != SQLITE_BLOB) {
    sqlite3_result_error(context, "first argument must be a packed BLOB", -1);
    return;
  }
  const auto* data = static_cast<const std::uint8_t*>(sqlite3_value_blob(argv[0]));
  const auto size = static_cast<std::size_t>(sqlite3_value_bytes(argv[0]));
  if (size % component->record_bytes != 0) {
    sqlite3_result_error(context, "BLOB size is not a whole number of packed records", -1);
    return;
  }
  const sqlite3_int64 index = sqlite3_value_int64(argv[1]);
  if (index < 0 || static_cast<std::size_t>(index) >= size / component->record_bytes) {
    sqlite3_result_error(context, "record index out of range", -1);
    return;
  }
  const std::uint8_t* value =
      data + static_cast<std::size_t>(index) * component->record_bytes + component->offset;
  if (component->type == ComponentType::kInt64) {
    sqlite3_result_int64(context, LoadInt64(value));
  } else {
    sqlite3_result_double(context, LoadDouble(value));
  }
}

}  // namespace

void EncodePoses(std::span<const Pose> poses, std::uint8_t* out) {
  for (const Pose& pose : poses) {
    StoreDouble(pose.position_mm.x(), out + 0);
    StoreDouble(pose.position_mm.y(), out + 8);
    StoreDouble(pose.position_mm.z(), out + 16);
    StoreDouble(pose.orientation.w(), out + 24);
    StoreDouble(pose.orientation.x(), out + 32);
    StoreDouble(pose.orientation.y(), out + 40);
    StoreDouble(pose.orientation.z(), out + 48);
    out += kPackedPoseBytes;
  }
}

void DecodePoses(const std::uint8_t* in, std::span<Pose> out) {
  for (Pose& pose : out) {
    pose.position_mm = Eigen::Vector3d(LoadDouble(in + 0), LoadDouble(in + 8), LoadDouble(in + 16));
    // Eigen's (w, x, y, z) constructor, not the (x, y, z, w) coefficient order.
    pose.orientation = Eigen::Quaterniond(LoadDouble(in + 24), LoadDouble(in + 32),
                                          LoadDouble(in + 40), LoadDouble(in + 48));
    in += kPackedPoseBytes;
  }
}

void EncodeDoubles(std::span<const double> values, std::uint8_t* out) {
  for (double value : values) {
    StoreDouble(value, out);
    out += sizeof(double);
  }
}

void DecodeDoubles(const std::uint8_t* in, std::span<double> out) {
  for (double& value : out) {
    value = LoadDouble(in);
    in += sizeof(double);
  }
}

void EncodeInt64s(std::span<const std::int64_t> values, std::uint8_t* out) {
  for (std::int64_t value : values) {
    const std::uint64_t bits = LittleEndian(std::bit_cast<std::uint64_t>(value));
    std::memcpy(out, &bits, sizeof(bits));
    out += sizeof(bits);
  }
}

void DecodeInt64s(const std::uint8_t* in, std::span<std::int64_t> out) {
  for (std::int64_t& value : out) {
    value = LoadInt64(in);
    in += sizeof(value);
  }
}

int RegisterPackedDataFunctions(sqlite3* db) {
  // Deterministic and innocuous: the views that use them work with trusted_schema=OFF too.
  constexpr int kFlags = SQLITE_UTF8 | SQLITE_DETERMINISTIC | SQLITE_INNOCUOUS;
  for (const PackedComponent& component : kPackedComponents) {
    const int rc = sqlite3_create_function_v2(db, component.name, 2, kFlags,
                                              const_cast<PackedComponent*>(&component),
                                              &PackedComponentFunction, nullptr, nullptr, nullptr);
    if (rc != SQLITE_OK) {
      return rc;
    }
  }
  return SQLITE_OK;
}

}  // namespace cellsrv::storage::internal

#ifdef CELLSRV_SQLITE_EXTENSION
// Entry point SQLite derives from the file name cellsrv_sqlite.so: `.load cellsrv_sqlite`.
extern "C" int sqlite3_cellsrvsqlite_init(sqlite3* db, char** /*error_message*/,
                                          const sqlite3_api_routines* api) {
  SQLITE_EXTENSION_INIT2(api);
  return cellsrv::storage::internal::RegisterPackedDataFunctions(db);
}
#endif
