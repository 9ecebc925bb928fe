#pragma once

// The robust sphere fit: centre and radius of a ball from a scan that also holds the table it
// stands on and clutter. Ball matching fits the calibration's tooling ball with it.
//
// Frames and units: millimetres; the result is in the frame of the input points (any frame, the
// fit is invariant to rigid motion). Non-finite points are outliers.
//
// The method, in order:
//   1. Segmentation: a seeded RANSAC on minimal spheres through 4 points, scored (truncated
//      quadratic cost) on a random subsample, with the radius range and an inlier band, stopping
//      at the standard adaptive iteration count. The table and clutter are removed here, before
//      any least squares sees them. The subsample must hold a few dozen ball points, so the ball
//      should be at least about 5% of the points.
//   2. A linear algebraic fit (|p|^2 = 2 c.p + r^2 - |c|^2, centred on and scaled by the
//      current sphere) on the points in the band of the best hypothesis: twice on the
//      subsample, then on all points.
//   3. Iteratively reweighted Gauss-Newton on the geometric residual |p - c| - r with Tukey's
//      biweight, scale from the MAD of the residuals, so outliers get weight zero and move
//      neither centre nor radius; stops when the step is below the tolerance. With a known
//      radius only the centre is estimated, so the radius must be right to well within the
//      noise (a tooling ball's is); otherwise fit it free.
//
// Cost: about 0.3 ms for 10,000 points with 20% outliers (tests/server/calibration/
// bench_sphere_fit.cpp), with one allocation per buffer and none per iteration.
//
// Failure: bad data (too few points, coplanar points, no sphere in the radius range, no
// convergence) never throws; the result's `status` and `failure_message` say why and its numbers
// are not to be used. Invalid settings throw std::invalid_argument naming the setting and its
// value.
//
// Threading: a pure function; concurrent calls are independent. The same points and settings
// give the same result (the only randomness is the settings' seed).

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

namespace cellsrv::calibration {

struct SphereFitSettings {
  /// The ball's radius if it is known (the tooling ball: 12.7 mm); nullopt fits it. A known
  /// radius must lie in [min_radius_mm, max_radius_mm].
  std::optional<double> known_radius_mm;
  /// Only spheres with a radius in this range are hypotheses and results. A plane patch looks
  /// like a sphere of large radius, so keep the range near the expected ball.
  double min_radius_mm = 2.0;   ///< [mm]
  double max_radius_mm = 50.0;  ///< [mm]
  /// Half-width of the shell around a hypothesis whose points count as its consensus: a few
  /// times the noise plus the error of a sphere through 4 noisy points.
  double inlier_band_mm = 0.2;  ///< [mm]
  std::uint64_t seed = 1;       ///< Seeds the fit's own generator; the same seed, the same fit.
  /// RANSAC stops once it has this probability of having drawn an all-inlier sample.
  double ransac_confidence = 0.999;
  int ransac_max_iterations = 2000;
  /// Hypotheses are scored on this many randomly drawn points (all if there are fewer); only
  /// the best is then measured against all points.
  int ransac_subsample_size = 500;
  /// Tukey's biweight cut-off in units of the robust scale (4.685: 95% efficiency on Gaussian
  /// noise); residuals beyond it have weight zero.
  double tukey_c = 4.685;
  /// Floor of the robust scale, so that noise-free data keeps a finite cut-off.
  double min_noise_sigma_mm = 1e-4;  ///< [mm]
  int max_iterations = 30;           ///< Gauss-Newton iterations at most.
  /// Converged when the centre step and the radius step are both below this.
  double convergence_tolerance_mm = 1e-6;  ///< [mm]
  /// Fewer consensus points or final inliers than this is a failure (at least 4).
  int min_inliers = 20;
};

enum class SphereFitStatus {
  kOk,
  kTooFewPoints,      ///< Fewer finite points than min_inliers.
  kDegenerate,        ///< The points do not define a sphere (coplanar, collinear, a circle).
  kNoConsensus,       ///< No sphere in the radius range has min_inliers points in its band.
  kRadiusOutOfRange,  ///< The refined radius left [min_radius_mm, max_radius_mm].
  kNotConverged,      ///< max_iterations reached without convergence.
};

/// The enumerator's name without the k ("TooFewPoints"), for messages and logs.
std::string_view ToString(SphereFitStatus status);

struct SphereFitResult {
  SphereFitStatus status = SphereFitStatus::kTooFewPoints;
  /// Empty when ok(); otherwise why the fit failed, with the numbers that made it fail.
  std::string failure_message;
  Eigen::Vector3d centre_mm = Eigen::Vector3d::Zero();
  double radius_mm = 0.0;  ///< The known radius when one was given.
  /// Root mean square of the geometric residuals |p - c| - r of the inliers.
  double rms_residual_mm = 0.0;
  /// Robust scale (1.4826 MAD) of the residuals that set the biweight's cut-off.
  double noise_sigma_mm = 0.0;
  int inliers = 0;  ///< Points with a non-zero final weight.
  /// One per input point: 1 for an inlier (non-zero final weight), 0 otherwise; empty unless
  /// ok().
  std::vector<std::uint8_t> inlier_mask;
  int ransac_iterations = 0;
  int iterations = 0;  ///< Gauss-Newton iterations.
  bool converged = false;
  /// Covariance of the centre [mm^2]: the inverse of the final weighted normal equations scaled
  /// by the residual variance of the M-estimate (Huber's sum psi^2 sum w / (sum psi')^2, psi the
  /// weighted residual); with a free radius, marginalised over the radius. It is the statistical
  /// error of this scan only: a wrong radius or a distorted ball is not in it.
  Eigen::Matrix3d centre_covariance_mm2 = Eigen::Matrix3d::Zero();
  double radius_variance_mm2 = 0.0;  ///< [mm^2], 0 for a known radius.

  bool ok() const { return status == SphereFitStatus::kOk; }
};

/// Fits a sphere to `points` (mm), see the file comment. Throws std::invalid_argument only for
/// invalid settings.
SphereFitResult FitSphere(const std::vector<Eigen::Vector3d>& points,
                          const SphereFitSettings& settings);

}  // namespace cellsrv::calibration
