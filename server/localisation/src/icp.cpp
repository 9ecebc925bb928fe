// Point-to-plane ICP; see icp.h.

#include "cellsrv/localisation/icp.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <unordered_map>

#include <fmt/format.h>
#include <Eigen/Eigenvalues>

namespace cellsrv::localisation {

namespace {

constexpr std::int64_t kBias = 1 << 20;

// Up to `count` distinct indices below `n`, evenly spread (a seeded random start, then a stride).
std::vector<std::uint32_t> UniformSample(std::size_t n, int count, std::uint64_t seed) {
  std::vector<std::uint32_t> out;
  if (n == 0 || count <= 0) return out;
  const double stride = std::max(1.0, static_cast<double>(n) / count);
  std::mt19937_64 rng(seed);
  double at = std::uniform_real_distribution<double>(0.0, stride)(rng);
  for (; at < static_cast<double>(n); at += stride) out.push_back(static_cast<std::uint32_t>(at));
  return out;
}

}  // namespace

VoxelIndex::VoxelIndex(const std::vector<Eigen::Vector3d>& points, double voxel_mm)
    : voxel_mm_(voxel_mm), inverse_voxel_(1.0 / voxel_mm) {
  std::vector<std::pair<std::int64_t, std::uint32_t>> keyed;
  keyed.reserve(points.size());
  for (std::uint32_t i = 0; i < points.size(); ++i) keyed.emplace_back(Key(Cell(points[i])), i);
  std::sort(keyed.begin(), keyed.end());
  // Points sorted by cell, copied for locality; cells in an open-addressing table (a power of
  // two at least twice the cells, linear probing).
  std::size_t cells = 0;
  for (std::size_t i = 0; i < keyed.size(); ++i) {
    cells += (i == 0 || keyed[i].first != keyed[i - 1].first) ? 1 : 0;
  }
  std::size_t size = 16;
  while (size < 2 * cells) size *= 2;
  mask_ = size - 1;
  slots_.assign(size, Slot{});
  sorted_.reserve(keyed.size());
  order_.reserve(keyed.size());
  for (std::size_t i = 0; i < keyed.size();) {
    std::size_t j = i;
    while (j < keyed.size() && keyed[j].first == keyed[i].first) {
      sorted_.push_back(points[keyed[j].second]);
      order_.push_back(keyed[j].second);
      ++j;
    }
    std::size_t h = Hash(keyed[i].first) & mask_;
    while (slots_[h].end != 0) h = (h + 1) & mask_;
    slots_[h] = {keyed[i].first, static_cast<std::uint32_t>(i), static_cast<std::uint32_t>(j)};
    i = j;
  }
}

std::size_t VoxelIndex::Hash(std::int64_t key) {
  return static_cast<std::size_t>((static_cast<std::uint64_t>(key) * 0x9E3779B97F4A7C15ull) >> 17);
}

Eigen::Vector3i VoxelIndex::Cell(const Eigen::Vector3d& p) const {
  return (p * inverse_voxel_).array().floor().cast<int>();
}

std::int64_t VoxelIndex::Key(const Eigen::Vector3i& c) {
  return ((c.x() + kBias) << 42) | ((c.y() + kBias) << 21) | (c.z() + kBias);
}

const VoxelIndex::Slot* VoxelIndex::Find(std::int64_t key) const {
  for (std::size_t h = Hash(key) & mask_;; h = (h + 1) & mask_) {
    const Slot& s = slots_[h];
    if (s.end == 0) return nullptr;
    if (s.key == key) return &s;
  }
}

int VoxelIndex::Nearest(const Eigen::Vector3d& q, double max_distance_mm, double* distance2) const {
  const Eigen::Vector3d scaled = q * inverse_voxel_;
  const Eigen::Vector3d floor = scaled.array().floor();
  const Eigen::Vector3i centre = floor.cast<int>();
  // How far q is from the walls of its own cell: every point outside the cube of shells 0..k
  // is at least k voxels plus that far.
  const Eigen::Vector3d frac = scaled - floor;
  const double wall = voxel_mm_ * std::min({frac.x(), 1.0 - frac.x(), frac.y(), 1.0 - frac.y(),
                                            frac.z(), 1.0 - frac.z()});
  const int max_shell = static_cast<int>(std::ceil(max_distance_mm * inverse_voxel_));
  int best = -1;
  double best_d2 = max_distance_mm * max_distance_mm;
  for (int k = 0; k <= max_shell; ++k) {
    for (int dx = -k; dx <= k; ++dx) {
      for (int dy = -k; dy <= k; ++dy) {
        const bool inside = std::abs(dx) != k && std::abs(dy) != k;
        for (int dz = -k; dz <= k; dz += (inside && k > 0) ? 2 * k : 1) {
          const Slot* slot = Find(Key(centre + Eigen::Vector3i(dx, dy, dz)));
          if (slot == nullptr) continue;
          for (std::uint32_t i = slot->begin; i < slot->end; ++i) {
            const double d2 = (sorted_[i] - q).squaredNorm();
            if (d2 < best_d2) {
              best_d2 = d2;
              best = static_cast<int>(i);
            }
          }
        }
      }
    }
    const double clear = k * voxel_mm_ + wall;
    if (best >= 0 && best_d2 <= clear * clear) break;
  }
  *distance2 = best_d2;
  return best < 0 ? -1 : static_cast<int>(order_[static_cast<std::size_t>(best)]);
}

ClosestPointGrid::ClosestPointGrid(const std::vector<Eigen::Vector3d>& points, double cell_mm,
                                   double band_mm)
    : cell_mm_(cell_mm), inverse_cell_(1.0 / cell_mm), band_mm_(band_mm) {
  // Every point claims the cells within the band about it whose centre is nearer to it than to
  // the point that claimed them before; then the cells go into the flat table.
  const int reach = static_cast<int>(std::ceil(band_mm * inverse_cell_));
  const double band2 = band_mm * band_mm;
  std::unordered_map<std::int64_t, std::pair<std::int32_t, double>> claimed;
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d& p = points[i];
    const Eigen::Vector3i c = (p * inverse_cell_).array().floor().cast<int>();
    for (int dx = -reach; dx <= reach; ++dx) {
      for (int dy = -reach; dy <= reach; ++dy) {
        for (int dz = -reach; dz <= reach; ++dz) {
          const Eigen::Vector3d centre =
              (Eigen::Vector3d(c.x() + dx, c.y() + dy, c.z() + dz).array() + 0.5) * cell_mm_;
          const double d2 = (centre - p).squaredNorm();
          if (d2 > band2) continue;
          const auto [it, added] = claimed.try_emplace(Key(c.x() + dx, c.y() + dy, c.z() + dz),
                                                       static_cast<std::int32_t>(i), d2);
          if (!added && d2 < it->second.second) it->second = {static_cast<std::int32_t>(i), d2};
        }
      }
    }
  }
  cells_ = claimed.size();
  std::size_t size = 16;
  while (size < 2 * cells_) size *= 2;
  mask_ = size - 1;
  slots_.assign(size, Slot{});
  for (const auto& [key, value] : claimed) {
    std::size_t h = Hash(key) & mask_;
    while (slots_[h].point >= 0) h = (h + 1) & mask_;
    slots_[h] = {key, value.first};
  }
}

std::int64_t ClosestPointGrid::Key(int x, int y, int z) {
  return ((x + kBias) << 42) | ((y + kBias) << 21) | (z + kBias);
}

std::size_t ClosestPointGrid::Hash(std::int64_t key) {
  return static_cast<std::size_t>((static_cast<std::uint64_t>(key) * 0x9E3779B97F4A7C15ull) >> 17);
}

int ClosestPointGrid::Nearest(const Eigen::Vector3d& q) const {
  const Eigen::Vector3i c = (q * inverse_cell_).array().floor().cast<int>();
  const std::int64_t key = Key(c.x(), c.y(), c.z());
  for (std::size_t h = Hash(key) & mask_;; h = (h + 1) & mask_) {
    const Slot& s = slots_[h];
    if (s.point < 0) return -1;
    if (s.key == key) return s.point;
  }
}

std::vector<std::uint32_t> NormalSpaceSample(const std::vector<Eigen::Vector3d>& normals, int count,
                                             int bins, std::uint64_t seed) {
  std::vector<std::vector<std::uint32_t>> buckets(static_cast<std::size_t>(bins * bins));
  for (std::uint32_t i = 0; i < normals.size(); ++i) {
    const Eigen::Vector3d& n = normals[i];
    const double azimuth = std::atan2(n.y(), n.x());                   // [-pi, pi]
    const double elevation = std::asin(std::clamp(n.z(), -1.0, 1.0));  // [-pi/2, pi/2]
    const int a = std::min(bins - 1, static_cast<int>((azimuth + M_PI) / (2 * M_PI) * bins));
    const int e = std::min(bins - 1, static_cast<int>((elevation + M_PI / 2) / M_PI * bins));
    buckets[static_cast<std::size_t>(a) * static_cast<std::size_t>(bins) +
            static_cast<std::size_t>(e)]
        .push_back(i);
  }
  std::mt19937_64 rng(seed);
  for (auto& b : buckets) std::shuffle(b.begin(), b.end(), rng);
  std::vector<std::uint32_t> out;
  out.reserve(static_cast<std::size_t>(count));
  // Round robin over the non-empty buckets: each direction of the normals gets its share.
  for (std::size_t round = 0; static_cast<int>(out.size()) < count; ++round) {
    bool any = false;
    for (const auto& b : buckets) {
      if (round < b.size()) {
        out.push_back(b[round]);
        any = true;
        if (static_cast<int>(out.size()) >= count) break;
      }
    }
    if (!any) break;
  }
  return out;
}

IndexedReference::IndexedReference(OrientedCloud cloud, double voxel_mm, double cell_mm,
                                   double band_mm)
    : cloud_(std::move(cloud)),
      index_(cloud_.points, voxel_mm),
      grid_(cloud_.points, cell_mm, band_mm) {}

IcpResult RegisterPointToPlane(const OrientedCloud& moving, const IndexedReference& indexed,
                               const Eigen::Isometry3d& T_initial, const IcpSettings& settings) {
  const OrientedCloud& reference = indexed.cloud();
  IcpResult result;
  result.T_reference_moving = T_initial;
  if (moving.points.size() != moving.normals.size() ||
      reference.points.size() != reference.normals.size() ||
      (!reference.boundary.empty() && reference.boundary.size() != reference.points.size()) ||
      moving.points.empty() || reference.points.empty()) {
    result.failure_message =
        "clouds must be non-empty with a normal per point (and a boundary flag per point, if any)";
    return result;
  }
  // Two stages: a small normal-space sample converges from the coarse pose, then a large one
  // refines where the pairs no longer change much (the precision grows with the pairs used).
  const std::vector<std::uint32_t> first =
      NormalSpaceSample(moving.normals, settings.samples, settings.normal_bins, settings.seed);
  // The rotation's lever: the sample's radius about its centroid.
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (std::uint32_t i : first) centroid += moving.points[i];
  centroid /= static_cast<double>(first.size());
  double radius2 = 0.0;
  for (std::uint32_t i : first) radius2 += (moving.points[i] - centroid).squaredNorm();
  const double radius = std::max(1.0, std::sqrt(radius2 / static_cast<double>(first.size())));

  // The scale of the pairs' distances anneals: wide at the start (the coarse pose's error), a few
  // sigmas once converging. The search reaches at least min_pair_reach_mm, beyond the scans'
  // spacing: a pair's Euclidean distance also holds how far apart the two scans sampled the
  // surface, which the point-to-plane distance does not.
  double anneal = settings.max_pair_distance_mm;
  struct Pair {
    Eigen::Vector3d p;  // moving point, in the reference frame
    Eigen::Vector3d q;  // reference point
    Eigen::Vector3d n;  // reference normal
    double r = 0.0;     // signed point-to-plane distance
  };
  std::vector<Pair> pairs;
  std::vector<double> abs_r;
  std::vector<double> sorted;
  Eigen::Matrix<double, 6, 6> A;
  std::vector<std::uint32_t> sample = first;
  // Stage 2 polishes with the exact index what the table (nearest to a cell's centre) left.
  for (int stage = 0; stage < 3; ++stage) {
    if (stage == 1) {
      if (settings.refine_samples <= settings.samples) break;
      // Uniform now: every region in proportion to its points, which is what the precision
      // of the rotation needs (normal-space sampling would crowd the curved areas).
      sample = UniformSample(moving.points.size(), settings.refine_samples, settings.seed + 1);
    }
    pairs.reserve(sample.size());
    const int max_iterations = stage == 0   ? settings.max_iterations
                               : stage == 1 ? settings.refine_iterations
                                            : settings.polish_iterations;
    bool stage_converged = false;
    Eigen::Matrix<double, 6, 1> previous_step = Eigen::Matrix<double, 6, 1>::Zero();
    // With nearest-point pairs the steps do not shrink below about one standard error: pairs
    // switch and the estimate wanders by that much. The first stage only has to come near.
    const double step_sigmas = stage == 0 ? settings.first_step_sigmas : settings.step_sigmas;
    for (int it = 0; it < max_iterations; ++it) {
      ++result.iterations;
      // The linearisation is about the sample's centroid as it lies now.
      const Eigen::Vector3d c_moved = result.T_reference_moving * centroid;
      pairs.clear();
      for (std::uint32_t i : sample) {
        const Eigen::Vector3d p = result.T_reference_moving * moving.points[i];
        // Close in, one lookup in the table; further out, the exact search.
        double d2 = 0.0;
        int j = -1;
        const double reach = std::max(anneal, settings.min_pair_reach_mm);
        if (stage < 2 && reach <= indexed.grid().band_mm()) {
          j = indexed.grid().Nearest(p);
          if (j < 0) continue;
          d2 = (reference.points[static_cast<std::size_t>(j)] - p).squaredNorm();
          if (d2 > reach * reach) continue;
        } else {
          j = indexed.index().Nearest(p, reach, &d2);
          if (j < 0) continue;
        }
        if (!reference.boundary.empty() && reference.boundary[static_cast<std::size_t>(j)] != 0) {
          continue;
        }
        const Eigen::Vector3d n_moved = result.T_reference_moving.linear() * moving.normals[i];
        const Eigen::Vector3d& n = reference.normals[static_cast<std::size_t>(j)];
        if (n.dot(n_moved) < 0.7) continue;  // compatible normals only (within ~45 degrees)
        pairs.push_back({p, reference.points[static_cast<std::size_t>(j)], n,
                         (p - reference.points[static_cast<std::size_t>(j)]).dot(n)});
      }
      if (pairs.size() < 12) {
        result.failure_message = "too few pairs (" + std::to_string(pairs.size()) + ")";
        return result;
      }
      // Reject the worst fraction by distance, weigh the rest with Tukey's biweight.
      abs_r.clear();
      for (const Pair& pr : pairs) abs_r.push_back(std::abs(pr.r));
      sorted = abs_r;
      const std::size_t keep = static_cast<std::size_t>(
          std::ceil((1.0 - settings.reject_worst_fraction) * static_cast<double>(sorted.size())));
      std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(keep - 1),
                       sorted.end());
      const double cut = sorted[keep - 1];
      std::nth_element(sorted.begin(),
                       sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2),
                       sorted.end());
      const double sigma = std::max(settings.min_sigma_mm, 1.4826 * sorted[sorted.size() / 2]);
      // Tukey's c anneals: not to the pairs' sigma at once, or the areas the coarse pose has
      // furthest off (the far ends of the lever) would all be outliers at the start.
      const double c = std::max(settings.tukey_sigmas * sigma, anneal);
      A.setZero();
      Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();
      double sum_w = 0.0, sum_wr2 = 0.0;
      int inliers = 0;
      for (std::size_t k = 0; k < pairs.size(); ++k) {
        // The worst pairs go once converging (stage 1): before, they are the areas the coarse
        // pose has furthest off, which are the ones that correct it.
        if (stage == 1 && abs_r[k] > cut) continue;
        const double u = pairs[k].r / c;
        if (std::abs(u) >= 1.0) continue;
        const double w = (1.0 - u * u) * (1.0 - u * u);
        Eigen::Matrix<double, 6, 1> J;
        J.head<3>() = (pairs[k].p - c_moved).cross(pairs[k].n) / radius;  // rotation, scaled
        J.tail<3>() = pairs[k].n;
        A += w * J * J.transpose();
        b -= w * J * pairs[k].r;
        sum_w += w;
        sum_wr2 += w * pairs[k].r * pairs[k].r;
        ++inliers;
      }
      if (inliers < 12) {
        result.failure_message = "too few inliers (" + std::to_string(inliers) + ")";
        return result;
      }
      // Solved in the normal matrix's eigenbasis: directions the geometry does not constrain
      // (weaker than degeneracy_ratio of the strongest) are left where the start put them
      // rather than moved by noise.
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> eigen(A);
      const auto& lambda = eigen.eigenvalues();
      Eigen::Matrix<double, 6, 1> y = eigen.eigenvectors().transpose() * b;
      for (int k = 0; k < 6; ++k) {
        y(k) = lambda(k) > settings.degeneracy_ratio * lambda(5) ? y(k) / lambda(k) : 0.0;
      }
      const Eigen::Matrix<double, 6, 1> x = eigen.eigenvectors() * y;
      result.conditioning = lambda;
      // Where nearest-point pairs make the pose creep (steps in one direction, each a fraction
      // of the last), the rest of the way is the geometric series of the steps: taken at once
      // (Besl and McKay's extrapolation), capped.
      Eigen::Matrix<double, 6, 1> jump = x;
      const double x_norm = x.norm();
      const double previous_norm = previous_step.norm();
      if (it > 0 && x_norm > 0.0 && previous_norm > 0.0 &&
          x.dot(previous_step) > settings.extrapolate_cosine * x_norm * previous_norm) {
        const double ratio = x_norm / previous_norm;
        if (ratio < 1.0) jump *= 1.0 + std::min(settings.max_extrapolation, ratio / (1.0 - ratio));
      }
      previous_step = x;
      const Eigen::Vector3d omega = jump.head<3>() / radius;
      const Eigen::Vector3d t = jump.tail<3>();
      // The increment rotates about the centroid (moved): T <- (Tc * R * Tc^-1 + t) * T.
      Eigen::Isometry3d step = Eigen::Isometry3d::Identity();
      const double angle = omega.norm();
      if (angle > 0.0) step.linear() = Eigen::AngleAxisd(angle, omega / angle).toRotationMatrix();
      step.translation() = c_moved - step.linear() * c_moved + t;
      result.T_reference_moving = step * result.T_reference_moving;
      result.rms_mm = std::sqrt(sum_wr2 / sum_w);
      result.inlier_fraction = static_cast<double>(inliers) / static_cast<double>(sample.size());
      // Converged when the step is tiny, or small against its own uncertainty: it moves the
      // pairs' distances, together, by less than `step_sigmas` of their noise (x' A x is the
      // sum of the weighted squared changes; sigma^2 of the noise makes that one standard error).
      // But only once the scale has come down to the noise: far off, the pairs' sigma is large
      // and a step small against it is no sign of being there.
      const double moved2 = x.dot(A * x);
      const double floor = std::max(settings.tukey_sigmas * sigma, settings.min_pair_reach_mm);
      const bool at_floor = anneal <= floor * (1.0 + 1e-9);
      if (at_floor &&
          ((t.norm() < settings.translation_eps_mm && angle < settings.rotation_eps_rad) ||
           moved2 < step_sigmas * step_sigmas * sigma * sigma)) {
        stage_converged = true;
        break;
      }
      // The scale comes down once the pose has settled at it: the pairs moved by less than a
      // tenth of it. Shrinking it regardless would drop the areas the start has furthest off
      // (the far ends of the lever) before they pulled the pose in: a local minimum.
      const double moved_rms = sum_w > 0.0 ? std::sqrt(moved2 / sum_w) : 0.0;
      if (moved_rms < settings.anneal_settle_fraction * anneal) {
        anneal = std::max(floor, settings.anneal_shrink * anneal);
      }
    }
    // The polish need not settle as tightly: it starts where the refinement converged.
    if (stage < 2) result.converged = stage_converged;
    if (!result.converged) {
      result.failure_message = fmt::format(
          "did not converge in the {} iterations allowed to its {} stage (residual {:.4f} mm, "
          "{:.3f} of the samples paired)",
          max_iterations, stage == 0 ? "first" : "refining", result.rms_mm, result.inlier_fraction);
      break;
    }
  }
  result.degenerate = result.conditioning(0) < settings.degeneracy_ratio * result.conditioning(5);
  return result;
}

}  // namespace cellsrv::localisation
