// Manual teaching (docs/teaching.md "Manual teaching"): sessions in the server's memory that
// locate the feature in the live profile while the operator jogs, align the sensor so the laser
// plane is perpendicular to the path, record points and store them as a coarse path.

#include <algorithm>
#include <cmath>

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <Eigen/Eigenvalues>

#include "cell_internal.h"
#include "cellsrv/cell/cell.h"
#include "cellsrv/storage/calibration_repository.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/teaching/coarse_path.h"

namespace cellsrv {

namespace {

// A candidate of the alignment pass further than this from where the session's look had the
// feature (laser plane) is another feature [mm].
constexpr double kMaxPassOffsetMm = 3.0;
// Speed of the alignment's moves [mm/s].
constexpr double kAlignSpeedMmPerS = 20.0;

Eigen::Isometry3d LaserCalibrationPose(Cell& cell, const std::string& id) {
  const storage::Calibration laser = cell.WithDatabase(
      [&](storage::Database& db) { return storage::CalibrationRepository(db).Get(id); });
  return laser.T_wrist_x->ToIsometry();
}

}  // namespace

SessionLook Cell::MakeLook(const ScanSample& sample, const teaching::EdgeModel& model,
                           const Eigen::Isometry3d& T_wrist_laser) {
  SessionLook look;
  look.profile_sequence = sample.profile.sequence;
  look.T_base_tool = sample.pose->T_base_tool;
  look.T_base_laser = sample.pose->T_base_wrist.ToIsometry() * T_wrist_laser;
  const teaching::EdgeLocateResult located = teaching::LocateEdge(model, sample.profile);
  look.status = located.status;
  look.message = located.failure_message;
  for (std::size_t i = 0; i < located.candidates.size(); ++i) {
    const teaching::EdgeCandidate& c = located.candidates[i];
    const teaching::FeaturePoint f =
        teaching::ToBase(look.T_base_laser, c.point_mm, c.orientation_rad);
    look.candidates.push_back({c, f.position_mm, f.normal});
    if (located.ok() && look.chosen < 0 && c.in_range &&
        (c.point_mm - located.point_mm).norm() < 1e-9) {
      look.chosen = static_cast<int>(i);
    }
  }
  return look;
}

TeachingSession& Cell::SessionLocked(const std::string& session_id) {
  const auto it = sessions_.find(session_id);
  if (it == sessions_.end()) {
    throw Error(ErrorCode::kNotFound, "SESSION_NOT_FOUND",
                fmt::format("teachingSessions/{} does not exist (finished, deleted, or the server "
                            "restarted)",
                            session_id),
                "name");
  }
  return it->second;
}

TeachingSession Cell::CreateTeachingSession(const std::string& session_id,
                                            const std::string& edge_model_id) {
  if (edge_model_id.empty()) {
    throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                "edge_model is required: the model that finds the feature", "edge_model");
  }
  const EdgeModelRecord model = GetEdgeModel(edge_model_id);
  const storage::Calibration laser = ActiveLaserCalibration();
  std::lock_guard lock(sessions_mutex_);
  const std::string id = internal::NewResourceId(
      "manual", session_id, "teaching_session_id", "teachingSessions", "SESSION_EXISTS",
      "choose another id",
      [&](const std::string& candidate) { return sessions_.count(candidate) > 0; });
  if (sessions_.size() >= kMaxTeachingSessions) {
    throw Error(ErrorCode::kResourceExhausted, "TOO_MANY_SESSIONS",
                fmt::format("{} teaching sessions are open, the most there can be; finish or "
                            "delete one",
                            sessions_.size()));
  }
  TeachingSession session;
  session.id = id;
  session.edge_model_id = model.stored.id;
  session.laser_calibration_id = laser.id;
  session.create_time = std::chrono::system_clock::now();
  sessions_.emplace(id, session);
  spdlog::info("teachingSessions/{} started with edgeModels/{}", id, model.stored.id);
  return session;
}

TeachingSession Cell::GetTeachingSession(const std::string& session_id) {
  std::lock_guard lock(sessions_mutex_);
  return SessionLocked(session_id);
}

void Cell::DeleteTeachingSession(const std::string& session_id) {
  std::lock_guard lock(sessions_mutex_);
  SessionLocked(session_id);
  sessions_.erase(session_id);
}

SessionLook Cell::LocateInSession(const std::string& session_id, const CommandContext& command) {
  const TeachingSession session = GetTeachingSession(session_id);
  const EdgeModelRecord model = GetEdgeModel(session.edge_model_id);
  const Eigen::Isometry3d T_wrist_laser = LaserCalibrationPose(*this, session.laser_calibration_id);
  const ScanSample sample = TriggerProfile(true, command);
  SessionLook look = MakeLook(sample, model.model, T_wrist_laser);
  std::lock_guard lock(sessions_mutex_);
  SessionLocked(session_id).last_look = look;
  return look;
}

SessionLook Cell::ChooseCandidate(const std::string& session_id, int candidate_index) {
  std::lock_guard lock(sessions_mutex_);
  TeachingSession& session = SessionLocked(session_id);
  if (!session.last_look) {
    throw Error(ErrorCode::kFailedPrecondition, "NO_LOOK",
                "the session has not looked yet: LocateInSession first");
  }
  const int count = static_cast<int>(session.last_look->candidates.size());
  if (candidate_index < 0 || candidate_index >= count) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_ARGUMENT",
                fmt::format("candidate_index must be 0 to {} (the look's candidates), got {}",
                            count - 1, candidate_index),
                "candidate_index");
  }
  session.last_look->chosen = candidate_index;
  return *session.last_look;
}

OperationSnapshot Cell::StartAlignSensor(const AlignSensorRequest& request,
                                         const CommandContext& command) {
  internal::CheckRange(
      std::isfinite(request.pass_half_length_mm) && request.pass_half_length_mm >= 1.0 &&
          request.pass_half_length_mm <= 20.0,
      "pass_half_length_mm",
      fmt::format("pass_half_length_mm must be in [1, 20], got {}", request.pass_half_length_mm));
  const TeachingSession session = GetTeachingSession(request.session_id);
  const EdgeModelRecord model = GetEdgeModel(session.edge_model_id);
  const Eigen::Isometry3d T_wrist_laser = LaserCalibrationPose(*this, session.laser_calibration_id);
  // Where the session last had the feature in the laser plane (its chosen candidate), or the
  // model's sample place.
  Eigen::Vector2d expected = model.model.sample_point_mm;
  if (session.last_look && session.last_look->chosen >= 0) {
    expected = session.last_look->candidates[static_cast<std::size_t>(session.last_look->chosen)]
                   .candidate.point_mm;
  }
  const bool detach = Detach(command);

  std::lock_guard lock(devices_mutex_);
  CheckCommand(command, "AlignSensor", kRobotDevice);
  CheckCommand(command, "AlignSensor", kScannerDevice);
  Robot& arm = hardware_->robot();
  internal::CheckNotJogging(arm.ReadState());
  if (hardware_->scanner().mode() == ScannerMode::kFreeRunning) {
    throw Error(ErrorCode::kFailedPrecondition, "SCANNER_RUNNING",
                "the scanner is free-running; stop it (StopProfileScanner) first");
  }
  const Eigen::Isometry3d T_base_laser0 = arm.ReadState().T_base_wrist.ToIsometry() * T_wrist_laser;
  const Eigen::Isometry3d T_wrist_tool = arm.tool().ToIsometry();
  for (const double d : {-request.pass_half_length_mm, request.pass_half_length_mm}) {
    const Pose target = Pose::FromIsometry(T_base_laser0 * Eigen::Translation3d(d, 0.0, 0.0) *
                                           T_wrist_laser.inverse() * T_wrist_tool);
    arm.CheckReachable(target).ThrowIfUnreachable();
  }

  return operations_.Start(
      {.kind = "align_sensor",
       .target = "teachingSessions/" + session.id,
       .result_type = OperationResultType("align_sensor"),
       .devices = {kRobotDevice, kScannerDevice},
       .lease_id = command.lease_id,
       .detached = detach},
      [this, request, model, T_wrist_laser, T_base_laser0,
       expected](OperationContext& context) -> std::any {
        Robot& robot = hardware_->robot();
        const double h = request.pass_half_length_mm;
        std::vector<teaching::FeaturePoint> points;
        std::vector<Eigen::Vector2d> in_plane;
        int k = 0;
        for (const double d : {-h, -0.5 * h, 0.0, 0.5 * h, h}) {
          context.ReportProgress(fmt::format("look {} of 5", k + 1), 15.0 * k);
          ++k;
          MoveWristTo(context,
                      T_base_laser0 * Eigen::Translation3d(d, 0.0, 0.0) * T_wrist_laser.inverse(),
                      true, kAlignSpeedMmPerS, "the pass");
          WaitCellTime(context, robot_settle_time(), "the look");
          const ScanSample s = SnapshotWithPose(context);
          const teaching::EdgeLocateResult located = teaching::LocateEdge(model.model, s.profile);
          const teaching::EdgeCandidate* c =
              teaching::NearestCandidate(located, expected, kMaxPassOffsetMm);
          if (c == nullptr) continue;
          points.push_back(teaching::ToBase(s.pose->T_base_wrist.ToIsometry() * T_wrist_laser,
                                            c->point_mm, c->orientation_rad));
          in_plane.push_back(c->point_mm);
        }
        if (points.size() < 3) {
          throw Error(ErrorCode::kFailedPrecondition, "FEATURE_NOT_FOUND",
                      fmt::format("the alignment pass found the feature in {} of 5 looks, fewer "
                                  "than 3; the robot stays at the pass's end",
                                  points.size()));
        }
        // The line through the points: their centroid and principal direction.
        Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
        Eigen::Vector3d normal = Eigen::Vector3d::Zero();
        for (const auto& p : points) {
          centroid += p.position_mm;
          normal += p.normal;
        }
        centroid /= static_cast<double>(points.size());
        Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
        for (const auto& p : points) {
          scatter += (p.position_mm - centroid) * (p.position_mm - centroid).transpose();
        }
        const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(scatter);
        const Eigen::Vector3d x0 = T_base_laser0.linear().col(0);
        AlignSensorResult result;
        result.tangent = eigen.eigenvectors().col(2);
        if (result.tangent.dot(x0) < 0.0) result.tangent = -result.tangent;
        double sum = 0.0;
        for (const auto& p : points) {
          const Eigen::Vector3d r = p.position_mm - centroid;
          sum += (r - r.dot(result.tangent) * result.tangent).squaredNorm();
        }
        result.points_used = static_cast<int>(points.size());
        result.line_rms_mm = std::sqrt(sum / static_cast<double>(points.size()));

        // The turn from the laser's x onto the tangent: its axis is perpendicular to the x, so
        // it turns about the laser's y and z only.
        const Eigen::Quaterniond turn = Eigen::Quaterniond::FromTwoVectors(x0, result.tangent);
        const Eigen::AngleAxisd turn_axis(turn);
        const Eigen::Vector3d in_laser =
            T_base_laser0.linear().transpose() * (turn_axis.angle() * turn_axis.axis());
        result.rotation_y_rad = in_laser.y();
        result.rotation_z_rad = in_laser.z();
        Eigen::Isometry3d T_base_laser = Eigen::Isometry3d::Identity();
        T_base_laser.linear() = turn.toRotationMatrix() * T_base_laser0.linear();
        // The feature point at the middle of the pass, kept at its place in the laser plane or
        // put at the sample's.
        const Eigen::Vector3d middle =
            centroid +
            (points[points.size() / 2].position_mm - centroid).dot(result.tangent) * result.tangent;
        const Eigen::Vector2d place =
            request.keep_position ? in_plane[in_plane.size() / 2] : model.model.sample_point_mm;
        T_base_laser.translation() =
            middle - T_base_laser.linear() * Eigen::Vector3d(0.0, place.x(), place.y());
        const Eigen::Isometry3d T_base_wrist = T_base_laser * T_wrist_laser.inverse();
        robot.CheckReachable(Pose::FromIsometry(T_base_wrist * robot.tool().ToIsometry()))
            .ThrowIfUnreachable();
        context.ReportProgress("turning onto the tangent", 80.0);
        MoveWristTo(context, T_base_wrist, true, kAlignSpeedMmPerS, "the alignment");
        WaitCellTime(context, robot_settle_time(), "the look");
        result.look = MakeLook(SnapshotWithPose(context), model.model, T_wrist_laser);
        result.T_base_tool = robot.ReadState().T_base_tool;
        {
          std::lock_guard sessions_lock(sessions_mutex_);
          const auto it = sessions_.find(request.session_id);
          if (it != sessions_.end()) it->second.last_look = result.look;
        }
        return result;
      });
}

std::pair<RecordedPoint, int> Cell::RecordPoint(const RecordPointRequest& request) {
  for (int i = 0; i < 3; ++i) {
    internal::CheckRange(
        std::isfinite(request.rotation_rad[i]) && std::abs(request.rotation_rad[i]) <= M_PI + 1e-12,
        i == 0 ? "rotation_x_deg" : (i == 1 ? "rotation_y_deg" : "rotation_z_deg"),
        "a relative rotation must be finite and within +-180 degrees");
  }
  std::lock_guard lock(sessions_mutex_);
  TeachingSession& session = SessionLocked(request.session_id);
  if (!session.last_look) {
    throw Error(ErrorCode::kFailedPrecondition, "NO_LOOK",
                "the session has not looked yet: LocateInSession first");
  }
  const SessionLook& look = *session.last_look;
  if (look.candidates.empty()) {
    throw Error(ErrorCode::kFailedPrecondition, "FEATURE_NOT_FOUND",
                fmt::format("the last look (profile {}) did not find the feature: {} ({})",
                            look.profile_sequence, teaching::ToString(look.status), look.message));
  }
  if (look.chosen < 0) {
    throw Error(ErrorCode::kFailedPrecondition, "CANDIDATE_NOT_CHOSEN",
                fmt::format("the last look (profile {}) has {} candidates: choose one "
                            "(ChooseCandidate) first",
                            look.profile_sequence, look.candidates.size()));
  }
  if (!session.points.empty() && session.points.back().profile_sequence == look.profile_sequence) {
    throw Error(ErrorCode::kFailedPrecondition, "ALREADY_RECORDED",
                fmt::format("the look of profile {} is recorded already; look again first",
                            look.profile_sequence));
  }
  const SessionCandidate& c = look.candidates[static_cast<std::size_t>(look.chosen)];
  RecordedPoint point;
  point.position_mm = c.position_mm;
  point.normal = c.normal;
  point.profile_sequence = look.profile_sequence;
  point.score = c.candidate.score;
  point.orientation = request.orientation;
  point.rotation_rad = request.rotation_rad;
  point.tool_orientation = look.T_base_tool.orientation;
  session.points.push_back(point);
  return {point, static_cast<int>(session.points.size())};
}

FinishedSession Cell::FinishTeachingSession(const std::string& session_id,
                                            const std::string& path_id,
                                            const std::string& display_name) {
  const TeachingSession session = GetTeachingSession(session_id);
  if (session.points.size() < 2) {
    throw Error(ErrorCode::kFailedPrecondition, "TOO_FEW_POINTS",
                fmt::format("teachingSessions/{} has {} recorded point(s); a path needs two or "
                            "more",
                            session_id, session.points.size()));
  }
  const std::string id = NewPathId("manual", path_id);
  std::vector<Eigen::Vector3d> positions;
  for (const RecordedPoint& p : session.points) positions.push_back(p.position_mm);
  std::vector<Eigen::Vector3d> tangents;
  try {
    tangents = teaching::PolylineTangents(positions);
  } catch (const std::invalid_argument& e) {
    throw Error(ErrorCode::kFailedPrecondition, "POINTS_REPEATED",
                fmt::format("teachingSessions/{}: {}", session_id, e.what()));
  }
  FinishedSession finished;
  for (std::size_t i = 0; i < positions.size(); ++i) {
    const RecordedPoint& p = session.points[i];
    Eigen::Isometry3d T = teaching::FeatureFrame(positions[i], tangents[i], p.normal);
    if (p.orientation == RecordOrientation::kTool) {
      T.linear() = p.tool_orientation.normalized().toRotationMatrix();
    }
    T.linear() = T.linear() * (Eigen::AngleAxisd(p.rotation_rad.x(), Eigen::Vector3d::UnitX()) *
                               Eigen::AngleAxisd(p.rotation_rad.y(), Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(p.rotation_rad.z(), Eigen::Vector3d::UnitZ()))
                                  .toRotationMatrix();
    finished.poses.push_back(Pose::FromIsometry(T));
    finished.poses.back().orientation.normalize();
  }
  storage::Path path;
  path.id = id;
  path.display_name = display_name.empty() ? id : display_name;
  path.kind = storage::PathKind::kCoarse;
  path.edge_model_id = session.edge_model_id;
  path.calibration_ids = {session.laser_calibration_id};
  path.produced_by = "teachingSessions/" + session_id;
  finished.path = WithDatabase([&](storage::Database& db) {
    return storage::PathRepository(db).Create(path, finished.poses);
  });
  {
    std::lock_guard lock(sessions_mutex_);
    sessions_.erase(session_id);
  }
  spdlog::info("teachingSessions/{} finished: paths/{} with {} points", session_id, id,
               finished.poses.size());
  return finished;
}

}  // namespace cellsrv
