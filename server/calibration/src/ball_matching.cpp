#include "cellsrv/calibration/ball_matching.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <sstream>
#include <stdexcept>

#include <Eigen/SVD>

namespace cellsrv::calibration {
namespace {

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0.0, -v.z(), v.y(), v.z(), 0.0, -v.x(), -v.y(), v.x(), 0.0;
  return m;
}

double AngleBetween(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a.transpose() * b).angle();
}

double ConditionNumber(const Eigen::JacobiSVD<Eigen::MatrixXd>& svd) {
  const auto& s = svd.singularValues();
  if (s.size() == 0 || s(s.size() - 1) <= 0.0) return std::numeric_limits<double>::infinity();
  return s(0) / s(s.size() - 1);
}

void Check(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument("BallMatchingSettings: " + what);
}

void Validate(const BallMatchingSettings& s) {
  Check(std::isfinite(s.ball_diameter_mm) && s.ball_diameter_mm > 0.0,
        "ball_diameter_mm must be positive, got " + std::to_string(s.ball_diameter_mm));
  Check(s.min_orientation_sweeps >= 3, "min_orientation_sweeps must be at least 3, got " +
                                           std::to_string(s.min_orientation_sweeps));
  Check(s.min_translation_orientations >= 3,
        "min_translation_orientations must be at least 3, got " +
            std::to_string(s.min_translation_orientations));
  Check(s.min_points_per_sweep >= 10,
        "min_points_per_sweep must be at least 10, got " + std::to_string(s.min_points_per_sweep));
  Check(s.max_orientation_iterations >= 1, "max_orientation_iterations must be at least 1");
  Check(s.orientation_tolerance_rad > 0.0, "orientation_tolerance_rad must be positive");
  Check(s.max_sweep_rms_mm > 0.0 && s.max_centre_residual_mm > 0.0 && s.max_condition_number > 1.0,
        "the gates must be positive (and the condition limit above 1)");
}

// The flange pose at which the plane of `T_wrist_laser` passes through `centre`, interpolated
// between the two profiles on either side; nullopt when the sweep does not cross it.
std::optional<Eigen::Isometry3d> CrossingPose(const BallSweep& sweep,
                                              const Eigen::Isometry3d& T_wrist_laser,
                                              const Eigen::Vector3d& centre) {
  std::optional<double> previous;
  for (std::size_t i = 0; i < sweep.profiles.size(); ++i) {
    const Eigen::Isometry3d T_base_laser = sweep.profiles[i].T_base_wrist * T_wrist_laser;
    const double d = T_base_laser.rotation().col(0).dot(centre - T_base_laser.translation());
    if (previous && ((*previous <= 0.0) != (d <= 0.0))) {
      const double f = *previous / (*previous - d);
      const Eigen::Isometry3d& a = sweep.profiles[i - 1].T_base_wrist;
      const Eigen::Isometry3d& b = sweep.profiles[i].T_base_wrist;
      Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
      T.linear() = Eigen::Quaterniond(a.rotation())
                       .slerp(f, Eigen::Quaterniond(b.rotation()))
                       .toRotationMatrix();
      T.translation() = a.translation() + f * (b.translation() - a.translation());
      return T;
    }
    previous = d;
  }
  return std::nullopt;
}

// Fits every sweep still in use with the mounting `X`; marks the ones that fail.
void FitSweeps(const std::vector<BallSweep>& sweeps, const std::vector<std::size_t>& indices,
               const Eigen::Isometry3d& X, const BallMatchingSettings& settings, bool find_crossing,
               bool gate_rms, std::vector<SweepFit>& fits) {
  for (const std::size_t i : indices) {
    SweepFit& fit = fits[i];
    if (!fit.used) continue;
    fit.sphere = MeasureBallCentre(sweeps[i], X, settings);
    if (!fit.sphere.ok()) {
      fit.used = false;
      fit.rejected_reason = "sphere fit failed: " + fit.sphere.failure_message;
      continue;
    }
    if (gate_rms && fit.sphere.rms_residual_mm > settings.max_sweep_rms_mm) {
      fit.used = false;
      std::ostringstream m;
      m << "sphere-fit RMS " << fit.sphere.rms_residual_mm << " mm above the limit "
        << settings.max_sweep_rms_mm << " mm";
      fit.rejected_reason = m.str();
      continue;
    }
    if (!find_crossing) {
      // A sweep keeps its flange orientation; the middle profile's stands for it.
      const auto& profiles = sweeps[i].profiles;
      fit.T_base_wrist_at_centre = profiles[profiles.size() / 2].T_base_wrist;
      continue;
    }
    const auto crossing = CrossingPose(sweeps[i], X, fit.sphere.centre_mm);
    if (!crossing) {
      fit.used = false;
      fit.rejected_reason = "the laser plane never crossed the ball centre";
      continue;
    }
    fit.T_base_wrist_at_centre = *crossing;
  }
}

BallMatchingResult& Fail(BallMatchingResult& result, std::string reason, std::string message,
                         double figure, double limit) {
  result.ok = false;
  result.failure_reason = std::move(reason);
  result.failure_message = std::move(message);
  result.failure_figure = figure;
  result.failure_limit = limit;
  return result;
}

std::vector<std::size_t> Used(const std::vector<SweepFit>& fits,
                              const std::vector<std::size_t>& indices) {
  std::vector<std::size_t> out;
  for (const std::size_t i : indices) {
    if (fits[i].used) out.push_back(i);
  }
  return out;
}

}  // namespace

std::vector<Eigen::Vector3d> AssembleSweep(const BallSweep& sweep,
                                           const Eigen::Isometry3d& T_wrist_laser) {
  std::size_t n = 0;
  for (const SweepProfile& p : sweep.profiles) n += p.points_yz_mm.size();
  std::vector<Eigen::Vector3d> points;
  points.reserve(n);
  for (const SweepProfile& p : sweep.profiles) {
    const Eigen::Isometry3d T_base_laser = p.T_base_wrist * T_wrist_laser;
    const Eigen::Matrix3d R = T_base_laser.rotation();
    const Eigen::Vector3d o = T_base_laser.translation();
    for (const Eigen::Vector2d& yz : p.points_yz_mm) {
      points.push_back(o + R.col(1) * yz.x() + R.col(2) * yz.y());
    }
  }
  return points;
}

SphereFitResult MeasureBallCentre(const BallSweep& sweep, const Eigen::Isometry3d& T_wrist_laser,
                                  const BallMatchingSettings& settings) {
  SphereFitSettings sphere = settings.sphere;
  sphere.known_radius_mm = 0.5 * settings.ball_diameter_mm;
  return FitSphere(AssembleSweep(sweep, T_wrist_laser), sphere);
}

namespace {

// Stage 1 (see the header): fills `result` (sweeps, orientation figures) and returns the
// mounting with the solved orientation and the initial translation, or nullopt with the
// failure in `result`. `all` receives every sweep's index.
std::optional<Eigen::Isometry3d> SolveOrientationStage(
    const std::vector<BallSweep>& sweeps, const Eigen::Isometry3d& initial_T_wrist_laser,
    const BallMatchingSettings& settings, BallMatchingResult& result, std::vector<std::size_t>& all,
    Eigen::Matrix3d& rotation_covariance) {
  result.sweeps.resize(sweeps.size());
  std::vector<std::size_t> orientation;
  for (std::size_t i = 0; i < sweeps.size(); ++i) {
    SweepFit& fit = result.sweeps[i];
    for (const SweepProfile& p : sweeps[i].profiles) {
      fit.points += static_cast<std::int64_t>(p.points_yz_mm.size());
    }
    fit.used = fit.points >= settings.min_points_per_sweep;
    if (!fit.used) {
      fit.rejected_reason = "only " + std::to_string(fit.points) + " valid points, fewer than " +
                            std::to_string(settings.min_points_per_sweep);
    }
    all.push_back(i);
    if (sweeps[i].orientation_stage) orientation.push_back(i);
  }
  // The orientation stage needs one flange orientation for all its sweeps.
  std::optional<Eigen::Matrix3d> R_reference;
  for (const std::size_t i : orientation) {
    SweepFit& fit = result.sweeps[i];
    if (!fit.used) continue;
    const Eigen::Matrix3d R = sweeps[i].profiles.front().T_base_wrist.rotation();
    if (!R_reference) R_reference = R;
    double worst = 0.0;
    for (const SweepProfile& p : sweeps[i].profiles) {
      worst = std::max(worst, AngleBetween(*R_reference, p.T_base_wrist.rotation()));
    }
    if (worst > settings.same_orientation_tolerance_rad) {
      fit.used = false;
      fit.rejected_reason = "its flange orientation differs from the reference orientation's";
    }
  }

  // 1. The orientation, iterated.
  Eigen::Isometry3d X = initial_T_wrist_laser;
  // A wrong plane shears the ball by about the orientation error times the ball's size: the
  // first fits accept points that far off the sphere, later ones the shear the last correction
  // left, down to the settings' band.
  BallMatchingSettings iteration_settings = settings;
  double band_mm = std::max(settings.sphere.inlier_band_mm, 1.5);
  for (int iteration = 1; iteration <= settings.max_orientation_iterations; ++iteration) {
    iteration_settings.sphere.inlier_band_mm = band_mm;
    const bool final_band = band_mm <= settings.sphere.inlier_band_mm;
    // A sweep rejected only for its shape at a wrong orientation is tried again.
    for (const std::size_t i : orientation) {
      SweepFit& fit = result.sweeps[i];
      if (!fit.used && fit.rejected_reason.rfind("sphere", 0) == 0) {
        fit.used = true;
        fit.rejected_reason.clear();
      }
    }
    FitSweeps(sweeps, orientation, X, iteration_settings, true, final_band, result.sweeps);
    const std::vector<std::size_t> used = Used(result.sweeps, orientation);
    const Eigen::Index k = static_cast<Eigen::Index>(used.size());
    if (k < settings.min_orientation_sweeps) {
      Fail(result, "TOO_FEW_VALID_SWEEPS",
           "only " + std::to_string(k) + " valid sweeps at the reference orientation, fewer than " +
               std::to_string(settings.min_orientation_sweeps),
           static_cast<double>(k), settings.min_orientation_sweeps);
      return std::nullopt;
    }
    const Eigen::Matrix3d Rt = R_reference->transpose();
    Eigen::Vector3d q_mean = Eigen::Vector3d::Zero();
    Eigen::Vector3d w_mean = Eigen::Vector3d::Zero();
    for (const std::size_t i : used) {
      q_mean += Rt * result.sweeps[i].sphere.centre_mm;
      w_mean += Rt * result.sweeps[i].T_base_wrist_at_centre.translation();
    }
    q_mean /= static_cast<double>(k);
    w_mean /= static_cast<double>(k);
    Eigen::MatrixXd B(3 * k, 3);
    Eigen::VectorXd rhs(3 * k);
    for (Eigen::Index j = 0; j < k; ++j) {
      const SweepFit& fit = result.sweeps[used[static_cast<std::size_t>(j)]];
      B.block<3, 3>(3 * j, 0) = Skew(Rt * fit.T_base_wrist_at_centre.translation() - w_mean);
      rhs.segment<3>(3 * j) = Rt * fit.sphere.centre_mm - q_mean;
    }
    const Eigen::JacobiSVD<Eigen::MatrixXd> svd(B, Eigen::ComputeThinU | Eigen::ComputeThinV);
    result.orientation_condition_number = ConditionNumber(svd);
    if (!(result.orientation_condition_number <= settings.max_condition_number)) {
      Fail(result, "ILL_CONDITIONED",
           "the reference-orientation sweeps do not span the field of view: the "
           "orientation system's condition number is above its limit",
           result.orientation_condition_number, settings.max_condition_number);
      return std::nullopt;
    }
    const Eigen::Vector3d e = svd.solve(rhs);
    // The sweeps' residual spread gives the correction's uncertainty (3 of the 3k equations
    // go to the mean, 3 to the correction).
    const double dof = static_cast<double>(std::max<Eigen::Index>(1, 3 * k - 6));
    const double sigma2 = (B * e - rhs).squaredNorm() / dof;
    rotation_covariance = sigma2 * (B.transpose() * B).inverse();
    // The error rotation M = exp([e]x) maps the true orientation to the estimate.
    const double angle = e.norm();
    if (angle > 0.0) {
      X.linear() = Eigen::AngleAxisd(-angle, e / angle).toRotationMatrix() * X.linear();
    }
    result.orientation_iterations = iteration;
    result.orientation_last_step_rad = e.norm();
    band_mm = std::clamp(4.0 * settings.ball_diameter_mm * e.norm(), settings.sphere.inlier_band_mm,
                         band_mm);
    if (final_band && e.norm() < settings.orientation_tolerance_rad) {
      result.orientation_converged = true;
      break;
    }
  }
  if (!result.orientation_converged) {
    Fail(result, "ORIENTATION_NOT_CONVERGED",
         "the plane's orientation did not converge: its last correction [rad] is above "
         "the tolerance",
         result.orientation_last_step_rad, settings.orientation_tolerance_rad);
    return std::nullopt;
  }
  return X;
}

}  // namespace

BallMatchingResult SolvePlaneOrientation(const std::vector<BallSweep>& sweeps,
                                         const Eigen::Isometry3d& initial_T_wrist_laser,
                                         const BallMatchingSettings& settings) {
  Validate(settings);
  BallMatchingResult result;
  std::vector<std::size_t> all;
  Eigen::Matrix3d rotation_covariance = Eigen::Matrix3d::Zero();
  const auto X = SolveOrientationStage(sweeps, initial_T_wrist_laser, settings, result, all,
                                       rotation_covariance);
  if (!X) return result;
  result.T_wrist_laser = *X;
  result.covariance.block<3, 3>(3, 3) = rotation_covariance;
  result.ok = true;
  return result;
}

BallMatchingResult SolveBallMatching(const std::vector<BallSweep>& sweeps,
                                     const Eigen::Isometry3d& initial_T_wrist_laser,
                                     const BallMatchingSettings& settings) {
  Validate(settings);
  BallMatchingResult result;
  std::vector<std::size_t> all;
  Eigen::Matrix3d rotation_covariance = Eigen::Matrix3d::Zero();
  const auto solved = SolveOrientationStage(sweeps, initial_T_wrist_laser, settings, result, all,
                                            rotation_covariance);
  if (!solved) return result;
  Eigen::Isometry3d X = *solved;

  // 2. The translation: centres with t = 0 are c - R_base_wrist * t.
  X.translation().setZero();
  FitSweeps(sweeps, all, X, settings, false, true, result.sweeps);
  const std::vector<std::size_t> used = Used(result.sweeps, all);
  std::vector<Eigen::Matrix3d> distinct;
  for (const std::size_t i : used) {
    const Eigen::Matrix3d R = result.sweeps[i].T_base_wrist_at_centre.rotation();
    const bool seen = std::any_of(distinct.begin(), distinct.end(), [&](const auto& D) {
      return AngleBetween(D, R) <= settings.distinct_orientation_rad;
    });
    if (!seen) distinct.push_back(R);
  }
  result.distinct_orientations = static_cast<int>(distinct.size());
  if (result.distinct_orientations < settings.min_translation_orientations) {
    return Fail(result, "TOO_FEW_ORIENTATIONS",
                "only " + std::to_string(result.distinct_orientations) +
                    " distinct flange orientations among the valid sweeps, fewer than " +
                    std::to_string(settings.min_translation_orientations),
                result.distinct_orientations, settings.min_translation_orientations);
  }
  const Eigen::Index n = static_cast<Eigen::Index>(used.size());
  Eigen::MatrixXd A(3 * n, 6);
  Eigen::VectorXd b(3 * n);
  for (Eigen::Index j = 0; j < n; ++j) {
    const SweepFit& fit = result.sweeps[used[static_cast<std::size_t>(j)]];
    A.block<3, 3>(3 * j, 0) = Eigen::Matrix3d::Identity();
    A.block<3, 3>(3 * j, 3) = -fit.T_base_wrist_at_centre.rotation();
    b.segment<3>(3 * j) = fit.sphere.centre_mm;
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeThinU | Eigen::ComputeThinV);
  result.translation_condition_number = ConditionNumber(svd);
  if (!(result.translation_condition_number <= settings.max_condition_number)) {
    return Fail(result, "ILL_CONDITIONED",
                "the sweeps' flange orientations do not determine the translation: the "
                "translation system's condition number is above its limit",
                result.translation_condition_number, settings.max_condition_number);
  }
  const Eigen::VectorXd x = svd.solve(b);
  result.ball_centre_base_mm = x.head<3>();
  X.translation() = x.tail<3>();
  result.T_wrist_laser = X;

  const Eigen::VectorXd r = A * x - b;
  double sphere_sq = 0.0;
  for (Eigen::Index j = 0; j < n; ++j) {
    SweepFit& fit = result.sweeps[used[static_cast<std::size_t>(j)]];
    fit.centre_residual_mm = r.segment<3>(3 * j).norm();
    result.max_centre_residual_mm = std::max(result.max_centre_residual_mm, fit.centre_residual_mm);
    sphere_sq += fit.sphere.rms_residual_mm * fit.sphere.rms_residual_mm;
    result.inliers += fit.sphere.inliers;
  }
  result.rms_centre_residual_mm = std::sqrt(r.squaredNorm() / static_cast<double>(n));
  result.rms_sphere_residual_mm = std::sqrt(sphere_sq / static_cast<double>(n));
  const double sigma2 = r.squaredNorm() / static_cast<double>(std::max<Eigen::Index>(1, 3 * n - 6));
  const Eigen::Matrix<double, 6, 6> translation_covariance = sigma2 * (A.transpose() * A).inverse();
  // The orientation is not exact either: a remaining rotation error d turns the ball centre's
  // lever v (the centre in the flange frame, from the laser's origin) and so moves every centre
  // like a translation change v x d, which the translation absorbs without a residual.
  Eigen::Vector3d lever = Eigen::Vector3d::Zero();
  for (Eigen::Index j = 0; j < n; ++j) {
    const SweepFit& fit = result.sweeps[used[static_cast<std::size_t>(j)]];
    lever += fit.T_base_wrist_at_centre.rotation().transpose() *
             (fit.sphere.centre_mm - fit.T_base_wrist_at_centre.translation());
  }
  const Eigen::Matrix3d S = Skew(lever / static_cast<double>(n));
  result.covariance.setZero();
  result.covariance.block<3, 3>(0, 0) =
      translation_covariance.block<3, 3>(3, 3) + S * rotation_covariance * S.transpose();
  result.covariance.block<3, 3>(0, 3) = S * rotation_covariance;
  result.covariance.block<3, 3>(3, 0) = (S * rotation_covariance).transpose();
  result.covariance.block<3, 3>(3, 3) = rotation_covariance;
  if (result.max_centre_residual_mm > settings.max_centre_residual_mm) {
    return Fail(result, "RESIDUAL_TOO_LARGE",
                "a sweep's ball centre is off the solved mounting by more than the limit [mm]",
                result.max_centre_residual_mm, settings.max_centre_residual_mm);
  }
  result.ok = true;
  return result;
}

}  // namespace cellsrv::calibration
