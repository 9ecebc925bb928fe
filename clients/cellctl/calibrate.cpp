// cellctl's calibration commands (`calibrate laser|tool|overhead|verify`, `calibration
// list|show|activate|delete`) and the text forms of calibrations.

#include "calibrate.h"

#include <algorithm>
#include <cmath>
#include <iostream>
#include <map>

#include <fmt/format.h>

#include "client.h"
#include "output.h"

namespace cellctl {

namespace v1 = cell::v1;

namespace {

constexpr double kDegPerRad = 180.0 / 3.14159265358979323846;

const std::map<std::string, v1::CalibrationKind>& KindWords() {
  static const std::map<std::string, v1::CalibrationKind> kWords = {
      {"laser", v1::CALIBRATION_KIND_LASER},
      {"tool", v1::CALIBRATION_KIND_TOOL},
      {"overhead", v1::CALIBRATION_KIND_OVERHEAD_CAMERA}};
  return kWords;
}

// What the pose of a kind is.
const char* PoseLabel(v1::CalibrationKind kind) {
  switch (kind) {
    case v1::CALIBRATION_KIND_LASER:
      return "T_wrist_laser";
    case v1::CALIBRATION_KIND_TOOL:
      return "T_wrist_tool";
    default:
      return "pose";
  }
}

std::string VectorText(double x, double y, double z, int precision) {
  return fmt::format("[{:.{}f}, {:.{}f}, {:.{}f}]", x, precision, y, precision, z, precision);
}

std::string VectorText(const v1::Vector3Mm& v) {
  return VectorText(v.x_mm(), v.y_mm(), v.z_mm(), 4) + " mm";
}

// A figure or a label with its value, aligned.
void PrintNamed(const std::string& name, const std::string& value) {
  std::cout << fmt::format("  {:<32} = {}\n", name, value);
}

void PrintFigures(const google::protobuf::RepeatedPtrField<v1::CalibrationFigure>& figures) {
  std::cout << "figures        " << (figures.empty() ? "(none)" : "") << "\n";
  for (const auto& f : figures) PrintNamed(f.name(), fmt::format("{:.6g}", f.value()));
}

// The square roots of the covariance's diagonal, by label; a "_rad" one also in degrees.
void PrintStandardDeviations(const v1::Covariance& covariance) {
  const int n = covariance.labels_size();
  if (n == 0 || covariance.values_size() != n * n) {
    std::cout << "std deviation  (no covariance)\n";
    return;
  }
  std::cout << "std deviation  (square roots of the covariance diagonal)\n";
  for (int i = 0; i < n; ++i) {
    const std::string& label = covariance.labels(i);
    const double sigma = std::sqrt(std::max(0.0, covariance.values(i * n + i)));
    std::string value = fmt::format("{:.4g}", sigma);
    if (label.size() > 4 && label.compare(label.size() - 4, 4, "_rad") == 0) {
      value += fmt::format("  ({:.4g} deg)", sigma * kDegPerRad);
    }
    PrintNamed(label, value);
  }
}

}  // namespace

std::optional<v1::CalibrationKind> CalibrationKindFromWord(const std::string& word) {
  const auto found = KindWords().find(word);
  if (found == KindWords().end()) return std::nullopt;
  return found->second;
}

std::string CalibrationKindWord(v1::CalibrationKind kind) {
  for (const auto& [word, k] : KindWords()) {
    if (k == kind) return word;
  }
  return "unspecified";
}

std::string CalibrationName(const std::string& name_or_id) {
  return name_or_id.find('/') == std::string::npos ? "calibrations/" + name_or_id : name_or_id;
}

std::array<double, 3> RpyDeg(const v1::Quaternion& q) {
  const double n = std::sqrt(q.w() * q.w() + q.x() * q.x() + q.y() * q.y() + q.z() * q.z());
  if (!(n > 0.0)) return {0.0, 0.0, 0.0};
  const double w = q.w() / n;
  const double x = q.x() / n;
  const double y = q.y() / n;
  const double z = q.z() / n;
  // The rotation matrix's entries that R = Rz(yaw) Ry(pitch) Rx(roll) determines them by.
  const double r00 = 1.0 - 2.0 * (y * y + z * z);
  const double r10 = 2.0 * (x * y + w * z);
  const double r20 = 2.0 * (x * z - w * y);
  const double r21 = 2.0 * (y * z + w * x);
  const double r22 = 1.0 - 2.0 * (x * x + y * y);
  return {std::atan2(r21, r22) * kDegPerRad, std::asin(std::clamp(-r20, -1.0, 1.0)) * kDegPerRad,
          std::atan2(r10, r00) * kDegPerRad};
}

void PrintCalibration(const v1::Calibration& c) {
  std::cout << "calibration    " << c.name()
            << (c.display_name().empty() || c.name() == "calibrations/" + c.display_name()
                    ? ""
                    : "  \"" + c.display_name() + "\"")
            << "\n"
            << "kind           " << CalibrationKindWord(c.kind()) << "\n"
            << "active         " << (c.active() ? "yes" : "no") << "\n";
  if (c.has_wrist_pose()) {
    const auto& p = c.wrist_pose();
    const auto rpy = RpyDeg(p.orientation());
    std::cout << "pose           " << PoseLabel(c.kind()) << "\n"
              << "  position     " << VectorText(p.position()) << "\n"
              << "  rpy          " << VectorText(rpy[0], rpy[1], rpy[2], 4) << " deg\n"
              << "  quaternion   "
              << fmt::format("({:.6f}, {:.6f}, {:.6f}, {:.6f})", p.orientation().w(),
                             p.orientation().x(), p.orientation().y(), p.orientation().z())
              << "\n";
  }
  if (!c.camera_parameters().empty()) {
    std::cout << "camera model   " << c.camera_parameters().size() << " bytes\n";
  }
  std::cout << fmt::format("rms residual   {:.4f} mm\n", c.rms_residual_mm());
  std::cout << "inliers        " << c.inliers() << "\n"
            << "iterations     " << c.iterations() << "\n"
            << "converged      " << (c.converged() ? "yes" : "no") << "\n";
  PrintFigures(c.figures());
  std::cout << "poses used     " << c.poses_size() << "\n";
  PrintStandardDeviations(c.covariance());
  std::cout << "produced by    " << (c.produced_by().empty() ? "-" : c.produced_by()) << "\n"
            << "created        " << TimeText(c.create_time()) << "\n"
            << "inputs         " << (c.inputs().empty() ? "-" : c.inputs()) << "\n";
}

void PrintCalibrationLine(const v1::Calibration& c) {
  std::cout << fmt::format("{}  {}  {}  rms {:.4f} mm  {}  {}\n", c.name(),
                           CalibrationKindWord(c.kind()), c.active() ? "active" : "inactive",
                           c.rms_residual_mm(), TimeText(c.create_time()), c.display_name());
}

void PrintVerification(const v1::VerifyCalibrationResult& r) {
  const auto& d = r.drift_vector_mm();
  std::cout << "calibration    " << r.calibration() << "\n"
            << "verdict        " << (r.holds() ? "holds" : "NO LONGER HOLDS") << "\n"
            << fmt::format("drift          {:.4f} mm  (vector {})\n", r.drift_mm(),
                           VectorText(d.x_mm(), d.y_mm(), d.z_mm(), 4))
            << fmt::format("tolerance      {:.4f} mm\n", r.tolerance_mm());
  PrintFigures(r.figures());
  std::cout << "summary        " << r.summary() << "\n";
}

// --- the commands -----------------------------------------------------------------------------

int Client::CalibrateLaser(const v1::CalibrateLaserRequest& request, bool detach) {
  return RunProcedure<v1::CalibrateLaserResult>(
      *calibration_, &v1::CalibrationService::Stub::CalibrateLaser, request, detach,
      [](const v1::CalibrateLaserResult& r) {
        PrintCalibration(r.calibration());
        const auto used = std::count_if(r.sweeps().begin(), r.sweeps().end(),
                                        [](const v1::LaserSweep& s) { return s.used(); });
        std::cout << "ball centre    " << VectorText(r.ball_center_mm()) << " (measured)\n"
                  << "sweeps         " << r.sweeps_size() << " made, " << used << " used\n";
        for (const auto& s : r.sweeps()) {
          if (!s.used()) {
            std::cout << "  " << s.stage() << " sweep: " << s.rejected_reason() << "\n";
          }
        }
        return kExitOk;
      });
}

int Client::CalibrateTool(const v1::CalibrateToolRequest& request, bool detach) {
  return RunProcedure<v1::CalibrateToolResult>(
      *calibration_, &v1::CalibrationService::Stub::CalibrateTool, request, detach,
      [](const v1::CalibrateToolResult& r) {
        PrintCalibration(r.calibration());
        double worst_px = 0.0;
        for (const auto& p : r.poses()) {
          for (double e : p.pixel_error_px()) worst_px = std::max(worst_px, e);
        }
        std::cout << "tip at         " << VectorText(r.reference_point_mm()) << " (base)\n"
                  << "servo poses    " << r.poses_size()
                  << fmt::format(", largest remaining pixel error {:.3f} px\n", worst_px);
        return kExitOk;
      });
}

int Client::CalibrateOverhead(const v1::CalibrateOverheadCameraRequest& request, bool detach) {
  return RunProcedure<v1::CalibrateOverheadCameraResult>(
      *calibration_, &v1::CalibrationService::Stub::CalibrateOverheadCamera, request, detach,
      [](const v1::CalibrateOverheadCameraResult& r) {
        PrintCalibration(r.calibration());
        std::cout << fmt::format(
            "presentations  {}, tip detected in {}, {} kept by the fit\n"
            "residual       {:.3f} px RMS, {:.3f} mm RMS, {:.3f} mm max (in plan)\n",
            r.presentations_size(), r.detected(), r.inliers(), r.rms_residual_px(),
            r.rms_residual_mm(), r.max_residual_mm());
        return kExitOk;
      });
}

int Client::VerifyCalibration(const v1::VerifyCalibrationRequest& request, bool detach) {
  return RunProcedure<v1::VerifyCalibrationResult>(
      *calibration_, &v1::CalibrationService::Stub::VerifyCalibration, request, detach,
      [](const v1::VerifyCalibrationResult& r) {
        PrintVerification(r);
        if (r.holds()) return kExitOk;
        return Complain(fmt::format("{} no longer holds: drift {:.4f} mm, tolerance {:.4f} mm",
                                    r.calibration(), r.drift_mm(), r.tolerance_mm()),
                        kExitServerError);
      });
}

int Client::CalibrationList(v1::CalibrationKind kind) {
  v1::ListCalibrationsRequest request;
  request.set_kind(kind);
  v1::ListCalibrationsResponse all;
  do {
    grpc::ClientContext context;
    Deadline(context);
    v1::ListCalibrationsResponse page;
    if (const auto status = calibration_->ListCalibrations(&context, request, &page);
        !status.ok()) {
      return Fail(status);
    }
    for (auto& c : *page.mutable_calibrations()) *all.add_calibrations() = std::move(c);
    request.set_page_token(page.next_page_token());
  } while (!request.page_token().empty());
  if (options_.json) {
    PrintJson(all);
    return kExitOk;
  }
  if (all.calibrations().empty()) std::cout << "(no calibrations)\n";
  for (const auto& c : all.calibrations()) PrintCalibrationLine(c);
  return kExitOk;
}

int Client::CalibrationShow(const std::string& name) {
  v1::GetCalibrationRequest request;
  request.set_name(CalibrationName(name));
  return Call(*calibration_, &v1::CalibrationService::Stub::GetCalibration, request,
              [](const v1::GetCalibrationResponse& r) { PrintCalibration(r.calibration()); });
}

int Client::CalibrationActivate(const std::string& name) {
  // Only a tool calibration needs the lease (it sets the controller's tool), so look first.
  v1::GetCalibrationRequest get;
  get.set_name(CalibrationName(name));
  v1::GetCalibrationResponse found;
  grpc::ClientContext context;
  Deadline(context);
  if (const auto status = calibration_->GetCalibration(&context, get, &found); !status.ok()) {
    return Fail(status);
  }
  v1::ActivateCalibrationRequest request;
  request.set_name(get.name());
  const auto print = [](const v1::ActivateCalibrationResponse& r) {
    std::cout << "activated      ";
    PrintCalibrationLine(r.calibration());
    if (r.calibration().kind() == v1::CALIBRATION_KIND_TOOL && r.calibration().has_wrist_pose()) {
      std::cout << "robot tool     " << PoseText(r.calibration().wrist_pose()) << "\n";
    }
  };
  if (found.calibration().kind() != v1::CALIBRATION_KIND_TOOL) {
    return Call(*calibration_, &v1::CalibrationService::Stub::ActivateCalibration, request, print);
  }
  return WithLease([&](const CommandLease& lease) {
    return Call(*calibration_, &v1::CalibrationService::Stub::ActivateCalibration, request, print,
                &lease);
  });
}

int Client::CalibrationDelete(const std::string& name) {
  v1::DeleteCalibrationRequest request;
  request.set_name(CalibrationName(name));
  return Call(*calibration_, &v1::CalibrationService::Stub::DeleteCalibration, request,
              [&](const v1::DeleteCalibrationResponse&) {
                std::cout << "deleted        " << request.name() << "\n";
              });
}

}  // namespace cellctl
