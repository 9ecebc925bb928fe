// The overhead camera's part of localisation (docs/localisation.md): the image of the empty
// table (the background a part is told from), the reference part's silhouette, and the 2D coarse
// pose of a new part matched to it over a full turn.

#include <cmath>
#include <vector>

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <opencv2/imgcodecs.hpp>

#include "cell_internal.h"
#include "cellsrv/cell/cell.h"
#include "cellsrv/storage/calibration_repository.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/errors.h"

namespace cellsrv {

// The silhouette's match limit on the cell: a part tilted up to 5 degrees moves its top's outline
// against its foot by up to its height times sin 5 degrees (4 mm for the mock's 48 mm block),
// which no 2D pose takes out; a wrong part is the fine localisation's quality gate's to refuse.
vision::SilhouetteSettings internal::CellSilhouetteSettings() {
  vision::SilhouetteSettings s;
  s.max_mean_distance_mm = 5.0;
  return s;
}

storage::Blob internal::EncodePng(const cv::Mat& image) {
  std::vector<std::uint8_t> png;
  if (image.empty() || !cv::imencode(".png", image, png)) {
    throw Error(ErrorCode::kInternal, "IMAGE_ENCODING_FAILED",
                "the overhead camera's image could not be encoded as PNG");
  }
  return png;
}

std::optional<Cell::OverheadView> Cell::LoadOverheadView(std::string* why) {
  return WithDatabase([&](storage::Database& db) -> std::optional<OverheadView> {
    OverheadView view;
    try {
      view.calibration =
          storage::CalibrationRepository(db).GetActive(storage::CalibrationKind::kOverheadCamera);
    } catch (const storage::NotFoundError&) {
      *why = "there is no active overhead camera calibration (CalibrateOverheadCamera)";
      return std::nullopt;
    }
    try {
      view.model = vision::OverheadCameraModel::Deserialize(view.calibration.camera_parameters);
    } catch (const std::invalid_argument& e) {
      throw Error(ErrorCode::kInternal, "CALIBRATION_CORRUPT",
                  fmt::format("calibrations/{}: its camera model cannot be read: {}",
                              view.calibration.id, e.what()));
    }
    const std::optional<storage::TableBackground> newest =
        storage::TableBackgroundRepository(db).Newest();
    if (!newest) {
      *why = "there is no table background (CaptureTableBackground with the table empty)";
      return std::nullopt;
    }
    if (newest->calibration_id != view.calibration.id) {
      *why = fmt::format(
          "the newest table background tableBackgrounds/{} was taken with calibrations/{}, not "
          "the active overhead calibration calibrations/{}; take a new one "
          "(CaptureTableBackground with the table empty)",
          newest->id, newest->calibration_id, view.calibration.id);
      return std::nullopt;
    }
    view.background_id = newest->id;
    view.background = cv::imdecode(newest->image_png, cv::IMREAD_GRAYSCALE);
    if (view.background.empty()) {
      throw Error(ErrorCode::kInternal, "TABLE_BACKGROUND_CORRUPT",
                  fmt::format("tableBackgrounds/{}: its image cannot be decoded", newest->id));
    }
    return view;
  });
}

cv::Mat Cell::OverheadImage(OperationContext& context, const std::string& what, double percent) {
  Robot& robot = hardware_->robot();
  Pose park;
  park.position_mm = options_.calibration.overhead_park_mm;
  park.orientation = Eigen::Quaterniond(ReferenceFlangeOrientation());
  context.ReportProgress(fmt::format("parking the tool out of view for {}", what), percent);
  ApproachWrist(context, park.ToIsometry() * robot.tool().ToIsometry().inverse(), 50.0);
  WaitCellTime(context, robot_settle_time(), what);
  const CameraFrame frame = hardware_->camera(options_.calibration.overhead_camera).Grab();
  if (frame.image.empty()) {
    throw Error(ErrorCode::kUnavailable, "CAMERA_NO_IMAGE",
                fmt::format("the overhead camera gave no image for {}", what));
  }
  return frame.image;
}

CoarseLocation Cell::LocateWithOverhead(OperationContext& context, const OverheadView& view,
                                        const IndexedPart& reference) {
  const cv::Mat image = OverheadImage(context, "the part's image", 0.0);
  const vision::SilhouetteLocateResult seen =
      vision::LocateSilhouette(image, view.background, view.model, *reference.silhouette,
                               internal::CellSilhouetteSettings());
  if (!seen.ok()) {
    const char* reason = "SILHOUETTE_NOT_LOCATED";
    switch (seen.failure) {
      case vision::SilhouetteFailure::kNoPart:
        reason = "NO_PART_IN_VIEW";
        break;
      case vision::SilhouetteFailure::kSeveralParts:
        reason = "SEVERAL_PARTS_IN_VIEW";
        break;
      case vision::SilhouetteFailure::kOutOfView:
        reason = "PART_OUT_OF_VIEW";
        break;
      case vision::SilhouetteFailure::kPoorMatch:
        reason = "SILHOUETTE_POOR_MATCH";
        break;
      case vision::SilhouetteFailure::kInvalidInput:
      case vision::SilhouetteFailure::kNone:
        break;
    }
    throw Error(ErrorCode::kFailedPrecondition, reason,
                fmt::format("the overhead camera does not find referenceParts/{}: {}; nothing "
                            "was stored",
                            reference.stored.id, seen.message));
  }
  // The reference frame turned about base Z by the yaw found, at the seen X and Y; its height
  // and tilt are the reference's (the fine localisation finds the part's own).
  const Eigen::Isometry3d T_ref = reference.stored.T_base_part.ToIsometry();
  const Eigen::Vector3d x = T_ref.linear().col(0);
  const double reference_yaw = std::atan2(x.y(), x.x());
  const auto at = [&](double yaw) {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = Eigen::AngleAxisd(yaw - reference_yaw, Eigen::Vector3d::UnitZ()) * T_ref.linear();
    T.translation() = Eigen::Vector3d(seen.xy_mm.x(), seen.xy_mm.y(), T_ref.translation().z());
    return T;
  };
  CoarseLocation coarse;
  coarse.T_base_part = at(seen.yaw_rad);
  coarse.score = seen.score;
  coarse.mean_distance_mm = seen.mean_distance_mm;
  coarse.symmetric = seen.symmetric || reference.silhouette->symmetric;
  if (coarse.symmetric) {
    // The other orientation, turned about the reference centroid's place.
    const double other = seen.symmetric ? seen.symmetric_yaw_rad
                                        : seen.yaw_rad + reference.silhouette->symmetric_yaw_rad;
    const Eigen::Vector2d c = reference.silhouette->centroid_part_mm;
    const auto rot = [](double a) { return Eigen::Rotation2Dd(a).toRotationMatrix(); };
    const Eigen::Vector2d centroid = seen.xy_mm + rot(seen.yaw_rad) * c;
    const Eigen::Vector2d xy = centroid - rot(other) * c;
    coarse.alternative = at(other);
    coarse.alternative.translation().head<2>() = xy;
  }
  spdlog::info(
      "overhead camera: referenceParts/{} at x {:.2f} y {:.2f} mm, yaw {:.2f} deg, "
      "score {:.3f}{}",
      reference.stored.id, seen.xy_mm.x(), seen.xy_mm.y(), RadToDeg(seen.yaw_rad), seen.score,
      coarse.symmetric ? " (symmetric)" : "");
  return coarse;
}

OperationSnapshot Cell::StartCaptureTableBackground(const std::string& background_id,
                                                    const CommandContext& command) {
  const storage::Calibration overhead = WithDatabase([&](storage::Database& db) {
    try {
      return storage::CalibrationRepository(db).GetActive(
          storage::CalibrationKind::kOverheadCamera);
    } catch (const storage::NotFoundError&) {
      throw Error(ErrorCode::kFailedPrecondition, "NO_OVERHEAD_CALIBRATION",
                  "the table background is taken for the active overhead calibration: calibrate "
                  "the overhead camera (CalibrateOverheadCamera) first");
    }
  });
  const std::string id = WithDatabase([&](storage::Database& db) {
    storage::TableBackgroundRepository backgrounds(db);
    const auto taken = [&](const std::string& candidate) {
      try {
        backgrounds.Get(candidate);
        return true;
      } catch (const storage::NotFoundError&) {
        return false;
      }
    };
    return internal::NewResourceId("bg", background_id, "table_background_id", "tableBackgrounds",
                                   "TABLE_BACKGROUND_EXISTS", "choose another id", taken);
  });
  const std::string camera_id = options_.calibration.overhead_camera;
  const bool detach = Detach(command);

  std::lock_guard lock(devices_mutex_);
  hardware_->camera(camera_id);  // NOT_FOUND CAMERA_NOT_FOUND before anything moves
  CheckCommand(command, "CaptureTableBackground", kRobotDevice);
  CheckCommand(command, "CaptureTableBackground", CameraDevice(camera_id));
  Robot& arm = hardware_->robot();
  internal::CheckNotJogging(arm.ReadState());
  Pose park;
  park.position_mm = options_.calibration.overhead_park_mm;
  park.orientation = Eigen::Quaterniond(ReferenceFlangeOrientation());
  arm.CheckReachable(park).ThrowIfUnreachable();

  return operations_.Start(
      {.kind = "capture_table_background",
       .target = storage::TableBackgroundRepository::ResourceName(id),
       .result_type = OperationResultType("capture_table_background"),
       .devices = {kRobotDevice, CameraDevice(camera_id)},
       .lease_id = command.lease_id,
       .detached = detach},
      [this, id, overhead](OperationContext& context) -> std::any {
        const CellTime started = hardware_->clock().now();
        const cv::Mat image = OverheadImage(context, "the table background", 0.0);
        context.ThrowIfCancelled("the table background");
        context.ReportProgress("storing", 90.0);
        storage::TableBackground background;
        background.id = id;
        background.image_png = internal::EncodePng(image);
        background.calibration_id = overhead.id;
        background.produced_by = "operations/" + context.operation_id();
        TableBackgroundResult result;
        result.background = WithDatabase([&](storage::Database& db) {
          return storage::TableBackgroundRepository(db).Create(background);
        });
        result.width_px = image.cols;
        result.height_px = image.rows;
        result.cell_time_s = ToSeconds(hardware_->clock().now() - started);
        spdlog::info("stored tableBackgrounds/{} ({} x {} px, calibrations/{})", id, image.cols,
                     image.rows, overhead.id);
        return result;
      });
}

}  // namespace cellsrv
