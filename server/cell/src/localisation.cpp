// Part localisation (docs/localisation.md): reference parts taught on the sample part (its frame,
// its key areas, their laser sweeps with every profile paired with its latched pose, kept in the
// part frame) and the localisation of a new part: from a coarse pose, the key areas' sweeps
// moved by it, registered to the reference (localisation::RegisterPointToPlane), scanned again
// from that pose when it moved the areas, judged by the quality gate, and stored.

#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cell_internal.h"
#include "cellsrv/cell/cell.h"
#include "cellsrv/drivers/errors.h"
#include "cellsrv/localisation/scan_cloud.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/errors.h"

namespace cellsrv {

namespace {

// Points this near the table are not the part's: the table does not move with the part [mm].
constexpr double kTableClearanceMm = 2.0;
// A key area whose sweep keeps fewer valid points than this saw too little of the part.
constexpr std::int64_t kMinAreaPoints = 2000;

void CheckSpeed(double speed_mm_per_s) {
  internal::CheckRange(
      std::isfinite(speed_mm_per_s) && speed_mm_per_s >= 1.0 && speed_mm_per_s <= 100.0,
      "sweep_speed_mm_per_s",
      fmt::format("sweep_speed_mm_per_s must be in [1, 100], got {}", speed_mm_per_s));
}

double AngleOf(const Eigen::Matrix3d& R) { return Eigen::AngleAxisd(R).angle(); }

// The organised normals of every scan, one cloud.
localisation::OrientedCloud Concatenated(const std::vector<localisation::ScanCloud>& scans) {
  localisation::OrientedCloud all;
  for (const localisation::ScanCloud& s : scans) {
    localisation::OrientedCloud one = localisation::OrganisedNormals(s);
    all.points.insert(all.points.end(), one.points.begin(), one.points.end());
    all.normals.insert(all.normals.end(), one.normals.begin(), one.normals.end());
    all.boundary.insert(all.boundary.end(), one.boundary.begin(), one.boundary.end());
  }
  return all;
}

localisation::ScanCloud InFrame(localisation::ScanCloud scan, const Eigen::Isometry3d& T) {
  for (Eigen::Vector3d& p : scan.points) {
    if (!std::isnan(p.x())) p = T * p;
  }
  for (Eigen::Vector3d& o : scan.origins) o = T * o;
  return scan;
}

// Of the first round's starts (the coarse pose has no tilt).
constexpr double kTiltStartRad = 3.0 * M_PI / 180.0;

// Whether registration `a` fits better than `b`: converged first, then more of the samples
// paired (a wrong basin pairs fewer), then the lower residual.
bool Better(const localisation::IcpResult& a, const localisation::IcpResult& b) {
  if (a.converged != b.converged) return a.converged;
  if (std::abs(a.inlier_fraction - b.inlier_fraction) > 0.02) {
    return a.inlier_fraction > b.inlier_fraction;
  }
  return a.rms_mm < b.rms_mm;
}

// The weakest direction of the normal matrix against the strongest.
double Condition(const localisation::IcpResult& r) {
  const double strongest = r.conditioning(5);
  return strongest > 0.0 ? std::max(0.0, r.conditioning(0)) / strongest : 0.0;
}

}  // namespace

const char* ToString(CoarseSource source) {
  switch (source) {
    case CoarseSource::kGiven:
      return "given";
    case CoarseSource::kOverheadCamera:
      return "overhead_camera";
  }
  return "unknown";
}

std::string Cell::NewReferencePartId(const std::string& requested) {
  return WithDatabase([&](storage::Database& db) {
    storage::ReferencePartRepository parts(db);
    const auto taken = [&](const std::string& id) {
      try {
        parts.Get(id);
        return true;
      } catch (const storage::NotFoundError&) {
        return false;
      }
    };
    return internal::NewResourceId("part", requested, "reference_part_id", "referenceParts",
                                   "REFERENCE_PART_EXISTS", "choose another id", taken);
  });
}

ReferencePartRecord Cell::ParseReferencePart(storage::ReferencePart stored) {
  ReferencePartRecord record;
  record.stored = std::move(stored);
  const std::string& id = record.stored.id;
  try {
    record.key_areas = localisation::KeyAreasFromJson(record.stored.key_areas_json);
  } catch (const std::invalid_argument& e) {
    throw Error(ErrorCode::kInternal, "REFERENCE_PART_CORRUPT",
                fmt::format("referenceParts/{}: its key areas cannot be read: {}", id, e.what()));
  }
  if (!record.stored.silhouette_json.empty()) {
    try {
      record.silhouette = vision::SilhouetteFromJson(record.stored.silhouette_json);
    } catch (const std::invalid_argument& e) {
      throw Error(
          ErrorCode::kInternal, "REFERENCE_PART_CORRUPT",
          fmt::format("referenceParts/{}: its silhouette cannot be read: {}", id, e.what()));
    }
  }
  return record;
}

ReferencePartRecord Cell::GetReferencePart(const std::string& id) {
  return ParseReferencePart(WithDatabase(
      [&](storage::Database& db) { return storage::ReferencePartRepository(db).Get(id); }));
}

void Cell::DeleteReferencePart(const std::string& id) {
  WithDatabase([&](storage::Database& db) { storage::ReferencePartRepository(db).Delete(id); });
  std::lock_guard lock(references_mutex_);
  references_.erase(id);
}

std::shared_ptr<const Cell::IndexedPart> Cell::IndexedReferencePart(const std::string& id) {
  {
    std::lock_guard lock(references_mutex_);
    const auto it = references_.find(id);
    if (it != references_.end()) return it->second;
  }
  const ReferencePartRecord record = GetReferencePart(id);
  auto part = std::make_shared<IndexedPart>();
  part->stored = record.stored;
  part->key_areas = record.key_areas;
  part->silhouette = record.silhouette;
  std::vector<localisation::ScanCloud> scans;
  try {
    scans = localisation::DecodeScans(record.stored.reference_scans);
  } catch (const localisation::ScanCloudError& e) {
    throw Error(
        ErrorCode::kInternal, "REFERENCE_PART_CORRUPT",
        fmt::format("referenceParts/{}: its reference scans cannot be read: {}", id, e.what()));
  }
  part->indexed = std::make_unique<localisation::IndexedReference>(Concatenated(scans));
  std::lock_guard lock(references_mutex_);
  // Another caller may have built it meanwhile; the first one stays.
  return references_.emplace(id, std::move(part)).first->second;
}

namespace {

// A sweep with the laser turned half a turn about its view: the same line over the same
// surface from the same view (its points in the other order), with the wrist elsewhere. Where
// the arm cannot make one (out of reach, or through a wrist singularity), it may make the other.
localisation::SweepEnds Turned(const localisation::SweepEnds& ends) {
  const Eigen::Isometry3d half(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitZ()));
  return {ends.start * half, ends.end * half};
}

}  // namespace

// The first unreachable end of the sweep `ends`' (laser poses) for the flange, or "" when both
// are reachable.
std::string Cell::UnreachableEnd(const localisation::SweepEnds& ends,
                                 const Eigen::Isometry3d& T_wrist_laser) {
  Robot& arm = hardware_->robot();
  const Eigen::Isometry3d T_laser_tool = T_wrist_laser.inverse() * arm.tool().ToIsometry();
  for (const Eigen::Isometry3d* T : {&ends.start, &ends.end}) {
    const ReachabilityResult reach = arm.CheckReachable(Pose::FromIsometry(*T * T_laser_tool));
    if (!reach.reachable) {
      return fmt::format("{} end: {}", T == &ends.start ? "first" : "last", reach.message);
    }
  }
  return {};
}

// Checks that every sweep of `areas` for a part at `T_base_part` is reachable (as planned or
// with the laser turned), naming the first that is not.
void Cell::CheckSweepsReachable(const std::vector<localisation::KeyArea>& areas,
                                const Eigen::Isometry3d& T_base_part,
                                const Eigen::Isometry3d& T_wrist_laser, const char* field) {
  for (const localisation::KeyArea& area : areas) {
    const localisation::SweepEnds ends = localisation::SweepFor(area, T_base_part);
    const std::string why = UnreachableEnd(ends, T_wrist_laser);
    if (!why.empty() && !UnreachableEnd(Turned(ends), T_wrist_laser).empty()) {
      throw Error(ErrorCode::kFailedPrecondition, "KEY_AREA_UNREACHABLE",
                  fmt::format("the sweep of key area \"{}\" is out of reach ({}), with the laser "
                              "turned too",
                              area.name, why),
                  field);
    }
  }
}

std::vector<localisation::ScanCloud> Cell::ScanKeyAreas(
    OperationContext& context, const std::vector<localisation::KeyArea>& areas,
    const Eigen::Isometry3d& T_base_part, const Eigen::Isometry3d& T_wrist_laser,
    double speed_mm_per_s, double first_percent, double last_percent, bool require_points,
    std::vector<KeyAreaScan>* figures) {
  std::vector<localisation::ScanCloud> scans;
  for (std::size_t a = 0; a < areas.size(); ++a) {
    const localisation::KeyArea& area = areas[a];
    context.ReportProgress(
        fmt::format("scanning key area \"{}\" ({} of {})", area.name, a + 1, areas.size()),
        first_percent + (last_percent - first_percent) * static_cast<double>(a) /
                            static_cast<double>(areas.size()));
    const localisation::SweepEnds planned = localisation::SweepFor(area, T_base_part);
    const double rate_hz = speed_mm_per_s / area.spacing_mm;
    const double floor_mm = options_.calibration.table_height_mm + kTableClearanceMm;
    localisation::ScanCloud scan;
    const auto sweep = [&](const localisation::SweepEnds& ends) {
      scan = localisation::ScanCloud();
      scan.key_area = area.name;
      return SweepProfiles(
          context, ends.start * T_wrist_laser.inverse(), ends.end * T_wrist_laser.inverse(),
          speed_mm_per_s, rate_hz, "key area \"" + area.name + "\"", [&](const ScanSample& s) {
            localisation::AppendProfileRow(area, s.pose->T_base_wrist.ToIsometry() * T_wrist_laser,
                                           s.profile, floor_mm, scan);
          });
    };
    // As planned, or with the laser turned when the arm cannot make the planned sweep (refused
    // before it moves along it).
    SweepSequences sequences;
    const bool turn_first = !UnreachableEnd(planned, T_wrist_laser).empty();
    // A sweep the arm refuses both ways (at a wrist singularity from the configuration the
    // earlier sweeps left it in) ends the operation with the reason, like one out of reach.
    const auto refused = [&](const DriverError& e) {
      return Error(ErrorCode::kFailedPrecondition, "KEY_AREA_UNREACHABLE",
                   fmt::format("the sweep of key area \"{}\" is out of reach from the arm's "
                               "configuration ({}), with the laser turned too; nothing was stored",
                               area.name, e.what()),
                   "key_areas");
    };
    try {
      sequences = sweep(turn_first ? Turned(planned) : planned);
    } catch (const DriverError& e) {
      if (e.reason() != DriverErrorReason::kSingular) throw;
      if (turn_first) throw refused(e);
      spdlog::info("key area \"{}\": {}; sweeping it with the laser turned", area.name, e.what());
      try {
        sequences = sweep(Turned(planned));
      } catch (const DriverError& again) {
        if (again.reason() != DriverErrorReason::kSingular) throw;
        throw refused(again);
      }
    }
    KeyAreaScan f;
    f.key_area = area.name;
    f.profiles = static_cast<std::int64_t>(sequences.last - sequences.first + 1);
    f.unpaired = sequences.unpaired;
    f.points = static_cast<std::int64_t>(scan.ValidCount());
    if (require_points && (scan.height < 3 || f.points < kMinAreaPoints)) {
      throw Error(ErrorCode::kFailedPrecondition, "KEY_AREA_NOT_SEEN",
                  fmt::format("the sweep of key area \"{}\" saw {} points of the part in {} "
                              "profiles (at least {} needed): is the part there, and the area "
                              "on it? Nothing was stored",
                              area.name, f.points, scan.height, kMinAreaPoints));
    }
    figures->push_back(f);
    scans.push_back(std::move(scan));
  }
  return scans;
}

OperationSnapshot Cell::StartCreateReferencePart(const ReferencePartRequest& request,
                                                 const CommandContext& command) {
  CheckSpeed(request.sweep_speed_mm_per_s);
  internal::CheckRange(
      request.key_areas.empty() || (request.key_areas.size() >= 2 && request.key_areas.size() <= 4),
      "key_areas",
      fmt::format("a reference part has 2 to 4 key areas (or none given: the defaults), got {}",
                  request.key_areas.size()));
  for (std::size_t i = 0; i < request.key_areas.size(); ++i) {
    const std::string why = localisation::ValidateKeyArea(request.key_areas[i]);
    internal::CheckRange(why.empty(), "key_areas", fmt::format("key_areas[{}]: {}", i, why));
    for (std::size_t j = 0; j < i; ++j) {
      internal::CheckRange(
          request.key_areas[j].name != request.key_areas[i].name, "key_areas",
          fmt::format("key_areas[{}]: the name \"{}\" is repeated", i, request.key_areas[i].name));
    }
  }
  if (request.path_ids.empty() && (request.key_areas.empty() || !request.T_base_part)) {
    throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                "paths is required (a path taught on the part) unless both the part frame and "
                "the key areas are given",
                "paths");
  }
  if (request.T_base_part) {
    internal::CheckRange(request.T_base_part->position_mm.allFinite() &&
                             std::abs(request.T_base_part->orientation.norm() - 1.0) < 1e-6,
                         "part_pose", "part_pose must be finite with a unit quaternion");
  }
  const double max_rate = hardware_->scanner().info().max_rate_hz;
  const std::string id = NewReferencePartId(request.reference_part_id);

  // The paths: each exists and has no reference part yet; the first gives the defaults.
  std::vector<Eigen::Isometry3d> first_path;
  WithDatabase([&](storage::Database& db) {
    storage::PathRepository paths(db);
    for (std::size_t i = 0; i < request.path_ids.size(); ++i) {
      const storage::Path path = paths.Get(request.path_ids[i]);
      if (!path.reference_part_id.empty()) {
        throw Error(ErrorCode::kFailedPrecondition, "PATH_HAS_REFERENCE_PART",
                    fmt::format("paths/{} was taught on referenceParts/{} already", path.id,
                                path.reference_part_id),
                    "paths");
      }
      if (i == 0) {
        for (const Pose& p : paths.LoadPoses(path.id)) first_path.push_back(p.ToIsometry());
      }
    }
  });
  const Eigen::Isometry3d T_base_part = request.T_base_part
                                            ? request.T_base_part->ToIsometry()
                                            : localisation::DefaultPartFrame(first_path);
  std::vector<localisation::KeyArea> areas = request.key_areas;
  if (areas.empty()) {
    std::vector<Eigen::Isometry3d> in_part;
    in_part.reserve(first_path.size());
    for (const Eigen::Isometry3d& T : first_path) in_part.push_back(T_base_part.inverse() * T);
    try {
      areas = localisation::DefaultKeyAreas(in_part);
    } catch (const std::invalid_argument& e) {
      throw Error(ErrorCode::kFailedPrecondition, "PATH_TOO_SHORT",
                  fmt::format("paths/{} gives no default key areas: {}", request.path_ids.front(),
                              e.what()),
                  "paths");
    }
  }
  for (const localisation::KeyArea& a : areas) {
    const double rate = request.sweep_speed_mm_per_s / a.spacing_mm;
    internal::CheckRange(
        rate <= max_rate, "sweep_speed_mm_per_s",
        fmt::format("key area \"{}\": {} mm/s at {} mm a profile needs {} Hz, "
                    "above the scanner's {} Hz",
                    a.name, request.sweep_speed_mm_per_s, a.spacing_mm, rate, max_rate));
  }
  const storage::Calibration laser = ActiveLaserCalibration();
  const Eigen::Isometry3d T_wrist_laser = laser.T_wrist_x->ToIsometry();
  // The silhouette is taken when the overhead camera can be used; without it the part can be
  // localised from a given coarse pose only.
  std::string no_overhead;
  const std::optional<OverheadView> overhead = LoadOverheadView(&no_overhead);
  if (!overhead) {
    spdlog::info("referenceParts/{} gets no silhouette: {}", id, no_overhead);
  }
  const std::string camera_id = options_.calibration.overhead_camera;
  std::vector<std::string> devices = {kRobotDevice, kScannerDevice};
  if (overhead) devices.push_back(CameraDevice(camera_id));
  const bool detach = Detach(command);

  std::lock_guard lock(devices_mutex_);
  for (const std::string& device : devices) CheckCommand(command, "CreateReferencePart", device);
  internal::CheckNotJogging(hardware_->robot().ReadState());
  if (hardware_->scanner().mode() == ScannerMode::kFreeRunning) {
    throw Error(ErrorCode::kFailedPrecondition, "SCANNER_RUNNING",
                "the scanner is free-running; stop it (StopProfileScanner) first");
  }
  CheckSweepsReachable(areas, T_base_part, T_wrist_laser, "key_areas");

  return operations_.Start(
      {.kind = "create_reference_part",
       .target = storage::ReferencePartRepository::ResourceName(id),
       .result_type = OperationResultType("create_reference_part"),
       .devices = devices,
       .lease_id = command.lease_id,
       .detached = detach},
      [this, request, id, areas, T_base_part, laser, T_wrist_laser,
       overhead](OperationContext& context) -> std::any {
        const CellTime started = hardware_->clock().now();
        ReferencePartResult result;
        result.key_areas = areas;
        const std::vector<localisation::ScanCloud> scans =
            ScanKeyAreas(context, areas, T_base_part, T_wrist_laser, request.sweep_speed_mm_per_s,
                         0.0, 85.0, true, &result.scans);
        context.ReportProgress("indexing the reference scans", 85.0);
        std::vector<localisation::ScanCloud> in_part;
        in_part.reserve(scans.size());
        for (const localisation::ScanCloud& s : scans) {
          in_part.push_back(InFrame(s, T_base_part.inverse()));
        }
        auto part = std::make_shared<IndexedPart>();
        const localisation::OrientedCloud cloud = Concatenated(in_part);
        part->indexed = std::make_unique<localisation::IndexedReference>(cloud);
        // The reference registered on itself: its conditioning says whether the key areas hold
        // every degree of freedom.
        const localisation::IcpResult self = localisation::RegisterPointToPlane(
            cloud, *part->indexed, Eigen::Isometry3d::Identity());
        result.degenerate = self.degenerate;
        result.condition = Condition(self);
        if (self.degenerate) {
          throw Error(ErrorCode::kFailedPrecondition, "KEY_AREAS_DEGENERATE",
                      fmt::format("the key areas leave a degree of freedom of the part free "
                                  "(weakest direction {:.2e} of the strongest); choose areas "
                                  "that see faces of three directions between them. Nothing was "
                                  "stored",
                                  result.condition));
        }
        storage::ReferencePart stored;
        if (overhead) {
          // The part's silhouette on the plane of its top (the highest the laser saw of it).
          const cv::Mat image = OverheadImage(context, "the reference's image", 88.0);
          double top_mm = -std::numeric_limits<double>::infinity();
          for (const localisation::ScanCloud& scan : scans) {
            for (const Eigen::Vector3d& p : scan.points) {
              if (!std::isnan(p.x())) top_mm = std::max(top_mm, p.z());
            }
          }
          const Eigen::Vector3d x = T_base_part.linear().col(0);
          try {
            result.silhouette = vision::LearnSilhouette(
                image, overhead->background, overhead->model, top_mm,
                T_base_part.translation().head<2>(), std::atan2(x.y(), x.x()),
                internal::CellSilhouetteSettings());
          } catch (const std::invalid_argument& e) {
            throw Error(ErrorCode::kFailedPrecondition, "SILHOUETTE_NOT_LEARNED",
                        fmt::format("the overhead camera cannot learn the part: {} (table "
                                    "background tableBackgrounds/{}); nothing was stored",
                                    e.what(), overhead->background_id));
          }
          stored.template_png = internal::EncodePng(image);
          stored.silhouette_json = vision::SilhouetteToJson(*result.silhouette);
          stored.calibration_ids.push_back(overhead->calibration.id);
        }
        stored.id = id;
        stored.display_name = request.display_name.empty() ? id : request.display_name;
        stored.key_areas_json = localisation::KeyAreasToJson(areas);
        stored.reference_scans = localisation::EncodeScans(in_part);
        stored.T_base_part = Pose::FromIsometry(T_base_part);
        stored.T_base_part.orientation.normalize();
        stored.calibration_ids.push_back(laser.id);
        stored.produced_by = "operations/" + context.operation_id();
        context.ThrowIfCancelled("the reference part");
        context.ReportProgress("storing", 95.0);
        result.reference_part = WithDatabase([&](storage::Database& db) {
          return storage::ReferencePartRepository(db).Create(stored, request.path_ids);
        });
        result.linked_path_ids = request.path_ids;
        part->stored = result.reference_part;
        part->key_areas = areas;
        part->silhouette = result.silhouette;
        {
          std::lock_guard cache(references_mutex_);
          references_[id] = std::move(part);
        }
        result.cell_time_s = ToSeconds(hardware_->clock().now() - started);
        spdlog::info("stored referenceParts/{}: {} key areas, {} bytes of scans, paths linked: {}",
                     id, areas.size(), result.reference_part.reference_scans.size(),
                     fmt::join(request.path_ids, ", "));
        return result;
      });
}

OperationSnapshot Cell::StartLocalisePart(const LocaliseRequest& request,
                                          const CommandContext& command) {
  CheckSpeed(request.sweep_speed_mm_per_s);
  const LocalisationGate& gate = request.gate;
  internal::CheckRange(
      std::isfinite(gate.max_rms_mm) && gate.max_rms_mm > 0.0 && gate.max_rms_mm <= 10.0,
      "gate.max_rms_mm",
      fmt::format("gate.max_rms_mm must be in (0, 10], got {}", gate.max_rms_mm));
  for (const auto& [value, field] :
       {std::pair<double, const char*>{gate.min_inlier_fraction, "gate.min_inlier_fraction"},
        {gate.min_area_inlier_fraction, "gate.min_area_inlier_fraction"}}) {
    internal::CheckRange(value >= 0.0 && value <= 1.0, field,
                         fmt::format("{} must be in [0, 1], got {}", field, value));
  }
  internal::CheckRange(
      gate.min_condition > 0.0 && gate.min_condition < 1.0, "gate.min_condition",
      fmt::format("gate.min_condition must be in (0, 1), got {}", gate.min_condition));
  internal::CheckRange(request.max_rounds >= 1 && request.max_rounds <= 4, "max_rounds",
                       fmt::format("max_rounds must be in [1, 4], got {}", request.max_rounds));
  internal::CheckRange(
      std::isfinite(request.rescan_threshold_mm) && request.rescan_threshold_mm >= 0.0,
      "rescan_threshold_mm",
      fmt::format("rescan_threshold_mm must be >= 0, got {}", request.rescan_threshold_mm));
  if (request.reference_part_id.empty()) {
    throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                "reference_part is required: the reference part to localise against",
                "reference_part");
  }
  if (request.coarse_T_base_part) {
    internal::CheckRange(request.coarse_T_base_part->position_mm.allFinite() &&
                             std::abs(request.coarse_T_base_part->orientation.norm() - 1.0) < 1e-6,
                         "coarse_part_pose",
                         "coarse_part_pose must be finite with a unit quaternion");
  }
  const std::string id = WithDatabase([&](storage::Database& db) {
    storage::LocalisationRepository records(db);
    const auto taken = [&](const std::string& candidate) {
      try {
        records.Get(candidate);
        return true;
      } catch (const storage::NotFoundError&) {
        return false;
      }
    };
    return internal::NewResourceId("loc", request.localisation_id, "localisation_id",
                                   "localisations", "LOCALISATION_EXISTS", "choose another id",
                                   taken);
  });
  const std::shared_ptr<const IndexedPart> reference =
      IndexedReferencePart(request.reference_part_id);
  // Without a given coarse pose, the overhead camera gives it.
  std::optional<OverheadView> overhead;
  if (!request.coarse_T_base_part) {
    std::string why;
    if (!reference->silhouette) {
      why = fmt::format(
          "referenceParts/{} has no silhouette (it was taught without an overhead "
          "calibration and table background)",
          reference->stored.id);
    } else {
      overhead = LoadOverheadView(&why);
    }
    if (!overhead) {
      throw Error(ErrorCode::kFailedPrecondition, "COARSE_POSE_UNAVAILABLE",
                  fmt::format("the overhead camera cannot give the coarse pose: {}; give the "
                              "part's coarse pose (coarse_part_pose)",
                              why),
                  "coarse_part_pose");
    }
  }
  const storage::Calibration laser = ActiveLaserCalibration();
  const Eigen::Isometry3d T_wrist_laser = laser.T_wrist_x->ToIsometry();
  const double max_rate = hardware_->scanner().info().max_rate_hz;
  for (const localisation::KeyArea& a : reference->key_areas) {
    internal::CheckRange(request.sweep_speed_mm_per_s / a.spacing_mm <= max_rate,
                         "sweep_speed_mm_per_s",
                         fmt::format("key area \"{}\" at {} mm/s needs more than the scanner's "
                                     "{} Hz",
                                     a.name, request.sweep_speed_mm_per_s, max_rate));
  }
  std::vector<std::string> devices = {kRobotDevice, kScannerDevice};
  if (overhead) devices.push_back(CameraDevice(options_.calibration.overhead_camera));
  const bool detach = Detach(command);

  std::lock_guard lock(devices_mutex_);
  for (const std::string& device : devices) CheckCommand(command, "LocalisePart", device);
  internal::CheckNotJogging(hardware_->robot().ReadState());
  if (hardware_->scanner().mode() == ScannerMode::kFreeRunning) {
    throw Error(ErrorCode::kFailedPrecondition, "SCANNER_RUNNING",
                "the scanner is free-running; stop it (StopProfileScanner) first");
  }
  if (request.coarse_T_base_part) {
    CheckSweepsReachable(reference->key_areas, request.coarse_T_base_part->ToIsometry(),
                         T_wrist_laser, "coarse_part_pose");
  }

  return operations_.Start(
      {.kind = "localise_part",
       .target = storage::LocalisationRepository::ResourceName(id),
       .result_type = OperationResultType("localise_part"),
       .devices = devices,
       .lease_id = command.lease_id,
       .detached = detach},
      [this, request, id, reference, overhead, laser,
       T_wrist_laser](OperationContext& context) -> std::any {
        const CellTime started = hardware_->clock().now();
        LocaliseResult result;
        std::vector<Eigen::Isometry3d> starts;
        if (overhead) {
          result.coarse = LocateWithOverhead(context, *overhead, *reference);
          starts.push_back(result.coarse->T_base_part);
          if (result.coarse->symmetric) starts.push_back(result.coarse->alternative);
        } else {
          starts.push_back(request.coarse_T_base_part->ToIsometry());
        }
        const double first_percent = overhead ? 10.0 : 0.0;
        // Each coarse orientation in turn until one passes the gate (a symmetric silhouette
        // gives two); the first one's failure is the one reported.
        std::optional<Error> first_failure;
        std::optional<Attempt> passed;
        for (std::size_t k = 0; k < starts.size() && !passed; ++k) {
          const double span = (85.0 - first_percent) / static_cast<double>(starts.size());
          result.orientations_tried = static_cast<int>(k + 1);
          try {
            passed = LocaliseFrom(context, request, id, *reference, starts[k], T_wrist_laser,
                                  first_percent + span * static_cast<double>(k),
                                  first_percent + span * static_cast<double>(k + 1));
          } catch (const Error& e) {
            if (e.code() != ErrorCode::kFailedPrecondition || k + 1 == starts.size()) {
              if (!first_failure || e.code() != ErrorCode::kFailedPrecondition) throw;
              throw Error(first_failure->code(), first_failure->reason(),
                          fmt::format("{} (the silhouette's other orientation failed too: {})",
                                      first_failure->what(), e.what()));
            }
            first_failure = e;
            spdlog::info(
                "localisations/{}: the first orientation failed ({}); trying the "
                "silhouette's other one",
                id, e.what());
          }
        }
        context.ThrowIfCancelled("the localisation");
        const Eigen::Isometry3d coarse = passed->start;
        const Eigen::Isometry3d pose = passed->T_base_part;
        const localisation::IcpResult& icp = passed->rounds.back().registration;
        result.T_base_part = pose;
        result.rounds = passed->rounds;
        result.area_fits = passed->area_fits;

        storage::Localisation record;
        record.id = id;
        record.reference_part_id = reference->stored.id;
        record.T_base_part = Pose::FromIsometry(pose);
        record.T_base_part.orientation.normalize();
        record.coarse_T_base_part = Pose::FromIsometry(coarse);
        record.coarse_T_base_part.orientation.normalize();
        record.coarse_source =
            ToString(overhead ? CoarseSource::kOverheadCamera : CoarseSource::kGiven);
        if (result.coarse) {
          record.coarse_score = std::clamp(result.coarse->score, 0.0, 1.0);
          record.coarse_symmetric = result.coarse->symmetric;
        }
        record.rms_mm = icp.rms_mm;
        record.inlier_fraction = icp.inlier_fraction;
        record.iterations = icp.iterations;
        record.converged = icp.converged;
        record.degenerate = icp.degenerate;
        record.condition = Condition(icp);
        const Eigen::Isometry3d correction = coarse.inverse() * pose;
        record.translation_correction_mm = correction.translation().norm();
        record.rotation_correction_rad = AngleOf(correction.linear());
        record.calibration_ids = {laser.id};
        if (overhead) record.calibration_ids.push_back(overhead->calibration.id);
        record.produced_by = "operations/" + context.operation_id();
        context.ReportProgress("storing", 95.0);
        result.localisation = WithDatabase([&](storage::Database& db) {
          return storage::LocalisationRepository(db).Create(record);
        });
        result.cell_time_s = ToSeconds(hardware_->clock().now() - started);
        spdlog::info(
            "stored localisations/{} on referenceParts/{}: {} rounds, {:.4f} mm RMS, inliers "
            "{:.3f}, corrected the coarse pose by {:.3f} mm and {:.3f} deg",
            id, reference->stored.id, result.rounds.size(), icp.rms_mm, icp.inlier_fraction,
            record.translation_correction_mm, RadToDeg(record.rotation_correction_rad));
        return result;
      });
}

Cell::Attempt Cell::LocaliseFrom(OperationContext& context, const LocaliseRequest& request,
                                 const std::string& id, const IndexedPart& reference,
                                 const Eigen::Isometry3d& start,
                                 const Eigen::Isometry3d& T_wrist_laser, double first_percent,
                                 double last_percent) {
  const std::vector<localisation::KeyArea>& areas = reference.key_areas;
  Attempt attempt;
  attempt.start = start;
  Eigen::Isometry3d pose = start;
  std::vector<localisation::ScanCloud> scans;
  const double span = (last_percent - first_percent) / request.max_rounds;
  for (int round = 0; round < request.max_rounds; ++round) {
    LocalisationRound r;
    r.start_T_base_part = pose;
    CheckSweepsReachable(areas, pose, T_wrist_laser, "coarse_part_pose");
    const double from = first_percent + span * round;
    scans = ScanKeyAreas(context, areas, pose, T_wrist_laser, request.sweep_speed_mm_per_s, from,
                         from + 0.8 * span, false, &r.scans);
    context.ReportProgress(fmt::format("registering (round {})", round + 1), from + 0.8 * span);
    const localisation::IcpSettings settings = localisation::LocalisationRoundSettings(round == 0);
    const localisation::OrientedCloud moving = Concatenated(scans);
    r.registration =
        localisation::RegisterPointToPlane(moving, *reference.indexed, pose.inverse(), settings);
    if (round == 0) {
      // The coarse pose has no tilt, and a part tilted by up to 5 degrees puts the ends of the
      // key areas some 10 mm off: the first round also starts from the coarse pose tilted by
      // kTiltStartRad about the part's x and y, both ways, and keeps the registration that
      // pairs the most of its samples (then the lowest residual).
      const Eigen::Vector3d axes[] = {Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY()};
      for (const Eigen::Vector3d& axis : axes) {
        for (const double sign : {1.0, -1.0}) {
          const Eigen::Isometry3d tilted =
              pose * Eigen::Isometry3d(Eigen::AngleAxisd(sign * kTiltStartRad, axis));
          const localisation::IcpResult other = localisation::RegisterPointToPlane(
              moving, *reference.indexed, tilted.inverse(), settings);
          if (Better(other, r.registration)) r.registration = other;
        }
      }
    }
    // A round before the last that came near but did not settle hands its pose on: the next
    // round's rescans start from it.
    const bool last_round = round + 1 == request.max_rounds;
    if (!r.registration.converged &&
        (last_round || !r.registration.T_reference_moving.matrix().allFinite() ||
         r.registration.iterations == 0)) {
      const Eigen::Vector3d x = start.linear().col(0);
      throw Error(ErrorCode::kFailedPrecondition, "LOCALISATION_FAILED",
                  fmt::format("the key areas' scans do not register on referenceParts/{} (round "
                              "{}): {} (from the coarse pose x {:.2f} y {:.2f} mm, yaw {:.2f} "
                              "deg); nothing was stored",
                              reference.stored.id, round + 1, r.registration.failure_message,
                              start.translation().x(), start.translation().y(),
                              RadToDeg(std::atan2(x.y(), x.x()))));
    }
    const Eigen::Isometry3d found = r.registration.T_reference_moving.inverse();
    for (const localisation::KeyArea& a : areas) {
      const Eigen::Vector3d centre = a.T_part_laser * Eigen::Vector3d(0.0, 0.0, a.standoff_mm);
      r.correction_mm = std::max(r.correction_mm, (found * centre - pose * centre).norm());
    }
    spdlog::info(
        "localisations/{} round {}: {} iterations, {:.4f} mm RMS, {:.3f} paired, moved the key "
        "areas by up to {:.3f} mm",
        id, round + 1, r.registration.iterations, r.registration.rms_mm,
        r.registration.inlier_fraction, r.correction_mm);
    pose = found;
    attempt.rounds.push_back(r);
    if (r.registration.converged && r.correction_mm <= request.rescan_threshold_mm) break;
  }
  const LocalisationRound& last = attempt.rounds.back();
  const localisation::IcpResult& icp = last.registration;
  attempt.T_base_part = pose;
  attempt.area_fits = localisation::EvaluateFit(scans, *reference.indexed, icp.T_reference_moving);

  // The quality gate, every figure against its limit.
  const LocalisationGate& limits = request.gate;
  std::vector<std::string> failed;
  if (icp.rms_mm > limits.max_rms_mm) {
    failed.push_back(
        fmt::format("residual RMS {:.4f} mm above {:.4f} mm", icp.rms_mm, limits.max_rms_mm));
  }
  if (icp.inlier_fraction < limits.min_inlier_fraction) {
    failed.push_back(fmt::format("inlier fraction {:.3f} below {:.3f}", icp.inlier_fraction,
                                 limits.min_inlier_fraction));
  }
  for (const KeyAreaScan& scan : last.scans) {
    if (scan.points < kMinAreaPoints) {
      failed.push_back(fmt::format("key area \"{}\" saw {} points of the part (at least {})",
                                   scan.key_area, scan.points, kMinAreaPoints));
    }
  }
  for (const localisation::AreaFit& f : attempt.area_fits) {
    if (f.inlier_fraction < limits.min_area_inlier_fraction) {
      failed.push_back(fmt::format("key area \"{}\" fits with {:.3f} of its points, below {:.3f}",
                                   f.key_area, f.inlier_fraction, limits.min_area_inlier_fraction));
    }
  }
  const double condition = Condition(icp);
  if (icp.degenerate || condition < limits.min_condition) {
    failed.push_back(fmt::format("conditioning {:.2e} below {:.2e}{}", condition,
                                 limits.min_condition,
                                 icp.degenerate ? " (a degree of freedom is free)" : ""));
  }
  if (!failed.empty()) {
    const Eigen::Vector3d x = start.linear().col(0);
    throw Error(ErrorCode::kFailedPrecondition, "LOCALISATION_POOR_MATCH",
                fmt::format("the part does not match referenceParts/{}: {} (from the coarse pose "
                            "x {:.2f} y {:.2f} mm, yaw {:.2f} deg); nothing was stored",
                            reference.stored.id, fmt::join(failed, "; "), start.translation().x(),
                            start.translation().y(), RadToDeg(std::atan2(x.y(), x.x()))));
  }
  return attempt;
}

std::vector<Pose> Cell::TransferPath(const std::string& path_id,
                                     const std::string& localisation_id) {
  return WithDatabase([&](storage::Database& db) {
    storage::PathRepository paths(db);
    const storage::Path path = paths.Get(path_id);
    const storage::Localisation localised =
        storage::LocalisationRepository(db).Get(localisation_id);
    if (path.reference_part_id != localised.reference_part_id) {
      throw Error(
          ErrorCode::kFailedPrecondition, "PATH_NOT_ON_REFERENCE_PART",
          fmt::format("paths/{} was taught on {}, localisations/{} is against "
                      "referenceParts/{}",
                      path.id,
                      path.reference_part_id.empty() ? std::string("no reference part")
                                                     : "referenceParts/" + path.reference_part_id,
                      localised.id, localised.reference_part_id),
          "path");
    }
    const storage::ReferencePart reference =
        storage::ReferencePartRepository(db).Get(localised.reference_part_id);
    std::vector<Eigen::Isometry3d> taught;
    for (const Pose& p : paths.LoadPoses(path.id)) taught.push_back(p.ToIsometry());
    std::vector<Pose> out;
    for (const Eigen::Isometry3d& T : localisation::TransferPath(
             taught, reference.T_base_part.ToIsometry(), localised.T_base_part.ToIsometry())) {
      out.push_back(Pose::FromIsometry(T));
      out.back().orientation.normalize();
    }
    return out;
  });
}

}  // namespace cellsrv
