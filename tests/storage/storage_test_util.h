#pragma once

// Helpers shared by the storage tests: scratch directories on the real disk, seeded test data.

#include <unistd.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "cellsrv/drivers/pose.h"
#include "cellsrv/storage/calibration_repository.h"
#include "cellsrv/storage/edge_model_repository.h"
#include "cellsrv/storage/path_repository.h"

namespace cellsrv::storage::testing {

/// A fresh directory under the build tree (a real disk, so fsync is real), removed at the end.
class ScratchDir {
 public:
  explicit ScratchDir(const std::string& tag) {
    static int counter = 0;
    path_ = std::filesystem::path(CELL_STORAGE_TEST_TMP_DIR) /
            (tag + "-" + std::to_string(::getpid()) + "-" + std::to_string(++counter));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~ScratchDir() {
    std::error_code ignored;
    std::filesystem::remove_all(path_, ignored);
  }
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;

  std::string File(const std::string& name) const { return (path_ / name).string(); }

 private:
  std::filesystem::path path_;
};

/// A unit quaternion from a seeded generator.
inline Eigen::Quaterniond RandomUnitQuaternion(std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  Eigen::Vector4d v(normal(rng), normal(rng), normal(rng), normal(rng));
  v.normalize();
  return Eigen::Quaterniond(v[0], v[1], v[2], v[3]);
}

/// Ordinary poses along a wavy curve, deterministic for a seed.
inline std::vector<Pose> CurvePoses(std::uint64_t seed, std::size_t count) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> jitter(-0.05, 0.05);
  std::vector<Pose> poses(count);
  for (std::size_t i = 0; i < count; ++i) {
    const double s = 0.5 * static_cast<double>(i);
    poses[i].position_mm =
        Eigen::Vector3d(400.0 + s, 50.0 * std::sin(s / 40.0) + jitter(rng), 120.0 + jitter(rng));
    poses[i].orientation = RandomUnitQuaternion(rng);
  }
  return poses;
}

inline Calibration MakeCalibration(const std::string& id, CalibrationKind kind,
                                   std::int64_t create_time_us = 0) {
  Calibration c;
  c.id = id;
  c.kind = kind;
  c.display_name = "Calibration " + id;
  if (kind == CalibrationKind::kOverheadCamera) {
    c.camera_parameters = {1, 2, 3, 4};
  } else {
    Pose pose;
    pose.position_mm = Eigen::Vector3d(1.5, -2.25, 130.0);
    pose.orientation = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()));
    c.T_wrist_x = pose;
  }
  c.quality = FitQuality{0.021, 412, 7, true};
  c.produced_by = "operations/calibrate-" + id;
  c.create_time_us = create_time_us;
  return c;
}

inline EdgeModel MakeEdgeModel(const std::string& id, std::int64_t create_time_us = 0) {
  EdgeModel m;
  m.id = id;
  m.display_name = "Edge " + id;
  m.parameters_json = R"({"kind": "fillet", "radius_mm": 3.5})";
  m.sample_profile = {9, 8, 7};
  m.produced_by = "operations/learn-edge-" + id;
  m.create_time_us = create_time_us;
  return m;
}

inline Path MakePath(const std::string& id, const std::string& edge_model_id,
                     PathKind kind = PathKind::kFine, std::int64_t create_time_us = 0) {
  Path p;
  p.id = id;
  p.display_name = "Path " + id;
  p.kind = kind;
  p.edge_model_id = edge_model_id;
  p.produced_by = "operations/teach-" + id;
  p.create_time_us = create_time_us;
  return p;
}

/// True if every double of both poses has the same bits (so -0.0 differs from 0.0).
inline bool BitEqual(const Pose& a, const Pose& b) {
  for (int i = 0; i < 3; ++i) {
    if (std::bit_cast<std::uint64_t>(a.position_mm[i]) !=
        std::bit_cast<std::uint64_t>(b.position_mm[i])) {
      return false;
    }
  }
  for (int i = 0; i < 4; ++i) {
    if (std::bit_cast<std::uint64_t>(a.orientation.coeffs()[i]) !=
        std::bit_cast<std::uint64_t>(b.orientation.coeffs()[i])) {
      return false;
    }
  }
  return true;
}

}  // namespace cellsrv::storage::testing
