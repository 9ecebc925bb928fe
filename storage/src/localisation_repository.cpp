#include "cellsrv/storage/localisation_repository.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

#include "cellsrv/storage/errors.h"
#include "cellsrv/storage/reference_part_repository.h"
#include "repository_util.h"

namespace cellsrv::storage {
namespace {

using internal::ConnectionOf;
using internal::StatementUse;
using internal::Translated;

// Column order read by ReadLocalisation.
constexpr const char* kColumns =
    "id, reference_part_id, x_mm, y_mm, z_mm, qw, qx, qy, qz, coarse_x_mm, coarse_y_mm, "
    "coarse_z_mm, coarse_qw, coarse_qx, coarse_qy, coarse_qz, coarse_source, rms_mm, "
    "inlier_fraction, iterations, converged, degenerate, condition, translation_correction_mm, "
    "rotation_correction_rad, scans, produced_by, create_time_us, coarse_score, coarse_symmetric";
constexpr const char* kCalibrationIdsSql =
    "SELECT calibration_id FROM localisation_calibrations WHERE localisation_id = ? "
    "ORDER BY calibration_id";

Localisation ReadLocalisation(internal::Connection& connection, const SQLite::Statement& s) {
  Localisation loc;
  loc.id = s.getColumn(0).getString();
  loc.reference_part_id = s.getColumn(1).getString();
  loc.T_base_part = internal::ReadPose(s, 2);
  loc.coarse_T_base_part = internal::ReadPose(s, 9);
  loc.coarse_source = s.getColumn(16).getString();
  loc.rms_mm = s.getColumn(17).getDouble();
  loc.inlier_fraction = s.getColumn(18).getDouble();
  loc.iterations = s.getColumn(19).getInt64();
  loc.converged = s.getColumn(20).getInt() != 0;
  loc.degenerate = s.getColumn(21).getInt() != 0;
  loc.condition = s.getColumn(22).getDouble();
  loc.translation_correction_mm = s.getColumn(23).getDouble();
  loc.rotation_correction_rad = s.getColumn(24).getDouble();
  loc.scans = internal::ReadBlob(s, 25);
  loc.produced_by = s.getColumn(26).getString();
  loc.create_time_us = s.getColumn(27).getInt64();
  loc.coarse_score = s.getColumn(28).getDouble();
  loc.coarse_symmetric = s.getColumn(29).getInt() != 0;
  loc.calibration_ids = internal::ReadIds(connection, kCalibrationIdsSql, loc.id);
  return loc;
}

void Validate(const Localisation& loc) {
  ValidateResourceId("id", loc.id);
  ValidateResourceId("reference_part_id", loc.reference_part_id);
  internal::ValidatePose("T_base_part", loc.T_base_part);
  internal::ValidatePose("coarse_T_base_part", loc.coarse_T_base_part);
  if (loc.coarse_source != kCoarseSourceOverheadCamera && loc.coarse_source != kCoarseSourceGiven) {
    throw InvalidArgumentError(
        "coarse_source",
        fmt::format("coarse_source \"{}\" is not a coarse source ({}, {})", loc.coarse_source,
                    kCoarseSourceOverheadCamera, kCoarseSourceGiven));
  }
  if (!std::isfinite(loc.coarse_score) || loc.coarse_score < 0.0 || loc.coarse_score > 1.0) {
    throw InvalidArgumentError(
        "coarse_score",
        fmt::format("coarse_score must be finite and in [0, 1], got {}", loc.coarse_score));
  }
  internal::RequireFiniteNonNegative("rms_mm", loc.rms_mm);
  if (!std::isfinite(loc.inlier_fraction) || loc.inlier_fraction < 0.0 ||
      loc.inlier_fraction > 1.0) {
    throw InvalidArgumentError(
        "inlier_fraction",
        fmt::format("inlier_fraction must be finite and in [0, 1], got {}", loc.inlier_fraction));
  }
  if (loc.iterations < 0) {
    throw InvalidArgumentError("iterations",
                               fmt::format("iterations must be >= 0, got {}", loc.iterations));
  }
  internal::RequireFiniteNonNegative("condition", loc.condition);
  internal::RequireFiniteNonNegative("translation_correction_mm", loc.translation_correction_mm);
  internal::RequireFiniteNonNegative("rotation_correction_rad", loc.rotation_correction_rad);
  internal::ValidateIdList("calibration_ids", loc.calibration_ids);
  internal::RequireNonEmpty("produced_by", loc.produced_by);
}

}  // namespace

std::string LocalisationRepository::ResourceName(std::string_view id) {
  return fmt::format("localisations/{}", id);
}

Localisation LocalisationRepository::Create(const Localisation& localisation) {
  Validate(localisation);
  Localisation stored = localisation;
  stored.create_time_us = internal::TimeOrNow(localisation.create_time_us);
  std::sort(stored.calibration_ids.begin(), stored.calibration_ids.end());
  const std::string name = ResourceName(stored.id);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("creating {}", name), [&] {
    Transaction transaction(db_);
    if (internal::Exists(connection, "SELECT 1 FROM localisations WHERE id = ?", stored.id)) {
      throw AlreadyExistsError(name);
    }
    internal::RequireReferenced(
        connection, "SELECT 1 FROM reference_parts WHERE id = ?", stored.reference_part_id,
        ReferencePartRepository::ResourceName(stored.reference_part_id), "reference_part_id", name);
    {
      StatementUse s = connection.Use(
          "INSERT INTO localisations (id, reference_part_id, x_mm, y_mm, z_mm, qw, qx, qy, qz, "
          "coarse_x_mm, coarse_y_mm, coarse_z_mm, coarse_qw, coarse_qx, coarse_qy, coarse_qz, "
          "coarse_source, rms_mm, inlier_fraction, iterations, converged, degenerate, condition, "
          "translation_correction_mm, rotation_correction_rad, scans, produced_by, "
          "create_time_us, coarse_score, coarse_symmetric) "
          "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, "
          "?, ?, ?, ?)");
      s->bindNoCopy(1, stored.id);
      s->bindNoCopy(2, stored.reference_part_id);
      internal::BindPose(*s, 3, stored.T_base_part);
      internal::BindPose(*s, 10, stored.coarse_T_base_part);
      s->bindNoCopy(17, stored.coarse_source);
      s->bind(18, stored.rms_mm);
      s->bind(19, stored.inlier_fraction);
      s->bind(20, stored.iterations);
      s->bind(21, stored.converged ? 1 : 0);
      s->bind(22, stored.degenerate ? 1 : 0);
      s->bind(23, stored.condition);
      s->bind(24, stored.translation_correction_mm);
      s->bind(25, stored.rotation_correction_rad);
      internal::BindBlob(*s, 26, stored.scans);
      s->bindNoCopy(27, stored.produced_by);
      s->bind(28, stored.create_time_us);
      s->bind(29, stored.coarse_score);
      s->bind(30, stored.coarse_symmetric ? 1 : 0);
      s->exec();
    }
    internal::InsertCalibrationLinks(
        connection,
        "INSERT INTO localisation_calibrations (localisation_id, calibration_id) VALUES (?, ?)",
        stored.id, name, "calibration_ids", stored.calibration_ids);
    transaction.Commit();
    return stored;
  });
}

Localisation LocalisationRepository::Get(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("getting {}", name), [&] {
    StatementUse s =
        connection.Use(fmt::format("SELECT {} FROM localisations WHERE id = ?", kColumns));
    s->bindNoCopy(1, id);
    if (!s->executeStep()) {
      throw NotFoundError(name);
    }
    return ReadLocalisation(connection, *s);
  });
}

Page<Localisation> LocalisationRepository::List(const PageRequest& request,
                                                const std::string& reference_part_id) {
  const bool filtered = !reference_part_id.empty();
  if (filtered) {
    ValidateResourceId("reference_part_id", reference_part_id);
  }
  auto& connection = ConnectionOf(db_);
  return Translated("listing localisations", [&] {
    const std::string sql = fmt::format(
        "SELECT {} FROM localisations WHERE (create_time_us, id) > (?, ?){} "
        "ORDER BY create_time_us, id LIMIT ?",
        kColumns, filtered ? " AND reference_part_id = ?" : "");
    std::vector<std::string> extra;
    if (filtered) {
      extra.push_back(reference_part_id);
    }
    const std::string scope =
        filtered ? fmt::format("localisations?reference_part_id={}", reference_part_id)
                 : "localisations";
    return internal::RunListQuery<Localisation>(
        connection, sql, scope, request, extra,
        [&](const SQLite::Statement& s) { return ReadLocalisation(connection, s); },
        [](const Localisation& loc) { return std::pair(loc.create_time_us, loc.id); });
  });
}

void LocalisationRepository::Delete(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  Translated(fmt::format("deleting {}", name), [&] {
    Transaction transaction(db_);
    if (!internal::Exists(connection, "SELECT 1 FROM localisations WHERE id = ?", id)) {
      throw NotFoundError(name);
    }
    internal::RequireUnreferenced(
        connection, "SELECT id FROM runs WHERE localisation_id = ? LIMIT 1", id, name, "runs");
    // The calibration links go with it (ON DELETE CASCADE).
    internal::ExecuteWithId(connection, "DELETE FROM localisations WHERE id = ?", id);
    transaction.Commit();
  });
}

}  // namespace cellsrv::storage
