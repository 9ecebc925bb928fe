#include "cellsrv/calibration/tool_tip.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include <Eigen/SVD>

namespace cellsrv::calibration {

ToolTipFitResult FitToolTip(const std::vector<Eigen::Isometry3d>& T_base_wrist,
                            const ToolTipFitSettings& settings) {
  if (settings.min_poses < 3 || !(settings.max_condition_number > 1.0) ||
      !(settings.max_rms_residual_mm > 0.0)) {
    throw std::invalid_argument(
        "ToolTipFitSettings: min_poses must be at least 3 and the gates positive, got min_poses " +
        std::to_string(settings.min_poses));
  }
  ToolTipFitResult result;
  const Eigen::Index n = static_cast<Eigen::Index>(T_base_wrist.size());
  const auto fail = [&](const char* reason, const std::string& message, double figure,
                        double limit) {
    result.ok = false;
    result.failure_reason = reason;
    result.failure_message = message;
    result.failure_figure = figure;
    result.failure_limit = limit;
    return result;
  };
  if (n < settings.min_poses) {
    return fail(
        "TOO_FEW_POSES",
        "only " + std::to_string(n) + " poses, fewer than " + std::to_string(settings.min_poses), n,
        settings.min_poses);
  }
  // [R_i  -I] [t; P] = -o_i
  Eigen::MatrixXd A(3 * n, 6);
  Eigen::VectorXd b(3 * n);
  for (Eigen::Index i = 0; i < n; ++i) {
    A.block<3, 3>(3 * i, 0) = T_base_wrist[static_cast<std::size_t>(i)].rotation();
    A.block<3, 3>(3 * i, 3) = -Eigen::Matrix3d::Identity();
    b.segment<3>(3 * i) = -T_base_wrist[static_cast<std::size_t>(i)].translation();
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeThinU | Eigen::ComputeThinV);
  const auto& s = svd.singularValues();
  result.condition_number = s(5) > 0.0 ? s(0) / s(5) : std::numeric_limits<double>::infinity();
  if (!(result.condition_number <= settings.max_condition_number)) {
    return fail("ILL_CONDITIONED",
                "the orientations do not determine the tip: the system's condition number is "
                "above its limit",
                result.condition_number, settings.max_condition_number);
  }
  const Eigen::VectorXd x = svd.solve(b);
  result.tip_wrist_mm = x.head<3>();
  result.point_base_mm = x.tail<3>();
  const Eigen::VectorXd r = A * x - b;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double e = r.segment<3>(3 * i).norm();
    result.residuals_mm.push_back(e);
    result.max_residual_mm = std::max(result.max_residual_mm, e);
  }
  result.rms_residual_mm = std::sqrt(r.squaredNorm() / static_cast<double>(n));
  const double sigma2 = r.squaredNorm() / static_cast<double>(std::max<Eigen::Index>(1, 3 * n - 6));
  result.tip_covariance = (sigma2 * (A.transpose() * A).inverse()).block<3, 3>(0, 0);
  if (result.rms_residual_mm > settings.max_rms_residual_mm) {
    return fail("RESIDUAL_TOO_LARGE",
                "the poses do not agree on one tip point: the RMS residual [mm] is above its "
                "limit",
                result.rms_residual_mm, settings.max_rms_residual_mm);
  }
  result.ok = true;
  return result;
}

}  // namespace cellsrv::calibration
