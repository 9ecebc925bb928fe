#pragma once

// Point-to-plane ICP for laser scans of key areas (docs/localisation.md), in the spirit
// of Rusinkiewicz and Levoy's "Efficient variants of the ICP algorithm": normal-space sampling of
// the moving scan, then a uniform one; matching against search structures of the reference built
// once; the point-to-plane metric solved linearised; the worst pairs rejected and a robust
// (Tukey) weight. Pure functions.
//
// Frames and units: `reference` is in the part's reference frame, `moving` in the base frame of
// the new scan; millimetres and radians. The result is T_reference_moving.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Geometry>

namespace cellsrv::localisation {

/// Points with unit normals (same length), and optionally which points lie on the scan's boundary
/// (empty, or one flag per point).
struct OrientedCloud {
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector3d> normals;
  /// 1 where the point lies on the boundary of what was scanned (the first or last rows of a
  /// sweep, next to a dropout or the end of the line). A pair with such a reference point is
  /// rejected: where two scans overlap only in part, the points of one beyond the other's edge
  /// pair with that edge and drag the pose along (Turk and Levoy's boundary rejection).
  std::vector<std::uint8_t> boundary;
};

/// A uniform voxel hash over a cloud, for exact nearest neighbours. Built once per reference;
/// read-only afterwards (safe to share between threads).
class VoxelIndex {
 public:
  /// `voxel_mm`: the cell size, > 0 (about a few point spacings). Keeps its own copy of the points.
  VoxelIndex(const std::vector<Eigen::Vector3d>& points, double voxel_mm);
  /// The index of the nearest point within `max_distance_mm` of `q` (exact: shells of cells
  /// around the query until no nearer point can be), or -1; `distance2` its squared distance.
  int Nearest(const Eigen::Vector3d& q, double max_distance_mm, double* distance2) const;
  double voxel_mm() const { return voxel_mm_; }

 private:
  struct Slot {
    std::int64_t key = 0;
    std::uint32_t begin = 0;
    std::uint32_t end = 0;  ///< 0: empty (a cell holds at least one point).
  };
  static std::int64_t Key(const Eigen::Vector3i& cell);
  static std::size_t Hash(std::int64_t key);
  Eigen::Vector3i Cell(const Eigen::Vector3d& p) const;
  const Slot* Find(std::int64_t key) const;

  double voxel_mm_;
  double inverse_voxel_;
  std::vector<Slot> slots_;  ///< Open addressing, linear probing.
  std::size_t mask_ = 0;
  std::vector<Eigen::Vector3d> sorted_;  ///< The points, cell by cell.
  std::vector<std::uint32_t> order_;     ///< sorted_[i] is the constructor's points[order_[i]].
};

/// A closest-point table over a band about a cloud: for every cell of `cell_mm` within `band_mm`
/// of a point, the point nearest to the cell's centre. A query is one lookup; the point it gives
/// is within half a cell diagonal of the exact nearest (for the point-to-plane metric, a point of
/// the same tangent plane). Built once per reference (costly); read-only afterwards.
class ClosestPointGrid {
 public:
  ClosestPointGrid(const std::vector<Eigen::Vector3d>& points, double cell_mm, double band_mm);
  /// The point kept for the cell of `q`, or -1 when `q` is outside the band.
  int Nearest(const Eigen::Vector3d& q) const;
  double band_mm() const { return band_mm_; }
  std::size_t cells() const { return cells_; }

 private:
  struct Slot {
    std::int64_t key = 0;
    std::int32_t point = -1;  ///< -1: empty.
  };
  static std::int64_t Key(int x, int y, int z);
  static std::size_t Hash(std::int64_t key);

  double cell_mm_;
  double inverse_cell_;
  double band_mm_;
  std::vector<Slot> slots_;  ///< Open addressing, linear probing.
  std::size_t mask_ = 0;
  std::size_t cells_ = 0;
};

/// A reference scan with its search structures, built once: the exact voxel index (for the wide
/// search from a coarse pose) and the closest-point table over a band (for the many pairs once
/// close). Not copyable: it is large, and built once.
class IndexedReference {
 public:
  /// `voxel_mm` of the exact index (a few point spacings); `cell_mm` and `band_mm` of the table
  /// (about the point spacing, and the reach the refinement needs).
  explicit IndexedReference(OrientedCloud cloud, double voxel_mm = 0.6, double cell_mm = 0.15,
                            double band_mm = 0.6);
  IndexedReference(const IndexedReference&) = delete;
  IndexedReference& operator=(const IndexedReference&) = delete;

  const OrientedCloud& cloud() const { return cloud_; }
  const VoxelIndex& index() const { return index_; }
  const ClosestPointGrid& grid() const { return grid_; }

 private:
  OrientedCloud cloud_;
  VoxelIndex index_;
  ClosestPointGrid grid_;
};

struct IcpSettings {
  int samples = 2000;    ///< Points of the moving scan the first stage uses (normal-space).
  int normal_bins = 12;  ///< Per axis of the normal's azimuth/elevation grid.
  int max_iterations = 40;
  /// The refinement once the first stage converged: a larger uniform sample (the precision
  /// grows with the pairs, in proportion to the area scanned).
  int refine_samples = 30000;
  int refine_iterations = 15;
  /// Then with the exact index, the same sample: iterations at most.
  int polish_iterations = 2;
  /// The farthest a pair may be at the start [mm]: about the coarse pose's error.
  double max_pair_distance_mm = 4.0;
  /// The least the search reaches [mm]: more than the scans' spacing (rows and points).
  double min_pair_reach_mm = 0.5;
  /// Of the pairs, by distance, each iteration of the refinement (not before: far off, the worst
  /// pairs are the areas at the end of the lever, the ones that correct the rotation).
  double reject_worst_fraction = 0.1;
  /// Tukey's c as a multiple of the pairs' robust sigma (at least min_sigma_mm), and no less than
  /// the reach, which shrinks from max_pair_distance_mm down to that (anneal_shrink).
  double tukey_sigmas = 4.0;
  /// The scale shrinks by anneal_shrink once an iteration moved the pairs by less than
  /// anneal_settle_fraction of it (graduated: each scale settles before the next).
  double anneal_shrink = 0.6;
  double anneal_settle_fraction = 0.1;
  double min_sigma_mm = 0.005;
  /// Converged when an iteration moves by less than this [mm] and [rad].
  double translation_eps_mm = 1e-4;
  double rotation_eps_rad = 1e-6;
  /// Or when the step is below this many of its own standard errors (from the normal matrix and
  /// the pairs' sigma): with nearest-point pairs the steps wander at about one standard error
  /// once converged, as pairs switch. In the first stage, and after it.
  double first_step_sigmas = 2.0;
  /// Extrapolation of creeping steps: when a step points within this cosine of the last, the
  /// rest of their geometric series is added, at most max_extrapolation steps more.
  double extrapolate_cosine = 0.9;
  double max_extrapolation = 10.0;
  double step_sigmas = 1.0;
  /// A direction of the 6x6 normal matrix weaker than this fraction of the strongest (in units
  /// where rotations are scaled by the cloud's radius) is unconstrained.
  double degeneracy_ratio = 1e-3;
  std::uint64_t seed = 1;  ///< Of the sampling.
};

struct IcpResult {
  Eigen::Isometry3d T_reference_moving = Eigen::Isometry3d::Identity();
  bool converged = false;
  int iterations = 0;
  double rms_mm = 0.0;           ///< Point-to-plane residual of the inliers.
  double inlier_fraction = 0.0;  ///< Samples with a pair of non-zero weight.
  bool degenerate = false;       ///< A degree of freedom is not constrained by the geometry.
  /// The 6x6 normal matrix's eigenvalues, weakest first (rotation rows scaled by the radius).
  Eigen::Matrix<double, 6, 1> conditioning = Eigen::Matrix<double, 6, 1>::Zero();
  std::string failure_message;  ///< Why not converged.
};

/// Registers `moving` to `reference` (indexed by `index`, over reference.points) from
/// `T_initial` (T_reference_moving). Never throws; bad input is in failure_message.
IcpResult RegisterPointToPlane(const OrientedCloud& moving, const IndexedReference& reference,
                               const Eigen::Isometry3d& T_initial,
                               const IcpSettings& settings = {});

/// Normal-space sampling: up to `count` indices of `normals` spread evenly over the bins of the
/// normals' directions (Rusinkiewicz and Levoy), seeded.
std::vector<std::uint32_t> NormalSpaceSample(const std::vector<Eigen::Vector3d>& normals, int count,
                                             int bins, std::uint64_t seed);

}  // namespace cellsrv::localisation
