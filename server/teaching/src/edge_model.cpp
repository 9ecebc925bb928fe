#include "cellsrv/teaching/edge_model.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "cellsrv/drivers/units.h"

namespace cellsrv::teaching {

using Eigen::Vector2d;

namespace internal {

// A segment of the split-and-merge, over compacted point indices [a, b] (endpoints included).
struct Segment {
  int a = 0;
  int b = 0;
  int da = 0;  // the same as decimated indices
  int db = 0;
  Vector2d p0 = Vector2d::Zero();
  Vector2d p1 = Vector2d::Zero();
  Vector2d t = Vector2d::UnitX();  // unit chord direction, in profile order
  double length = 0.0;
};

// A run of segments that may be the chain's faces (Search).
struct Run {
  std::array<int, kMaxFaces> faces{};  // indices into EdgeScratch::merged
  Vector2d vertex = Vector2d::Zero();  // the segments' feature vertex
  double key = 0.0;                    // the longer the faces, the better
};

struct EdgeScratch {
  // The valid points, in profile order, and their profile indices (spikes are left to the
  // robust fits; the segmentation skips them).
  std::vector<double> y;
  std::vector<double> z;
  std::vector<int> index;
  std::vector<int> dec;       // compacted indices of the decimated points
  std::vector<double> dec_y;  // and their coordinates
  std::vector<double> dec_z;
  std::vector<std::pair<int, int>> stack;
  std::vector<Segment> segments;
  std::vector<Segment> merged;
  std::vector<int> significant;  // indices into merged
  // One face's fit points and work arrays.
  std::vector<double> sy;
  std::vector<double> sz;
  std::vector<double> w;
  std::vector<double> r;
  std::vector<double> abs_r;
  std::vector<EdgeCandidate> found;
  std::vector<Run> runs;
  std::vector<Vector2d> accepted;  // the runs' vertices refined into candidates
};

}  // namespace internal

EdgeWorkspace::EdgeWorkspace() : scratch_(std::make_unique<internal::EdgeScratch>()) {}
EdgeWorkspace::~EdgeWorkspace() = default;
EdgeWorkspace::EdgeWorkspace(EdgeWorkspace&&) noexcept = default;
EdgeWorkspace& EdgeWorkspace::operator=(EdgeWorkspace&&) noexcept = default;

namespace {

using internal::EdgeScratch;
using internal::Segment;

// 1 / Phi^-1(3/4): the MAD of zero-mean Gaussian residuals times this is their sigma.
constexpr double kMadToSigma = 1.482602218505602;
// Shorter segments are clutter (spike stubs, pieces of an arc), skipped between faces.
constexpr double kMinSegmentMm = 0.4;
// Gap allowed between the segments of a sharp vertex (spike stubs, the decimation's breakpoints).
constexpr double kSharpGapMm = 1.0;
// A face's fit needs this many points.
constexpr int kMinFacePoints = 8;
// A vertex needs this many points around it.
constexpr int kMinVertexPoints = 3;
// A face's fit (Refine): the first pass's stride on the outer faces and its biweight
// reweightings, the second pass's most reweightings.
constexpr int kFirstPassStride = 4;
constexpr int kFirstPassIterations = 2;
constexpr int kMaxSecondPassIterations = 4;
// Segments skipped between two faces at most.
constexpr int kMaxSkipped = 3;
// At a sharp vertex, each face's segment ends at most this far from their lines' intersection.
constexpr double kSharpReachMm = 2.0;
// A fillet's arc fit: Gauss-Newton iterations at most, and points it needs.
constexpr int kArcIterations = 3;
constexpr int kMinArcPoints = 5;
// Runs collected for refinement at most (a pathological profile).
constexpr std::size_t kMaxRuns = 256;

template <typename T>
std::string Str(const T& v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

double Cross(const Vector2d& a, const Vector2d& b) { return a.x() * b.y() - a.y() * b.x(); }
// Signed turn from direction a to direction b: positive convex (towards the sensor's side).
double Turn(const Vector2d& a, const Vector2d& b) { return std::atan2(Cross(a, b), a.dot(b)); }
// The normal on the sensor's side of a face traversed along t in profile order.
Vector2d SensorNormal(const Vector2d& t) { return Vector2d(t.y(), -t.x()); }
double Orientation(const Vector2d& n) { return std::atan2(n.x(), -n.y()); }

struct Line {
  Vector2d c = Vector2d::Zero();
  Vector2d d = Vector2d::UnitX();
};

bool Intersect(const Line& l1, const Line& l2, Vector2d* p) {
  const double den = Cross(l1.d, l2.d);
  if (std::abs(den) < 1e-9) return false;
  const double s = Cross(l2.c - l1.c, l2.d) / den;
  *p = l1.c + s * l1.d;
  return true;
}

// The model's chain as the locator needs it.
struct Chain {
  int k = 2;
  int feature_vertex = 0;
  std::array<double, kMaxFaces - 1> turn{};
  std::array<double, kMaxFaces - 2> inner{};
  double radius = 0.0;  // at vertex 0 (a fillet), 0 for sharp
  double min_outer = 2.0;
  bool check_lengths = true;
  bool check_turns = true;
  int upper_face = -1;     // kStep, kLap: the face whose normal is the orientation
  bool top_faces = false;  // kGroove: the orientation is the first and last faces' bisector
};

Chain ChainOf(const EdgeModel& m) {
  Chain c;
  c.k = m.num_faces;
  c.feature_vertex = m.feature_vertex;
  c.turn = m.turn_rad;
  c.inner = m.inner_length_mm;
  c.radius = m.type == EdgeType::kFillet ? m.fillet_radius_mm : 0.0;
  c.min_outer = m.min_outer_length_mm;
  if (m.type == EdgeType::kStep || m.type == EdgeType::kLap) {
    c.upper_face = m.feature_vertex == 0 ? 0 : 2;
  }
  c.top_faces = m.type == EdgeType::kGroove;
  return c;
}

double VertexRadius(const Chain& c, int v) { return v == 0 ? c.radius : 0.0; }

// Whether the line through (y0, z0) and (y1, z1) predicts z at y within thr, without dividing
// (a vertical pair predicts z1).
inline bool Predicts(double y0, double z0, double y1, double z1, double y, double z, double thr) {
  const double dy = y1 - y0;
  if (std::abs(dy) < 1e-9) return std::abs(z - z1) <= thr;
  return std::abs((z - z1) * dy - (z1 - z0) * (y - y1)) <= thr * std::abs(dy);
}

// Compacts the valid points of profile indices [first, last] into the scratch.
void Compact(const Profile& p, std::size_t first, std::size_t last, double y_min, double y_max,
             EdgeScratch& w) {
  const std::size_t cap = last - first + 1;
  w.y.resize(cap);
  w.z.resize(cap);
  w.index.resize(cap);
  double* oy = w.y.data();
  double* oz = w.z.data();
  int* oi = w.index.data();
  int n = 0;
  const Vector2d* pts = p.points_mm.data();
  const std::uint8_t* valid = p.valid.data();
  const bool all_y = std::isinf(y_min) && std::isinf(y_max);
  constexpr double kInf = std::numeric_limits<double>::infinity();
  // Branch-free: every point is written, the count advances over the kept ones. The profile is
  // usually cold (fresh from the sensor): fetched 2 KB ahead, once per cache line.
  for (std::size_t i0 = first; i0 <= last; i0 += 4) {
    __builtin_prefetch(pts + std::min(i0 + 128, last));
    const std::size_t i1 = std::min(i0 + 3, last);
    for (std::size_t i = i0; i <= i1; ++i) {
      const double qy = pts[i].x(), qz = pts[i].y();
      // False for a NaN or an infinity in either.
      const bool finite = std::abs(qy) + std::abs(qz) < kInf;
      const bool keep = (valid[i] != 0) & finite & (all_y | ((qy >= y_min) & (qy <= y_max)));
      oy[n] = qy;
      oz[n] = qz;
      oi[n] = static_cast<int>(i);
      n += keep ? 1 : 0;
    }
  }
  w.y.resize(static_cast<std::size_t>(n));
  w.z.resize(static_cast<std::size_t>(n));
  w.index.resize(static_cast<std::size_t>(n));
}

// Whether compacted point i is an isolated spike: none of its left neighbours' extrapolation,
// its right neighbours' extrapolation and their midpoint predicts it within thr (and at least
// one of them could be tested).
bool IsSpike(const EdgeScratch& w, int i, double thr) {
  const int n = static_cast<int>(w.y.size());
  const double* y = w.y.data();
  const double* z = w.z.data();
  if (i >= 2 && Predicts(y[i - 2], z[i - 2], y[i - 1], z[i - 1], y[i], z[i], thr)) return false;
  if (i + 2 < n && Predicts(y[i + 2], z[i + 2], y[i + 1], z[i + 1], y[i], z[i], thr)) return false;
  if (i >= 1 && i + 1 < n) {
    const double dy = y[i + 1] - y[i - 1];
    const bool mid = std::abs(dy) < 1e-9
                         ? std::abs(z[i] - 0.5 * (z[i - 1] + z[i + 1])) <= thr
                         : Predicts(y[i + 1], z[i + 1], y[i - 1], z[i - 1], y[i], z[i], thr);
    if (mid) return false;
  }
  return i >= 2 || i + 2 < n || (i >= 1 && i + 1 < n);
}

Vector2d P(const EdgeScratch& w, int i) {
  return Vector2d(w.y[static_cast<std::size_t>(i)], w.z[static_cast<std::size_t>(i)]);
}

// Largest distance of the decimated points strictly between decimated indices a and b from
// their chord; its decimated index in *at.
double MaxChordDistance(const EdgeScratch& w, int a, int b, int* at) {
  const double* y = w.dec_y.data();
  const double* z = w.dec_z.data();
  const double ty = y[b] - y[a], tz = z[b] - z[a];
  const double len = std::sqrt(ty * ty + tz * tz);
  *at = a;
  if (len < 1e-12) return 0.0;
  // |cross(t, q - p0)| = |ty * (z - z0) - tz * (y - y0)| = |ty * z - tz * y - off|.
  const double inv = 1.0 / len;
  const double ny = -tz * inv, nz = ty * inv;
  const double off = ny * y[a] + nz * z[a];
  double best = -1.0;
  int best_j = a;
  for (int j = a + 1; j < b; ++j) {
    const double d = std::abs(ny * y[j] + nz * z[j] - off);
    const bool better = d > best;
    best = better ? d : best;
    best_j = better ? j : best_j;
  }
  *at = best_j;
  return best;
}

Segment MakeSegment(const EdgeScratch& w, int da, int db) {
  Segment s;
  s.da = da;
  s.db = db;
  s.a = w.dec[static_cast<std::size_t>(da)];
  s.b = w.dec[static_cast<std::size_t>(db)];
  s.p0 = P(w, s.a);
  s.p1 = P(w, s.b);
  const Vector2d t = s.p1 - s.p0;
  s.length = t.norm();
  s.t = s.length > 1e-12 ? Vector2d(t / s.length) : Vector2d::UnitX();
  return s;
}

// Split-and-merge on the decimated points; the merged segments in w.merged, the significant
// ones (length >= kMinSegmentMm) in w.significant.
void SegmentProfile(const EdgeSettings& s, EdgeScratch& w) {
  const int n = static_cast<int>(w.y.size());
  // The decimated points: the first point of every stride that is not a spike, and the last
  // such point.
  const int stride = s.segmentation_stride;
  const double thr = s.spike_threshold_mm;
  w.dec.clear();
  for (int i = 0; i < n; i += stride) {
    for (int j = i; j < std::min(n, i + stride); ++j) {
      if (IsSpike(w, j, thr)) continue;
      w.dec.push_back(j);
      break;
    }
  }
  for (int j = n - 1; j > (w.dec.empty() ? -1 : w.dec.back()); --j) {
    if (IsSpike(w, j, thr)) continue;
    w.dec.push_back(j);
    break;
  }
  if (w.dec.size() < 2) {
    w.dec.clear();
    w.dec.push_back(0);
    w.dec.push_back(n - 1);
  }
  const int m = static_cast<int>(w.dec.size());
  w.dec_y.resize(static_cast<std::size_t>(m));
  w.dec_z.resize(static_cast<std::size_t>(m));
  for (int j = 0; j < m; ++j) {
    const std::size_t i = static_cast<std::size_t>(w.dec[static_cast<std::size_t>(j)]);
    w.dec_y[static_cast<std::size_t>(j)] = w.y[i];
    w.dec_z[static_cast<std::size_t>(j)] = w.z[i];
  }
  // Split, in order: the left half is processed first.
  w.stack.clear();
  w.stack.emplace_back(0, m - 1);
  // (a, b) ranges in decimated indices, output in profile order.
  w.merged.clear();
  std::vector<std::pair<int, int>>& st = w.stack;
  // Ranges accepted as segments are appended to w.segments via their decimated endpoints.
  w.segments.clear();
  while (!st.empty()) {
    const auto [a, b] = st.back();
    st.pop_back();
    int at = a;
    if (b - a >= 2 && MaxChordDistance(w, a, b, &at) > s.segmentation_tolerance_mm) {
      st.emplace_back(at, b);
      st.emplace_back(a, at);
      continue;
    }
    w.segments.push_back(MakeSegment(w, a, b));
  }
  // Merge neighbours whose union still fits its chord.
  for (const Segment& seg : w.segments) {
    if (!w.merged.empty()) {
      const Segment& prev = w.merged.back();
      int at = 0;
      const int da = prev.da;
      const int db = seg.db;
      // Two segments meeting at a clear corner cannot merge: their joint is about
      // la lb sin(turn) / (la + lb) from the union's chord.
      const double turn = std::abs(Cross(prev.t, seg.t));
      if (prev.length * seg.length * turn >
          3.0 * s.segmentation_tolerance_mm * (prev.length + seg.length)) {
        w.merged.push_back(seg);
        continue;
      }
      if (MaxChordDistance(w, da, db, &at) <= 1.5 * s.segmentation_tolerance_mm) {
        w.merged.back() = MakeSegment(w, da, db);
        continue;
      }
    }
    w.merged.push_back(seg);
  }
  w.significant.clear();
  for (int i = 0; i < static_cast<int>(w.merged.size()); ++i) {
    if (w.merged[static_cast<std::size_t>(i)].length >= kMinSegmentMm) w.significant.push_back(i);
  }
}

// One face's robust fit: total least squares with Tukey's biweight, scale from the MAD.
struct FaceFit {
  Line line;
  double sigma = 0.0;
  double rms = 0.0;
  int inliers = 0;
  int points = 0;
  double extent = 0.0;  // farthest point used from the vertex the window starts at, along d
  int first = 0;        // compacted indices spanned
  int last = 0;
  bool ok = false;
};

// Weighted sums of points relative to an origin; the total least squares line from them.
struct Moments {
  double w = 0.0, y = 0.0, z = 0.0, yy = 0.0, yz = 0.0, zz = 0.0;
  void Add(double wt, double dy, double dz) {
    w += wt;
    y += wt * dy;
    z += wt * dz;
    yy += wt * dy * dy;
    yz += wt * dy * dz;
    zz += wt * dz * dz;
  }
  // The line through the weighted centroid along the principal axis, its direction on the same
  // side as line->d; false (line unchanged) without weight.
  bool Fit(double oy, double oz, Line* line) const {
    if (!(w > 0.0)) return false;
    const double inv = 1.0 / w;
    const double my = y * inv, mz = z * inv;
    const double syy = yy - y * my, szz = zz - z * mz, syz = yz - y * mz;
    const double angle = 0.5 * std::atan2(2.0 * syz, syy - szz);
    Vector2d d(std::cos(angle), std::sin(angle));
    if (d.dot(line->d) < 0.0) d = -d;
    line->c = Vector2d(oy + my, oz + mz);
    line->d = d;
    return true;
  }
};

// Tukey's biweight of a residual r, given 1 / cut^2 (0: every weight is 1); 0 beyond the cut.
inline double Biweight(double r, double inv_cut2) {
  const double u2 = r * r * inv_cut2;
  const double a = u2 < 1.0 ? 1.0 - u2 : 0.0;
  return a * a;
}

// Reweightings of the stored points of a face (w.sy, w.sz, n of them) from f->line with the cut
// of f->sigma; the inliers and their RMS are those of the last one.
void Reweight(const EdgeSettings& s, int n, int iterations, const EdgeScratch& w, FaceFit* f) {
  const double* y = w.sy.data();
  const double* z = w.sz.data();
  const double cut = s.tukey_c * f->sigma;
  const double inv_cut2 = 1.0 / (cut * cut);
  for (int it = 0; it < iterations; ++it) {
    const Vector2d nn = SensorNormal(f->line.d);
    const double ny = nn.x(), nz = nn.y();
    const double cy = f->line.c.x(), cz = f->line.c.y();
    Moments m;
    double ss = 0.0;
    int inl = 0;
    for (int i = 0; i < n; ++i) {
      const double dy = y[i] - cy, dz = z[i] - cz;
      const double r = ny * dy + nz * dz;
      const double wt = Biweight(r, inv_cut2);
      m.Add(wt, dy, dz);
      const bool in = wt > 0.0;
      ss += in ? r * r : 0.0;
      inl += in ? 1 : 0;
    }
    if (!m.Fit(cy, cz, &f->line)) break;
    f->inliers = inl;
    f->rms = inl > 0 ? std::sqrt(ss / inl) : 0.0;
  }
}

// The robust scale of the stored points' residuals from `line`: the MAD of at most about 32 of
// them (a first estimate: the second pass refines it).
double RobustScale(const EdgeSettings& s, int n, EdgeScratch& w, const Line& line) {
  const Vector2d nn = SensorNormal(line.d);
  const double cy = line.c.x(), cz = line.c.y();
  const double* y = w.sy.data();
  const double* z = w.sz.data();
  const int step = std::max(1, n / 32);
  w.abs_r.clear();
  for (int i = 0; i < n; i += step) {
    w.abs_r.push_back(std::abs(nn.x() * (y[i] - cy) + nn.y() * (z[i] - cz)));
  }
  const auto mid = w.abs_r.begin() + static_cast<std::ptrdiff_t>(w.abs_r.size() / 2);
  std::nth_element(w.abs_r.begin(), mid, w.abs_r.end());
  return std::max(kMadToSigma * *mid, s.min_noise_sigma_mm);
}

// The refined geometry of one candidate.
struct Geometry {
  std::array<Line, kMaxFaces> lines{};
  std::array<FaceFit, kMaxFaces> fits{};
  std::array<Vector2d, kMaxFaces - 1> v{};
  std::array<double, kMaxFaces - 1> turn{};
  std::array<double, kMaxFaces - 1> vertex_fit{};
  std::array<int, kMaxFaces> seg_a{};
  std::array<int, kMaxFaces> seg_b{};
  bool ok = false;
};

double TangentLength(double radius, double turn) { return radius * std::tan(0.5 * std::abs(turn)); }

// Selects every step-th candidate point of face f for its fit, from the current lines and
// vertices, into w.sy, w.sz, and fits them in the same walk: weighted by the biweight of their
// residual from the current line with 1 / cut^2 = |inv_cut2| (0: unweighted; negative: no fit,
// fit->line is the current line). The fitted line and the inliers (non-zero weights) and their
// RMS about the current line in *fit; returns the number of points.
int SelectFace(const Chain& c, const EdgeSettings& s, const Geometry& g, int f, double band,
               int step, double inv_cut2, EdgeScratch& w, FaceFit* fit) {
  const int n = static_cast<int>(w.y.size());
  const int pad = 2 * s.segmentation_stride + 2;
  const std::size_t sf = static_cast<std::size_t>(f);
  const Line& l = g.lines[sf];
  const double dy = l.d.x(), dz = l.d.y();
  const double ny = dz, nz = -dy;  // SensorNormal(l.d)
  if (w.sy.size() < static_cast<std::size_t>(n)) {
    w.sy.resize(static_cast<std::size_t>(n));
    w.sz.resize(static_cast<std::size_t>(n));
  }
  const double* Y = w.y.data();
  const double* Z = w.z.data();
  double* oy = w.sy.data();
  double* oz = w.sz.data();
  int m = 0, first = std::numeric_limits<int>::max(), last = -1, inl = 0;
  double extent = 0.0, ss = 0.0;
  Moments mo;
  const auto trim = [&](int v) {
    const double r = VertexRadius(c, v);
    return (r > 0.0 ? TangentLength(r, g.turn[static_cast<std::size_t>(v)]) : 0.0) +
           s.vertex_margin_mm;
  };
  Vector2d o = Vector2d::Zero();
  // Points at u in [lo, hi] along `sign` * d from `o` and within the band of the line; the walk
  // stops past hi + 1 when `stop` is set.
  const auto walk = [&](int i0, int i1, int di, double sign, double lo, double hi, bool stop) {
    const double vy = o.x(), vz = o.y();
    const double off = ny * (l.c.x() - vy) + nz * (l.c.y() - vz);  // the line from o
    int beyond = 0;
    for (int i = i0; di > 0 ? i <= i1 : i >= i1; i += di) {
      const double qy = Y[i] - vy, qz = Z[i] - vz;
      const double u = sign * (qy * dy + qz * dz);
      if (u > hi + 1.0 && stop) {
        // Past the window: three points in a row end the walk, a spike alone does not.
        if (++beyond >= 3) break;
        continue;
      }
      beyond = 0;
      // Well before the window (about 0.05 mm between points): skip ahead.
      if (u < lo - 1.0 && (di == 1 || di == -1)) {
        i += 3 * di;
        continue;
      }
      const double r = ny * qy + nz * qz - off;
      if (u < lo || u > hi || std::abs(r) > band) continue;
      oy[m] = Y[i];
      oz[m] = Z[i];
      ++m;
      first = std::min(first, i);
      last = std::max(last, i);
      extent = std::max(extent, u);
      const double wt = Biweight(r, std::abs(inv_cut2));
      if (inv_cut2 >= 0.0) mo.Add(wt, qy, qz);
      const bool in = wt > 0.0;
      ss += in ? r * r : 0.0;
      inl += in ? 1 : 0;
    }
  };
  if (f == 0) {
    // Backwards from vertex 0.
    const double lo = trim(0);
    o = g.v[0];
    walk(std::min(n - 1, g.seg_b[0] + pad), 0, -step, -1.0, lo, lo + s.fit_window_mm, true);
  } else if (f == c.k - 1) {
    const double lo = trim(f - 1);
    o = g.v[sf - 1];
    walk(std::max(0, g.seg_a[sf] - pad), n - 1, step, 1.0, lo, lo + s.fit_window_mm, true);
  } else {
    o = g.v[sf - 1];
    const double len = (g.v[sf] - o).dot(l.d);
    walk(std::max(0, g.seg_a[sf] - pad), std::min(n - 1, g.seg_b[sf] + pad), step, 1.0, trim(f - 1),
         len - trim(f), false);
  }
  fit->first = first;
  fit->last = last;
  fit->extent = extent;
  fit->points = m;
  fit->line = l;
  if (inv_cut2 >= 0.0) mo.Fit(o.x(), o.y(), &fit->line);
  fit->inliers = inl;
  fit->rms = inl > 0 ? std::sqrt(ss / inl) : 0.0;
  return m;
}

bool UpdateVertices(Geometry& g, int k) {
  for (int v = 0; v + 1 < k; ++v) {
    const std::size_t sv = static_cast<std::size_t>(v);
    if (!Intersect(g.lines[sv], g.lines[sv + 1], &g.v[sv])) return false;
    g.turn[sv] = Turn(g.lines[sv].d, g.lines[sv + 1].d);
  }
  return true;
}

// Distance of q from a half-line starting at o along u.
double HalfLineDistance(const Vector2d& q, const Vector2d& o, const Vector2d& u) {
  const Vector2d e = q - o;
  const double t = e.dot(u);
  return t <= 0.0 ? e.norm() : std::abs(Cross(u, e));
}

// The shape around vertex v: two half-lines, or two half-lines joined by the tangent arc.
struct VertexShape {
  Vector2d ta, tb, centre;
  Vector2d da, db;  // face directions
  double radius = 0.0;
  double Distance(const Vector2d& q) const {
    double d = std::min(HalfLineDistance(q, ta, -da), HalfLineDistance(q, tb, db));
    if (radius > 0.0) {
      const Vector2d a = ta - centre, b = tb - centre, e = q - centre;
      const double ab = Cross(a, b);
      if (Cross(a, e) * ab >= 0.0 && Cross(e, b) * ab >= 0.0) {
        d = std::min(d, std::abs(e.norm() - radius));
      }
    }
    return d;
  }
};

VertexShape ShapeAt(const Geometry& g, int v, double radius) {
  const std::size_t sv = static_cast<std::size_t>(v);
  VertexShape sh;
  sh.da = g.lines[sv].d;
  sh.db = g.lines[sv + 1].d;
  sh.radius = radius;
  const double turn = g.turn[sv];
  const double tl = radius > 0.0 ? TangentLength(radius, turn) : 0.0;
  sh.ta = g.v[sv] - tl * sh.da;
  sh.tb = g.v[sv] + tl * sh.db;
  const double sgn = turn > 0.0 ? 1.0 : -1.0;
  sh.centre = sh.ta - sgn * radius * SensorNormal(sh.da);
  return sh;
}

// The fraction of the points within the check radius of vertex v that lie on its shape; the
// number of points in *count.
double VertexFit(const Chain& c, const EdgeSettings& s, const Geometry& g, int v,
                 const EdgeScratch& w, int* count) {
  const std::size_t sv = static_cast<std::size_t>(v);
  const double radius = VertexRadius(c, v);
  const VertexShape sh = ShapeAt(g, v, radius);
  const double reach = (radius > 0.0 ? TangentLength(radius, g.turn[sv]) : 0.0) +
                       s.vertex_margin_mm + s.vertex_check_mm;
  const int n = static_cast<int>(w.y.size());
  // Start from the point nearest the vertex between the two faces' segments.
  const int pad = 2 * s.segmentation_stride + 2;
  const int i0 = std::max(0, std::min(g.seg_b[sv], g.seg_a[sv + 1]) - pad);
  const int i1 = std::min(n - 1, std::max(g.seg_b[sv], g.seg_a[sv + 1]) + pad);
  int best = i0;
  double best_d = std::numeric_limits<double>::infinity();
  for (int i = i0; i <= i1; ++i) {
    const double d = (P(w, i) - g.v[sv]).squaredNorm();
    if (d < best_d) {
      best_d = d;
      best = i;
    }
  }
  int total = 0, good = 0, far = 0;
  const auto visit = [&](int i) {
    const Vector2d q = P(w, i);
    const double d = (q - g.v[sv]).norm();
    if (d > reach) {
      // Past the reach: three points in a row farther than 1 mm more end the walk, a spike
      // alone does not.
      far = d < reach + 1.0 ? 0 : far + 1;
      return far < 3;
    }
    far = 0;
    ++total;
    if (sh.Distance(q) <= s.vertex_fit_tolerance_mm) ++good;
    return true;
  };
  for (int i = best; i >= 0 && visit(i); --i) {
  }
  far = 0;
  for (int i = best + 1; i < n && visit(i); ++i) {
  }
  *count = total;
  return total > 0 ? static_cast<double>(good) / total : 0.0;
}

// Refines the candidate whose faces are the segments `faces` (indices into w.merged). First
// pass, on every kFirstPassStride-th point of the outer faces' windows (all of the inner ones')
// from the segments: an unweighted fit, the scale, kFirstPassIterations reweightings. Second
// pass, on all points of the windows from the first pass's vertices, in a band of 8 scales: a
// one-step biweight fit from the first pass's lines and scales, the scale from its inliers, and
// reweightings only when the start was poor.
bool Refine(const Chain& c, const EdgeSettings& s, const int* faces, EdgeScratch& w, Geometry* g) {
  for (int f = 0; f < c.k; ++f) {
    const Segment& seg = w.merged[static_cast<std::size_t>(faces[f])];
    g->lines[static_cast<std::size_t>(f)] = Line{seg.p0, seg.t};
    g->seg_a[static_cast<std::size_t>(f)] = seg.a;
    g->seg_b[static_cast<std::size_t>(f)] = seg.b;
  }
  g->ok = false;
  if (!UpdateVertices(*g, c.k)) return false;
  for (int f = 0; f < c.k; ++f) {
    FaceFit& fit = g->fits[static_cast<std::size_t>(f)];
    const bool outer = f == 0 || f == c.k - 1;
    const int n =
        SelectFace(c, s, *g, f, s.fit_band_mm, outer ? kFirstPassStride : 1, 0.0, w, &fit);
    if (n < kMinFacePoints / 2) return false;
    fit.sigma = RobustScale(s, n, w, fit.line);
    Reweight(s, n, kFirstPassIterations, w, &fit);
  }
  double sigma = 0.0;
  for (int f = 0; f < c.k; ++f) {
    const FaceFit& fit = g->fits[static_cast<std::size_t>(f)];
    g->lines[static_cast<std::size_t>(f)] = fit.line;
    sigma = std::max(sigma, fit.sigma);
  }
  if (!UpdateVertices(*g, c.k)) return false;
  const double band = std::min(s.fit_band_mm, std::max(0.15, 8.0 * sigma));
  for (int f = 0; f < c.k; ++f) {
    FaceFit& fit = g->fits[static_cast<std::size_t>(f)];
    // The walk's inlier RMS about the first pass's line at its cut is the scale (a scale too
    // small in the first pass is corrected: truncated at 3 sigma the RMS is still 0.99 sigma).
    const double cut = s.tukey_c * fit.sigma;
    const int n = SelectFace(c, s, *g, f, band, 1, 1.0 / (cut * cut), w, &fit);
    if (n < kMinFacePoints) return false;
    if (fit.inliers >= kMinFacePoints) {
      fit.sigma = std::max(fit.rms, s.min_noise_sigma_mm);
    } else {
      // The first pass's line or scale was far off: start again from its line with the MAD.
      fit.line = g->lines[static_cast<std::size_t>(f)];
      fit.sigma = RobustScale(s, n, w, fit.line);
      fit.inliers = 0;
    }
    // The walk's one-step fit from a good start is the fit when nearly all the band's points
    // were its inliers; otherwise (a first pass on a short coarse segment can be poor)
    // reweightings at the new scale until the inliers change by less than 2%.
    for (int it = 0, before = fit.inliers; 50 * (n - before) > n && it < kMaxSecondPassIterations;
         ++it) {
      Reweight(s, n, 1, w, &fit);
      if (50 * std::abs(fit.inliers - before) <= n) break;
      before = fit.inliers;
    }
    fit.ok = fit.inliers >= kMinFacePoints;
    if (!fit.ok) return false;
  }
  for (int f = 0; f < c.k; ++f) {
    g->lines[static_cast<std::size_t>(f)] = g->fits[static_cast<std::size_t>(f)].line;
  }
  if (!UpdateVertices(*g, c.k)) return false;
  g->ok = true;
  return true;
}

// A fillet's feature point from its arc's points: the circle of the model's radius with its
// centre on the faces' bisector, c(t) = v - sgn t n at distance t from the vertex v, fitted by
// Gauss-Newton on t with Tukey weights to the points between the tangent points; the point is
// c + sgn r n. The faces alone would put it at t = r / cos(turn / 2), which carries the learned
// radius's error (times 1 / sin(half the opening angle) - 1) into every location; fitted to the
// arc that error mostly cancels (about a tenth of it remains for a 90 degree fillet). False when
// the arc shows too few points or the fit runs off.
bool ArcPoint(const Chain& c, const EdgeSettings& s, const Geometry& g, EdgeScratch& w,
              const Vector2d& n, Vector2d* point) {
  const double turn = g.turn[0];
  const double sgn = turn > 0.0 ? 1.0 : -1.0;
  const double r = c.radius;
  const double t0 = r / std::cos(0.5 * std::abs(turn));
  const double tl = TangentLength(r, turn);
  const Vector2d v = g.v[0];
  const Vector2d da = g.lines[0].d, db = g.lines[1].d;
  const Vector2d sn = sgn * n;
  const double sigma = std::max({g.fits[0].sigma, g.fits[1].sigma, s.min_noise_sigma_mm});
  const double cut = s.tukey_c * sigma;
  const double inv_cut2 = 1.0 / (cut * cut);
  const int i0 = std::min(g.fits[0].last, g.fits[1].first);
  const int i1 = std::max(g.fits[0].last, g.fits[1].first);
  // The arc's points, once (the faces' fit buffers are free by now).
  if (w.sy.size() < w.y.size()) {
    w.sy.resize(w.y.size());
    w.sz.resize(w.y.size());
  }
  double* ay = w.sy.data();
  double* az = w.sz.data();
  int m = 0;
  for (int i = i0; i <= i1; ++i) {
    const Vector2d q(w.y[static_cast<std::size_t>(i)], w.z[static_cast<std::size_t>(i)]);
    if ((v - q).dot(da) > tl || (q - v).dot(db) > tl) continue;
    ay[m] = q.x();
    az[m] = q.y();
    ++m;
  }
  if (m < kMinArcPoints) return false;
  double t = t0;
  for (int it = 0; it < kArcIterations; ++it) {
    const double cy = v.x() - t * sn.x(), cz = v.y() - t * sn.y();
    double jtj = 0.0, jte = 0.0;
    int count = 0;
    for (int i = 0; i < m; ++i) {
      const double ey = ay[i] - cy, ez = az[i] - cz;
      const double len = std::sqrt(ey * ey + ez * ez);
      if (len < 1e-9) continue;
      const double res = len - r;
      const double wt = Biweight(res, inv_cut2);
      if (wt == 0.0) continue;
      const double jac = (ey * sn.x() + ez * sn.y()) / len;
      jtj += wt * jac * jac;
      jte += wt * jac * res;
      ++count;
    }
    if (count < kMinArcPoints || !(jtj > 0.0)) return false;
    const double step = -jte / jtj;
    t += step;
    if (std::abs(step) < 1e-5) break;
  }
  if (!(std::abs(t - t0) < 0.25 * r)) return false;
  *point = v - t * sn + r * sn;
  return true;
}

// The feature point and orientation of refined geometry.
void FeatureOf(const Chain& c, const EdgeSettings& s, const Geometry& g, EdgeScratch& w,
               Vector2d* point, double* orientation) {
  const int v = c.feature_vertex;
  const std::size_t sv = static_cast<std::size_t>(v);
  const Vector2d n = (SensorNormal(g.lines[sv].d) + SensorNormal(g.lines[sv + 1].d)).normalized();
  if (c.upper_face >= 0) {
    // A step's or lap joint's wall is short and steep, its angle poorly measured: their
    // orientation is the upper face's normal.
    *orientation = Orientation(SensorNormal(g.lines[static_cast<std::size_t>(c.upper_face)].d));
  } else if (c.top_faces) {
    // A groove's flanks are short; its top faces, long, give the plate's normal.
    const std::size_t last = static_cast<std::size_t>(c.k - 1);
    *orientation =
        Orientation((SensorNormal(g.lines[0].d) + SensorNormal(g.lines[last].d)).normalized());
  } else {
    *orientation = Orientation(n);
  }
  const double radius = VertexRadius(c, v);
  if (radius > 0.0) {
    if (!ArcPoint(c, s, g, w, n, point)) {
      const VertexShape sh = ShapeAt(g, v, radius);
      const double sgn = g.turn[sv] > 0.0 ? 1.0 : -1.0;
      *point = sh.centre + sgn * radius * n;
    }
  } else {
    *point = g.v[sv];
  }
}

double LengthTolerance(const EdgeSettings& s, double length) {
  return s.length_tolerance_mm + s.length_tolerance_rel * length;
}

// Checks a refined candidate against the chain and scores it; false if it fails a check.
bool Score(const Chain& c, const EdgeSettings& s, const Geometry& g, EdgeScratch& w,
           EdgeCandidate* out) {
  double turn_err2 = 0.0, len_err2 = 0.0, max_turn = 0.0, max_len = 0.0;
  for (int v = 0; v + 1 < c.k; ++v) {
    const std::size_t sv = static_cast<std::size_t>(v);
    const double e = g.turn[sv] - c.turn[sv];
    max_turn = std::max(max_turn, std::abs(e));
    turn_err2 += (e / s.angle_tolerance_rad) * (e / s.angle_tolerance_rad);
  }
  if (c.check_turns && max_turn > s.angle_tolerance_rad) return false;
  for (int f = 1; f + 1 < c.k; ++f) {
    const std::size_t sf = static_cast<std::size_t>(f);
    const double len = (g.v[sf] - g.v[sf - 1]).dot(g.lines[sf].d);
    const double e = len - c.inner[sf - 1];
    const double tol = LengthTolerance(s, c.inner[sf - 1]);
    max_len = std::max(max_len, std::abs(e));
    len_err2 += (e / tol) * (e / tol);
    if (c.check_lengths && std::abs(e) > tol) return false;
    if (len <= 0.0) return false;
  }
  const double trim_first =
      (VertexRadius(c, 0) > 0.0 ? TangentLength(c.radius, g.turn[0]) : 0.0) + s.vertex_margin_mm;
  if (g.fits[0].extent < std::min(c.min_outer, trim_first + s.fit_window_mm)) return false;
  const std::size_t last = static_cast<std::size_t>(c.k - 1);
  const double trim_last = s.vertex_margin_mm;
  if (g.fits[last].extent < std::min(c.min_outer, trim_last + s.fit_window_mm)) return false;
  double worst = 1.0;
  for (int v = 0; v + 1 < c.k; ++v) {
    int count = 0;
    const double fit = VertexFit(c, s, g, v, w, &count);
    if (count < kMinVertexPoints || fit < s.min_vertex_fit_fraction) return false;
    worst = std::min(worst, fit);
  }
  FeatureOf(c, s, g, w, &out->point_mm, &out->orientation_rad);
  out->score = worst * std::exp(-0.5 * (turn_err2 + len_err2));
  out->max_turn_error_rad = max_turn;
  out->max_length_error_mm = max_len;
  double ss = 0.0, sigma = 0.0;
  int inl = 0, first = std::numeric_limits<int>::max(), lastp = 0;
  for (int f = 0; f < c.k; ++f) {
    const FaceFit& ff = g.fits[static_cast<std::size_t>(f)];
    ss += ff.rms * ff.rms * ff.inliers;
    inl += ff.inliers;
    sigma = std::max(sigma, ff.sigma);
    first = std::min(first, ff.first);
    lastp = std::max(lastp, ff.last);
  }
  out->rms_residual_mm = inl > 0 ? std::sqrt(ss / inl) : 0.0;
  out->noise_sigma_mm = sigma;
  out->inliers = inl;
  out->first_index = static_cast<std::size_t>(w.index[static_cast<std::size_t>(first)]);
  out->last_index = static_cast<std::size_t>(w.index[static_cast<std::size_t>(lastp)]);
  for (int v = 0; v + 1 < kMaxFaces; ++v) {
    const std::size_t sv = static_cast<std::size_t>(v);
    out->vertices_mm[sv] = v + 1 < c.k ? g.v[sv] : Vector2d::Zero();
    out->turn_rad[sv] = v + 1 < c.k ? g.turn[sv] : 0.0;
  }
  return true;
}

// Adds a candidate unless a better one already stands at its point.
void AddCandidate(const EdgeSettings& s, const EdgeCandidate& cand, EdgeScratch& w) {
  for (EdgeCandidate& e : w.found) {
    if ((e.point_mm - cand.point_mm).norm() < s.duplicate_distance_mm) {
      if (cand.score > e.score) e = cand;
      return;
    }
  }
  if (static_cast<int>(w.found.size()) < s.max_candidates) w.found.push_back(cand);
}

// Tries the runs of significant segments that match the chain's turns coarsely: collected
// first, then refined best first (longest faces, in units of the fit window), one per feature
// vertex: a run whose coarse feature vertex is within duplicate_distance_mm of an accepted
// one's is the same feature seen through other segments, and is not refined again.
void Search(const Chain& c, const EdgeSettings& s, EdgeScratch& w) {
  const int m = static_cast<int>(w.significant.size());
  const double coarse_turn = 2.5 * s.angle_tolerance_rad;
  int faces[kMaxFaces];
  const auto seg = [&](int j) -> const Segment& {
    return w.merged[static_cast<std::size_t>(w.significant[static_cast<std::size_t>(j)])];
  };
  w.runs.clear();
  // Depth-first over the faces; j is the significant index of face f.
  const auto descend = [&](auto&& self, int f, int j) -> void {
    faces[f] = w.significant[static_cast<std::size_t>(j)];
    const Segment& sf = seg(j);
    const bool outer = f == 0 || f == c.k - 1;
    if (outer && sf.length < 0.5 * c.min_outer) return;
    if (!outer) {
      const double l = c.inner[static_cast<std::size_t>(f - 1)];
      if (std::abs(sf.length - l) > 2.0 * LengthTolerance(s, l) + 2.0 * kSharpGapMm) return;
    }
    if (f == c.k - 1) {
      if (w.runs.size() >= kMaxRuns) return;
      internal::Run run;
      double key = 0.0;
      for (int i = 0; i < c.k; ++i) {
        run.faces[static_cast<std::size_t>(i)] = faces[i];
        key += std::min(w.merged[static_cast<std::size_t>(faces[i])].length, s.fit_window_mm);
      }
      const Segment& a = w.merged[static_cast<std::size_t>(faces[c.feature_vertex])];
      const Segment& b = w.merged[static_cast<std::size_t>(faces[c.feature_vertex + 1])];
      if (!Intersect(Line{a.p1, a.t}, Line{b.p0, b.t}, &run.vertex)) {
        run.vertex = 0.5 * (a.p1 + b.p0);
      }
      run.key = key;
      w.runs.push_back(run);
      return;
    }
    const double r = VertexRadius(c, f);
    const double turn = c.turn[static_cast<std::size_t>(f)];
    if (r > 0.0) {
      // A fillet: the gap between the faces' segments is about the arc's chord.
      const double gap_max = 2.0 * r * std::sin(0.5 * std::abs(turn)) + kSharpGapMm;
      for (int jn = j + 1; jn < m && jn <= j + 1 + kMaxSkipped; ++jn) {
        const Segment& sn = seg(jn);
        if ((sn.p0 - sf.p1).norm() > gap_max) break;
        if (std::abs(Turn(sf.t, sn.t) - turn) > coarse_turn) continue;
        self(self, f + 1, jn);
      }
      return;
    }
    // A sharp vertex: both segments end within kSharpReachMm of their lines' intersection, so
    // that short clutter segments around the vertex (spike stubs, a chord across the corner)
    // can be skipped.
    for (int jn = j + 1; jn < m && jn <= j + 1 + kMaxSkipped; ++jn) {
      const Segment& sn = seg(jn);
      if ((sn.p0 - sf.p1).norm() > 2.0 * kSharpReachMm) break;
      if (std::abs(Turn(sf.t, sn.t) - turn) > coarse_turn) continue;
      Vector2d x;
      if (!Intersect(Line{sf.p1, sf.t}, Line{sn.p0, sn.t}, &x)) continue;
      if ((x - sf.p1).norm() > kSharpReachMm || (sn.p0 - x).norm() > kSharpReachMm) continue;
      self(self, f + 1, jn);
    }
  };
  for (int j = 0; j < m; ++j) descend(descend, 0, j);
  std::stable_sort(w.runs.begin(), w.runs.end(),
                   [](const internal::Run& a, const internal::Run& b) { return a.key > b.key; });
  Geometry g;
  EdgeCandidate cand;
  w.accepted.clear();
  for (const internal::Run& run : w.runs) {
    bool seen = false;
    for (const Vector2d& v : w.accepted) {
      if ((v - run.vertex).norm() < s.duplicate_distance_mm) seen = true;
    }
    if (seen) continue;
    if (!Refine(c, s, run.faces.data(), w, &g) || !Score(c, s, g, w, &cand)) continue;
    cand.in_range =
        cand.point_mm.x() >= s.search_y_min_mm && cand.point_mm.x() <= s.search_y_max_mm &&
        cand.point_mm.y() >= s.search_z_min_mm && cand.point_mm.y() <= s.search_z_max_mm;
    AddCandidate(s, cand, w);
    w.accepted.push_back(run.vertex);
  }
}

bool ValidProfile(const Profile& p, std::string* why) {
  if (p.points_mm.empty()) {
    *why = "the profile is empty";
    return false;
  }
  if (p.valid.size() != p.points_mm.size()) {
    *why = "the profile has " + Str(p.points_mm.size()) + " points but " + Str(p.valid.size()) +
           " valid flags";
    return false;
  }
  return true;
}

// Fewer valid points than this cannot hold two faces' fits.
constexpr int kMinValidPoints = 2 * kMinFacePoints;

}  // namespace

std::string ValidateEdgeSettings(const EdgeSettings& s) {
  const auto positive = [](double v) { return v > 0.0 && std::isfinite(v); };
  const auto name = [](const char* n, double v) { return std::string(n) + " = " + Str(v); };
  if (!positive(s.spike_threshold_mm)) {
    return name("spike_threshold_mm", s.spike_threshold_mm) + " must be > 0";
  }
  if (s.segmentation_stride < 1 || s.segmentation_stride > 16) {
    return name("segmentation_stride", s.segmentation_stride) + " must be in [1, 16]";
  }
  if (!positive(s.segmentation_tolerance_mm)) {
    return name("segmentation_tolerance_mm", s.segmentation_tolerance_mm) + " must be > 0";
  }
  if (!(s.angle_tolerance_rad > 0.0 && s.angle_tolerance_rad < kPi / 4)) {
    return name("angle_tolerance_rad", s.angle_tolerance_rad) + " must be in (0, pi/4)";
  }
  if (!(s.length_tolerance_mm >= 0.0 && std::isfinite(s.length_tolerance_mm))) {
    return name("length_tolerance_mm", s.length_tolerance_mm) + " must be >= 0";
  }
  if (!(s.length_tolerance_rel >= 0.0 && s.length_tolerance_rel < 1.0)) {
    return name("length_tolerance_rel", s.length_tolerance_rel) + " must be in [0, 1)";
  }
  if (!(s.length_tolerance_mm + s.length_tolerance_rel > 0.0)) {
    return "length_tolerance_mm and length_tolerance_rel are both 0";
  }
  if (!(s.vertex_margin_mm >= 0.0 && s.vertex_margin_mm < 10.0)) {
    return name("vertex_margin_mm", s.vertex_margin_mm) + " must be in [0, 10)";
  }
  if (!(s.fit_window_mm >= 1.0 && s.fit_window_mm <= 100.0)) {
    return name("fit_window_mm", s.fit_window_mm) + " must be in [1, 100]";
  }
  if (!positive(s.fit_band_mm)) return name("fit_band_mm", s.fit_band_mm) + " must be > 0";
  if (!positive(s.tukey_c)) return name("tukey_c", s.tukey_c) + " must be > 0";
  if (!positive(s.min_noise_sigma_mm)) {
    return name("min_noise_sigma_mm", s.min_noise_sigma_mm) + " must be > 0";
  }
  if (!positive(s.vertex_check_mm)) {
    return name("vertex_check_mm", s.vertex_check_mm) + " must be > 0";
  }
  if (!positive(s.vertex_fit_tolerance_mm)) {
    return name("vertex_fit_tolerance_mm", s.vertex_fit_tolerance_mm) + " must be > 0";
  }
  if (!(s.min_vertex_fit_fraction > 0.0 && s.min_vertex_fit_fraction <= 1.0)) {
    return name("min_vertex_fit_fraction", s.min_vertex_fit_fraction) + " must be in (0, 1]";
  }
  if (!positive(s.min_outer_length_mm)) {
    return name("min_outer_length_mm", s.min_outer_length_mm) + " must be > 0";
  }
  if (!(s.ambiguity_ratio > 0.0 && s.ambiguity_ratio <= 1.0)) {
    return name("ambiguity_ratio", s.ambiguity_ratio) + " must be in (0, 1]";
  }
  if (!positive(s.duplicate_distance_mm)) {
    return name("duplicate_distance_mm", s.duplicate_distance_mm) + " must be > 0";
  }
  if (std::isnan(s.search_y_min_mm) || std::isnan(s.search_y_max_mm) ||
      std::isnan(s.search_z_min_mm) || std::isnan(s.search_z_max_mm) ||
      !(s.search_y_min_mm <= s.search_y_max_mm) || !(s.search_z_min_mm <= s.search_z_max_mm)) {
    return "the search window [" + Str(s.search_y_min_mm) + ", " + Str(s.search_y_max_mm) +
           "] x [" + Str(s.search_z_min_mm) + ", " + Str(s.search_z_max_mm) + "] is empty";
  }
  if (s.max_candidates < 1 || s.max_candidates > 1000) {
    return name("max_candidates", s.max_candidates) + " must be in [1, 1000]";
  }
  return {};
}

void LocateEdge(const EdgeModel& model, const Profile& profile, const EdgeSettings& settings,
                EdgeWorkspace& workspace, EdgeLocateResult& result) {
  result.status = EdgeStatus::kNotFound;
  result.failure_message.clear();
  result.point_mm.setZero();
  result.orientation_rad = 0.0;
  result.score = 0.0;
  result.candidates.clear();
  result.valid_points = 0;
  result.segments = 0;
  const auto fail = [&result](EdgeStatus status, std::string why) {
    result.status = status;
    result.failure_message = std::move(why);
  };
  std::string why = ValidateEdgeSettings(settings);
  if (!why.empty()) return fail(EdgeStatus::kInvalidSettings, "EdgeSettings: " + why);
  why = ValidateEdgeModel(model);
  if (!why.empty()) return fail(EdgeStatus::kInvalidModel, "EdgeModel: " + why);
  if (!ValidProfile(profile, &why)) return fail(EdgeStatus::kInvalidInput, why);
  EdgeScratch& w = workspace.scratch();
  Compact(profile, 0, profile.size() - 1, -std::numeric_limits<double>::infinity(),
          std::numeric_limits<double>::infinity(), w);
  result.valid_points = static_cast<int>(w.y.size());
  if (result.valid_points < kMinValidPoints) {
    return fail(EdgeStatus::kInvalidInput, "the profile has " + Str(result.valid_points) +
                                               " valid points, at least " + Str(kMinValidPoints) +
                                               " are needed");
  }
  SegmentProfile(settings, w);
  result.segments = static_cast<int>(w.merged.size());
  const Chain chain = ChainOf(model);
  w.found.clear();
  Search(chain, settings, w);
  std::sort(w.found.begin(), w.found.end(),
            [](const EdgeCandidate& a, const EdgeCandidate& b) { return a.score > b.score; });
  result.candidates.assign(w.found.begin(), w.found.end());
  const EdgeCandidate* best = nullptr;
  int close = 0;
  for (const EdgeCandidate& cand : result.candidates) {
    if (!cand.in_range) continue;
    if (best == nullptr) {
      best = &cand;
      close = 1;
    } else if (cand.score >= settings.ambiguity_ratio * best->score) {
      ++close;
    }
  }
  if (best == nullptr) {
    if (!result.candidates.empty()) {
      const EdgeCandidate& c0 = result.candidates.front();
      return fail(EdgeStatus::kOutOfRange, Str(result.candidates.size()) +
                                               " candidate(s), none in the search window; " +
                                               "the best at (" + Str(c0.point_mm.x()) + ", " +
                                               Str(c0.point_mm.y()) + ") mm");
    }
    return fail(EdgeStatus::kNotFound, "no " + std::string(ToString(model.type)) +
                                           " matches the profile (" + Str(result.segments) +
                                           " segments, " + Str(result.valid_points) +
                                           " valid points)");
  }
  result.point_mm = best->point_mm;
  result.orientation_rad = best->orientation_rad;
  result.score = best->score;
  if (close > 1) {
    return fail(EdgeStatus::kAmbiguous, Str(close) + " candidates score within " +
                                            Str(settings.ambiguity_ratio) + " of the best (" +
                                            Str(best->score) + ")");
  }
  result.status = EdgeStatus::kOk;
}

EdgeLocateResult LocateEdge(const EdgeModel& model, const Profile& profile,
                            const EdgeSettings& settings) {
  EdgeWorkspace workspace;
  EdgeLocateResult result;
  LocateEdge(model, profile, settings, workspace, result);
  return result;
}

namespace {

// The fillet's radius from the arc's points between the refined faces: Gauss-Newton on the
// distance d of the centre from the vertex along the inner bisector (r = d cos(turn / 2)), with
// Tukey weights at the faces' noise.
double FitRadius(const EdgeSettings& s, const Geometry& g, double radius0, const EdgeScratch& w) {
  const double turn = g.turn[0];
  const double sgn = turn > 0.0 ? 1.0 : -1.0;
  const double ch = std::cos(0.5 * std::abs(turn));
  const double sh = std::sin(0.5 * std::abs(turn));
  const Vector2d nb = (SensorNormal(g.lines[0].d) + SensorNormal(g.lines[1].d)).normalized();
  const Vector2d v = g.v[0];
  double d = radius0 / ch;
  const double sigma = std::max(std::max(g.fits[0].sigma, g.fits[1].sigma), s.min_noise_sigma_mm);
  const double cut = s.tukey_c * sigma * 2.0;
  const int n = static_cast<int>(w.y.size());
  const int i0 = std::max(0, g.seg_b[0] - 200), i1 = std::min(n - 1, g.seg_a[1] + 200);
  for (int it = 0; it < 20; ++it) {
    const Vector2d c = v - sgn * d * nb;
    const double r = d * ch, tl = d * sh;
    double jtj = 0.0, jte = 0.0;
    for (int i = i0; i <= i1; ++i) {
      const Vector2d q = P(w, i);
      if ((v - q).dot(g.lines[0].d) > tl || (q - v).dot(g.lines[1].d) > tl) continue;
      const Vector2d e = q - c;
      const double len = e.norm();
      if (len < 1e-9) continue;
      const double res = len - r;
      // The first iterations take everything near the arc; then Tukey at the noise.
      const double lim = it < 3 ? 1.0 : cut;
      if (std::abs(res) > lim) continue;
      const double u = res / lim;
      const double wt = it < 3 ? 1.0 : (1 - u * u) * (1 - u * u);
      const double jac = e.dot(sgn * nb) / len - ch;
      jtj += wt * jac * jac;
      jte += wt * jac * res;
    }
    if (jtj <= 0.0) return 0.0;
    const double step = -jte / jtj;
    d += step;
    if (!(d > 0.0)) return 0.0;
    if (std::abs(step) < 1e-7) break;
  }
  return d * ch;
}

}  // namespace

EdgeLearnResult LearnEdgeModel(const Profile& sample, const ProfileRegion& region, EdgeType type,
                               const EdgeSettings& settings) {
  EdgeLearnResult result;
  const auto fail = [&result](EdgeStatus status, std::string why) {
    result.status = status;
    result.failure_message = std::move(why);
    return result;
  };
  const int k = FaceCount(type);
  if (k == 0) {
    return fail(EdgeStatus::kInvalidInput, "unknown edge type " + Str(static_cast<int>(type)));
  }
  std::string why = ValidateEdgeSettings(settings);
  if (!why.empty()) return fail(EdgeStatus::kInvalidSettings, "EdgeSettings: " + why);
  if (!ValidProfile(sample, &why)) return fail(EdgeStatus::kInvalidInput, why);
  std::size_t first = 0, last = sample.size() - 1;
  double y_min = -std::numeric_limits<double>::infinity();
  double y_max = std::numeric_limits<double>::infinity();
  if (region.by_index) {
    if (region.first_index > region.last_index || region.last_index >= sample.size()) {
      return fail(EdgeStatus::kInvalidInput,
                  "region index range [" + Str(region.first_index) + ", " + Str(region.last_index) +
                      "] is not inside the profile's " + Str(sample.size()) + " points");
    }
    first = region.first_index;
    last = region.last_index;
  } else {
    if (!(region.y_min_mm < region.y_max_mm)) {
      return fail(EdgeStatus::kInvalidInput, "region y range [" + Str(region.y_min_mm) + ", " +
                                                 Str(region.y_max_mm) + "] mm is empty");
    }
    y_min = region.y_min_mm;
    y_max = region.y_max_mm;
  }
  EdgeWorkspace workspace;
  EdgeScratch& w = workspace.scratch();
  Compact(sample, first, last, y_min, y_max, w);
  if (static_cast<int>(w.y.size()) < kMinValidPoints) {
    return fail(EdgeStatus::kInvalidInput, "the region has " + Str(w.y.size()) +
                                               " valid points, at least " + Str(kMinValidPoints) +
                                               " are needed");
  }
  SegmentProfile(settings, w);
  const int m = static_cast<int>(w.significant.size());
  if (m < k) {
    return fail(EdgeStatus::kNotFound, "the region shows " + Str(m) + " face(s), a " +
                                           std::string(ToString(type)) + " needs " + Str(k));
  }
  // The outer faces are the first and last segments; the inner ones the longest between.
  int faces[kMaxFaces];
  faces[0] = w.significant.front();
  faces[k - 1] = w.significant.back();
  if (k > 2) {
    std::vector<int> middle(w.significant.begin() + 1, w.significant.end() - 1);
    std::stable_sort(middle.begin(), middle.end(), [&w](int a, int b) {
      return w.merged[static_cast<std::size_t>(a)].length >
             w.merged[static_cast<std::size_t>(b)].length;
    });
    middle.resize(static_cast<std::size_t>(k - 2));
    std::sort(middle.begin(), middle.end());
    for (int i = 0; i < k - 2; ++i) faces[i + 1] = middle[static_cast<std::size_t>(i)];
  }
  Chain chain;
  chain.k = k;
  chain.min_outer = settings.min_outer_length_mm;
  chain.check_lengths = false;
  chain.check_turns = false;
  for (int v = 0; v + 1 < k; ++v) {
    chain.turn[static_cast<std::size_t>(v)] =
        Turn(w.merged[static_cast<std::size_t>(faces[v])].t,
             w.merged[static_cast<std::size_t>(faces[v + 1])].t);
  }
  int convex = 0, convex_vertex = -1;
  for (int v = 0; v + 1 < k; ++v) {
    if (chain.turn[static_cast<std::size_t>(v)] > 0.0) {
      ++convex;
      convex_vertex = v;
    }
  }
  switch (type) {
    case EdgeType::kCorner:
    case EdgeType::kFillet:
      chain.feature_vertex = 0;
      break;
    case EdgeType::kStep:
    case EdgeType::kLap:
      if (convex != 1) {
        return fail(EdgeStatus::kNotFound, "a " + std::string(ToString(type)) +
                                               " has one convex and one concave vertex; the "
                                               "region has " +
                                               Str(convex) + " convex");
      }
      chain.feature_vertex = convex_vertex;
      chain.upper_face = convex_vertex == 0 ? 0 : 2;
      break;
    case EdgeType::kGroove:
      if (!(chain.turn[0] > 0.0 && chain.turn[1] < 0.0 && chain.turn[2] > 0.0)) {
        return fail(EdgeStatus::kNotFound,
                    "a groove turns convex, concave, convex; the region turns " +
                        Str(RadToDeg(chain.turn[0])) + ", " + Str(RadToDeg(chain.turn[1])) + ", " +
                        Str(RadToDeg(chain.turn[2])) + " degrees");
      }
      chain.feature_vertex = 1;
      chain.top_faces = true;
      break;
  }
  if (type == EdgeType::kFillet) {
    // The gap between the faces is about the arc's chord.
    const double chord = (w.merged[static_cast<std::size_t>(faces[1])].p0 -
                          w.merged[static_cast<std::size_t>(faces[0])].p1)
                             .norm();
    chain.radius = std::max(0.1, chord / (2.0 * std::sin(0.5 * std::abs(chain.turn[0]))));
  }
  Geometry g;
  const int passes = type == EdgeType::kFillet ? 3 : 1;
  for (int pass = 0; pass < passes; ++pass) {
    if (!Refine(chain, settings, faces, w, &g)) {
      return fail(EdgeStatus::kNotFound, "the faces of the region could not be fitted");
    }
    for (int v = 0; v + 1 < k; ++v) {
      chain.turn[static_cast<std::size_t>(v)] = g.turn[static_cast<std::size_t>(v)];
    }
    if (type == EdgeType::kFillet) {
      const double r = FitRadius(settings, g, chain.radius, w);
      if (!(r > 0.0)) return fail(EdgeStatus::kNotFound, "no arc between the fillet's faces");
      chain.radius = r;
    }
  }
  for (int f = 1; f + 1 < k; ++f) {
    const std::size_t sf = static_cast<std::size_t>(f);
    chain.inner[sf - 1] = (g.v[sf] - g.v[sf - 1]).dot(g.lines[sf].d);
  }
  EdgeModel& model = result.model;
  model.type = type;
  model.num_faces = k;
  model.feature_vertex = chain.feature_vertex;
  model.turn_rad = chain.turn;
  model.inner_length_mm = chain.inner;
  model.min_outer_length_mm = settings.min_outer_length_mm;
  model.fillet_radius_mm = chain.radius;
  if (type == EdgeType::kStep || type == EdgeType::kLap) {
    model.height_mm = std::abs(Cross(g.lines[0].d, g.v[1] - g.v[0]));
  } else if (type == EdgeType::kGroove) {
    const Vector2d top = g.v[2] - g.v[0];
    model.width_mm = top.norm();
    model.height_mm = std::abs(Cross(top / top.norm(), g.v[1] - g.v[0]));
  }
  why = ValidateEdgeModel(model);
  if (!why.empty()) return fail(EdgeStatus::kNotFound, "the region's shape: " + why);
  // The sample must pass its own model's checks.
  chain.check_lengths = true;
  chain.check_turns = true;
  EdgeCandidate cand;
  if (!Score(chain, settings, g, w, &cand)) {
    return fail(EdgeStatus::kNotFound, "the region's points do not fit a " +
                                           std::string(ToString(type)) +
                                           " (a vertex or a face is not seen well enough)");
  }
  model.sample_point_mm = cand.point_mm;
  model.sample_orientation_rad = cand.orientation_rad;
  model.sample_noise_mm = cand.noise_sigma_mm;
  result.status = EdgeStatus::kOk;
  return result;
}

}  // namespace cellsrv::teaching
