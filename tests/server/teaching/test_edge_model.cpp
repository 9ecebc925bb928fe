// Edge models on synthetic laser profiles with known ground truth: a sensor at the origin casts
// 1,280 rays over a 50 mm wide field at 100 mm standoff into a 2D part (lines and arcs, with
// occlusion), 0.03 mm Gaussian noise along the ray, 1% spikes (0.5 to 5 mm along the ray) and
// 5% dropouts; the feature at a random pose (shifts of 5 mm, rotations of 20 degrees). Every
// generator is seeded. The acceptance figures are issue 10's: 0.01 mm RMS on the feature point
// over 1,000 profiles per type, 0.2 degree on the orientation, "not found" without the feature.
// bench_edge_locate.cpp generates the same profiles (keep the two in step).

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/drivers/units.h"
#include "cellsrv/teaching/edge_model.h"
#include "cellsrv/teaching/edge_model_store.h"

namespace cellsrv::teaching {
namespace {

using Eigen::Vector2d;
using ::testing::HasSubstr;

constexpr int kColumns = 1280;
constexpr double kFieldMm = 50.0;
constexpr double kStandoffMm = 100.0;
constexpr double kOuterMm = 40.0;  // outer faces reach out of the field

double Cross(const Vector2d& a, const Vector2d& b) { return a.x() * b.y() - a.y() * b.x(); }

// A part's surface in the laser plane: segments and arcs (less than 180 degrees, from a to b).
struct Part {
  struct Seg {
    Vector2d p0, p1;
  };
  struct Arc {
    Vector2d centre, a, b;  // a, b: the arc's ends
    double radius;
  };
  std::vector<Seg> segs;
  std::vector<Arc> arcs;
  Vector2d feature = Vector2d::Zero();
  double orientation = 0.0;

  void Polyline(const std::vector<Vector2d>& p) {
    for (std::size_t i = 0; i + 1 < p.size(); ++i) segs.push_back({p[i], p[i + 1]});
  }
  Part Moved(double angle, const Vector2d& shift) const {
    const Eigen::Rotation2Dd r(angle);
    const auto m = [&](const Vector2d& p) -> Vector2d { return r * p + shift; };
    Part out;
    for (const Seg& s : segs) out.segs.push_back({m(s.p0), m(s.p1)});
    for (const Arc& a : arcs) out.arcs.push_back({m(a.centre), m(a.a), m(a.b), a.radius});
    out.feature = m(feature);
    out.orientation = orientation + angle;
    return out;
  }
  // Range along the unit ray d from the origin; infinity if nothing is hit.
  double Cast(const Vector2d& d) const {
    double best = std::numeric_limits<double>::infinity();
    for (const Seg& s : segs) {
      const Vector2d e = s.p1 - s.p0;
      const double den = Cross(d, e);
      if (std::abs(den) < 1e-12) continue;
      const double t = Cross(s.p0, e) / den;
      const double u = Cross(s.p0, d) / den;
      if (t > 0.0 && u >= 0.0 && u <= 1.0) best = std::min(best, t);
    }
    for (const Arc& a : arcs) {
      const double b = d.dot(a.centre);
      const double disc = b * b - a.centre.squaredNorm() + a.radius * a.radius;
      if (disc < 0.0) continue;
      for (const double t : {b - std::sqrt(disc), b + std::sqrt(disc)}) {
        const Vector2d q = t * d - a.centre;
        const Vector2d va = a.a - a.centre, vb = a.b - a.centre;
        const double ab = Cross(va, vb);
        if (t > 0.0 && Cross(va, q) * ab >= 0.0 && Cross(q, vb) * ab >= 0.0) {
          best = std::min(best, t);
        }
      }
    }
    return best;
  }
};

// The shapes, feature at the origin, +z away from the sensor.
Part Corner(double angle_deg, bool convex) {
  const double a = 0.5 * (kPi - DegToRad(angle_deg));
  const double s = convex ? 1.0 : -1.0;
  Part p;
  p.Polyline({Vector2d(-kOuterMm * std::cos(a), s * kOuterMm * std::sin(a)), Vector2d(0, 0),
              Vector2d(kOuterMm * std::cos(a), s * kOuterMm * std::sin(a))});
  return p;
}

Part Fillet(double angle_deg, double radius, bool convex) {
  const double beta = DegToRad(angle_deg);
  const double a = 0.5 * (kPi - beta);
  const double s = convex ? 1.0 : -1.0;
  const Vector2d v(0.0, -s * (radius / std::sin(0.5 * beta) - radius));
  const Vector2d dl(-std::cos(a), s * std::sin(a)), dr(std::cos(a), s * std::sin(a));
  const double tl = radius / std::tan(0.5 * beta);
  Part p;
  p.segs.push_back({v + kOuterMm * dl, v + tl * dl});
  p.segs.push_back({v + tl * dr, v + kOuterMm * dr});
  p.arcs.push_back(
      {v + Vector2d(0.0, s * radius / std::sin(0.5 * beta)), v + tl * dl, v + tl * dr, radius});
  return p;
}

Part Step(double height, double wall_deg) {
  const double run = height / std::tan(DegToRad(wall_deg));
  Part p;
  p.Polyline({Vector2d(-kOuterMm, 0), Vector2d(0, 0), Vector2d(run, height),
              Vector2d(run + kOuterMm, height)});
  (void)wall_deg;  // the orientation is the upper face's normal
  return p;
}

Part Groove(double angle_deg, double depth) {
  const double half = depth * std::tan(0.5 * DegToRad(angle_deg));
  Part p;
  p.Polyline({Vector2d(-kOuterMm, -depth), Vector2d(-half, -depth), Vector2d(0, 0),
              Vector2d(half, -depth), Vector2d(kOuterMm, -depth)});
  return p;
}

// A lap joint seen from the side the top plate's edge faces, tilted so that the edge is seen.
Part Lap(double thickness, double tilt_deg) {
  Part p;
  p.Polyline({Vector2d(-kOuterMm, 0), Vector2d(0, 0), Vector2d(0, thickness),
              Vector2d(kOuterMm, thickness)});
  return p.Moved(DegToRad(tilt_deg), Vector2d::Zero());
}

Part Plane() {
  Part p;
  p.Polyline({Vector2d(-kOuterMm, 0), Vector2d(kOuterMm, 0)});
  return p;
}

struct Defects {
  double noise_mm = 0.03;
  double spike_fraction = 0.01;
  double dropout_fraction = 0.05;
};

Profile Scan(const Part& part, std::uint64_t seed, const Defects& defects = {}) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, defects.noise_mm);
  Profile p;
  p.points_mm.resize(kColumns);
  p.valid.resize(kColumns);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (int c = 0; c < kColumns; ++c) {
    const double y = ((c + 0.5) / kColumns - 0.5) * kFieldMm;
    const Vector2d d = Vector2d(y, kStandoffMm).normalized();
    double t = part.Cast(d);
    const double roll = unit(rng);
    const double n = noise(rng);
    const double spike = (unit(rng) < 0.5 ? -1.0 : 1.0) * (0.5 + 4.5 * unit(rng));
    if (!std::isfinite(t) || roll < defects.dropout_fraction) {
      p.points_mm[static_cast<std::size_t>(c)] = Vector2d(nan, nan);
      p.valid[static_cast<std::size_t>(c)] = 0;
      continue;
    }
    t += n;
    if (roll < defects.dropout_fraction + defects.spike_fraction) t += spike;
    p.points_mm[static_cast<std::size_t>(c)] = t * d;
    p.valid[static_cast<std::size_t>(c)] = 1;
  }
  return p;
}

const Vector2d kCentre(0.0, kStandoffMm);

EdgeModel Learn(const Part& part, EdgeType type, std::uint64_t seed) {
  const Profile sample = Scan(part.Moved(0.0, kCentre), seed);
  const EdgeLearnResult learned =
      LearnEdgeModel(sample, ProfileRegion::YRange(-12.0, 12.0), type, {});
  EXPECT_TRUE(learned.ok()) << learned.failure_message;
  return learned.model;
}

struct Case {
  const char* name;
  Part part;
  EdgeType type;
};

std::vector<Case> Cases() {
  return {{"corner_convex", Corner(100.0, true), EdgeType::kCorner},
          {"corner_concave", Corner(100.0, false), EdgeType::kCorner},
          {"fillet", Fillet(90.0, 2.0, true), EdgeType::kFillet},
          {"fillet_concave", Fillet(90.0, 3.0, false), EdgeType::kFillet},
          {"step", Step(3.0, 60.0), EdgeType::kStep},
          {"groove", Groove(90.0, 4.0), EdgeType::kGroove},
          {"lap", Lap(3.0, -35.0), EdgeType::kLap}};
}

struct Pose {
  double angle;
  Vector2d shift;
};

Pose RandomPose(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> angle(-DegToRad(20.0), DegToRad(20.0));
  std::uniform_real_distribution<double> shift(-5.0, 5.0);
  const double a = angle(rng);
  const double y = shift(rng);
  const double z = shift(rng);
  return {a, kCentre + Vector2d(y, z)};
}

TEST(EdgeModel, LearnsTheGeometryOfEveryType) {
  const EdgeModel corner = Learn(Corner(100.0, true), EdgeType::kCorner, 11);
  EXPECT_NEAR(RadToDeg(corner.feature_angle_rad()), 100.0, 0.2);
  EXPECT_TRUE(corner.convex());
  EXPECT_FALSE(Learn(Corner(100.0, false), EdgeType::kCorner, 12).convex());
  const EdgeModel fillet = Learn(Fillet(90.0, 2.0, true), EdgeType::kFillet, 13);
  EXPECT_NEAR(fillet.fillet_radius_mm, 2.0, 0.05);
  EXPECT_NEAR(RadToDeg(fillet.feature_angle_rad()), 90.0, 0.2);
  const EdgeModel step = Learn(Step(3.0, 60.0), EdgeType::kStep, 14);
  EXPECT_NEAR(step.height_mm, 3.0, 0.02);
  EXPECT_EQ(step.feature_vertex, 0);
  const EdgeModel groove = Learn(Groove(90.0, 4.0), EdgeType::kGroove, 15);
  EXPECT_NEAR(RadToDeg(groove.feature_angle_rad()), 90.0, 0.2);
  EXPECT_NEAR(groove.height_mm, 4.0, 0.02);
  EXPECT_NEAR(groove.width_mm, 8.0, 0.03);
  const EdgeModel lap = Learn(Lap(3.0, -35.0), EdgeType::kLap, 16);
  EXPECT_NEAR(lap.height_mm, 3.0, 0.02);
  EXPECT_NEAR(RadToDeg(lap.feature_angle_rad()), 90.0, 0.6);  // a 3 mm edge face
}

TEST(EdgeModel, LocatesEveryTypeWithinTheAcceptanceFigures) {
  constexpr int kProfiles = 1000;
  std::uint64_t seed = 100;
  for (const Case& c : Cases()) {
    const EdgeModel model = Learn(c.part, c.type, ++seed);
    std::mt19937_64 poses(++seed);
    EdgeWorkspace workspace;
    EdgeLocateResult result;
    double ss = 0.0, max_err = 0.0, max_orient = 0.0, ss_orient = 0.0;
    int found = 0, wrong = 0;
    for (int i = 0; i < kProfiles; ++i) {
      const Pose pose = RandomPose(poses);
      const Part moved = c.part.Moved(pose.angle, pose.shift);
      const Profile profile = Scan(moved, seed * 100000 + static_cast<std::uint64_t>(i));
      LocateEdge(model, profile, {}, workspace, result);
      if (!result.ok()) continue;
      ++found;
      const double e = (result.point_mm - moved.feature).norm();
      if (e > 0.1) ++wrong;
      ss += e * e;
      max_err = std::max(max_err, e);
      const double eo = std::abs(result.orientation_rad - moved.orientation);
      max_orient = std::max(max_orient, eo);
      ss_orient += eo * eo;
    }
    const double rms = std::sqrt(ss / std::max(found, 1));
    std::printf(
        "[figure] %-15s found %4d/%d  point RMS %.4f mm  max %.4f mm  orientation RMS %.4f deg "
        " max %.4f deg\n",
        c.name, found, kProfiles, rms, max_err, RadToDeg(std::sqrt(ss_orient / std::max(found, 1))),
        RadToDeg(max_orient));
    EXPECT_GE(found, kProfiles * 995 / 1000) << c.name;
    EXPECT_EQ(wrong, 0) << c.name;
    EXPECT_LE(rms, 0.01) << c.name;
    EXPECT_LE(RadToDeg(max_orient), 0.2) << c.name;
  }
}

// A profile without the feature must not give a point: a plane, and the shapes closest to the
// model that are not it.
TEST(EdgeModel, AProfileWithoutTheFeatureIsNotFound) {
  struct Negative {
    const char* name;
    Part model_part;
    EdgeType type;
    Part scene;
  };
  const std::vector<Negative> negatives = {
      {"corner on plane", Corner(100.0, true), EdgeType::kCorner, Plane()},
      {"corner on fillet", Corner(100.0, true), EdgeType::kCorner, Fillet(100.0, 2.0, true)},
      {"convex corner on concave", Corner(100.0, true), EdgeType::kCorner, Corner(100.0, false)},
      {"fillet on plane", Fillet(90.0, 2.0, true), EdgeType::kFillet, Plane()},
      {"fillet on sharp corner", Fillet(90.0, 2.0, true), EdgeType::kFillet, Corner(90.0, true)},
      {"fillet r2 on fillet r3", Fillet(90.0, 2.0, true), EdgeType::kFillet,
       Fillet(90.0, 3.0, true)},
      {"step on plane", Step(3.0, 60.0), EdgeType::kStep, Plane()},
      {"step on lap", Step(3.0, 60.0), EdgeType::kStep, Lap(3.0, -35.0)},
      {"groove on plane", Groove(90.0, 4.0), EdgeType::kGroove, Plane()},
      {"groove on concave corner", Groove(90.0, 4.0), EdgeType::kGroove, Corner(90.0, false)},
      {"lap on plane", Lap(3.0, -35.0), EdgeType::kLap, Plane()},
      {"lap on step", Lap(3.0, -35.0), EdgeType::kLap, Step(3.0, 60.0)},
  };
  constexpr int kProfiles = 200;
  std::uint64_t seed = 5000;
  for (const Negative& n : negatives) {
    const EdgeModel model = Learn(n.model_part, n.type, ++seed);
    std::mt19937_64 poses(++seed);
    EdgeWorkspace workspace;
    EdgeLocateResult result;
    int not_found = 0;
    for (int i = 0; i < kProfiles; ++i) {
      const Pose pose = RandomPose(poses);
      const Profile profile =
          Scan(n.scene.Moved(pose.angle, pose.shift), seed * 1000 + static_cast<std::uint64_t>(i));
      LocateEdge(model, profile, {}, workspace, result);
      if (result.status == EdgeStatus::kNotFound) ++not_found;
    }
    std::printf("[figure] not found: %-26s %d/%d\n", n.name, not_found, kProfiles);
    EXPECT_EQ(not_found, kProfiles) << n.name;
  }
}

TEST(EdgeModel, TwoSimilarFeaturesAreAmbiguousWithBothCandidates) {
  const EdgeModel model = Learn(Corner(100.0, true), EdgeType::kCorner, 21);
  const double a = DegToRad(40.0);
  Part twin;
  twin.Polyline({Vector2d(-30.0, 22.0 * std::tan(a)), Vector2d(-8.0, 0.0),
                 Vector2d(0.0, 8.0 * std::tan(a)), Vector2d(8.0, 0.0),
                 Vector2d(30.0, 22.0 * std::tan(a))});
  const Profile profile = Scan(twin.Moved(DegToRad(5.0), kCentre), 22);
  const EdgeLocateResult result = LocateEdge(model, profile);
  EXPECT_EQ(result.status, EdgeStatus::kAmbiguous) << result.failure_message;
  ASSERT_EQ(result.candidates.size(), 2u);
  const Eigen::Rotation2Dd r(DegToRad(5.0));
  const Vector2d left = r * Vector2d(-8.0, 0.0) + kCentre, right = r * Vector2d(8.0, 0.0) + kCentre;
  std::vector<Vector2d> got = {result.candidates[0].point_mm, result.candidates[1].point_mm};
  std::sort(got.begin(), got.end(),
            [](const Vector2d& p, const Vector2d& q) { return p.x() < q.x(); });
  EXPECT_LT((got[0] - left).norm(), 0.03);
  EXPECT_LT((got[1] - right).norm(), 0.03);
  EXPECT_THAT(result.failure_message, HasSubstr("2 candidates"));

  // A search window around one of them resolves it; one that holds neither is out of range.
  EdgeSettings window;
  window.search_y_min_mm = 0.0;
  const EdgeLocateResult one = LocateEdge(model, profile, window);
  EXPECT_EQ(one.status, EdgeStatus::kOk) << one.failure_message;
  EXPECT_LT((one.point_mm - right).norm(), 0.03);
  EdgeSettings away;
  away.search_z_min_mm = 200.0;
  const EdgeLocateResult none = LocateEdge(model, profile, away);
  EXPECT_EQ(none.status, EdgeStatus::kOutOfRange) << none.failure_message;
  EXPECT_EQ(none.candidates.size(), 2u);
}

TEST(EdgeModel, PartialOcclusionOfAFaceIsTolerated) {
  const Part part = Fillet(90.0, 2.0, true);
  const EdgeModel model = Learn(part, EdgeType::kFillet, 31);
  const Part moved = part.Moved(DegToRad(10.0), kCentre + Vector2d(1.0, 2.0));
  Profile profile = Scan(moved, 32);
  // A shadow over 6 mm of the left face, 3 mm from the edge, and the right end of the field.
  for (std::size_t i = 0; i < profile.size(); ++i) {
    const double y = ((static_cast<double>(i) + 0.5) / kColumns - 0.5) * kFieldMm;
    if ((y > moved.feature.x() - 9.0 && y < moved.feature.x() - 3.0) || y > 15.0) {
      profile.valid[i] = 0;
      profile.points_mm[i] = Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
    }
  }
  const EdgeLocateResult result = LocateEdge(model, profile);
  ASSERT_TRUE(result.ok()) << result.failure_message;
  EXPECT_LT((result.point_mm - moved.feature).norm(), 0.03);
}

TEST(EdgeModel, BadInputFailsWithAReason) {
  const EdgeModel model = Learn(Corner(100.0, true), EdgeType::kCorner, 41);
  Profile empty;
  EdgeLocateResult r = LocateEdge(model, empty);
  EXPECT_EQ(r.status, EdgeStatus::kInvalidInput);
  EXPECT_THAT(r.failure_message, HasSubstr("empty"));

  Profile invalid = Scan(Corner(100.0, true).Moved(0.0, kCentre), 42);
  std::fill(invalid.valid.begin(), invalid.valid.end(), 0);
  r = LocateEdge(model, invalid);
  EXPECT_EQ(r.status, EdgeStatus::kInvalidInput);
  EXPECT_THAT(r.failure_message, HasSubstr("0 valid points"));

  Profile mismatched = Scan(Corner(100.0, true).Moved(0.0, kCentre), 43);
  mismatched.valid.pop_back();
  EXPECT_EQ(LocateEdge(model, mismatched).status, EdgeStatus::kInvalidInput);

  const Profile good = Scan(Corner(100.0, true).Moved(0.0, kCentre), 44);
  EdgeSettings bad;
  bad.segmentation_stride = 0;
  r = LocateEdge(model, good, bad);
  EXPECT_EQ(r.status, EdgeStatus::kInvalidSettings);
  EXPECT_THAT(r.failure_message, HasSubstr("segmentation_stride = 0"));
  bad = {};
  bad.angle_tolerance_rad = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(LocateEdge(model, good, bad).failure_message, HasSubstr("angle_tolerance_rad"));
  bad = {};
  bad.search_y_min_mm = 10.0;
  bad.search_y_max_mm = -10.0;
  EXPECT_EQ(LocateEdge(model, good, bad).status, EdgeStatus::kInvalidSettings);

  EdgeModel broken = model;
  broken.num_faces = 3;
  r = LocateEdge(broken, good);
  EXPECT_EQ(r.status, EdgeStatus::kInvalidModel);
  EXPECT_THAT(r.failure_message, HasSubstr("num_faces = 3"));

  EXPECT_EQ(LearnEdgeModel(empty, ProfileRegion::YRange(-5, 5), EdgeType::kCorner).status,
            EdgeStatus::kInvalidInput);
  EXPECT_EQ(LearnEdgeModel(good, ProfileRegion::YRange(5, -5), EdgeType::kCorner).status,
            EdgeStatus::kInvalidInput);
  EXPECT_EQ(LearnEdgeModel(good, ProfileRegion::IndexRange(10, 5000), EdgeType::kCorner).status,
            EdgeStatus::kInvalidInput);
  const EdgeLearnResult flat = LearnEdgeModel(Scan(Plane().Moved(0.0, kCentre), 45),
                                              ProfileRegion::YRange(-10, 10), EdgeType::kStep);
  EXPECT_EQ(flat.status, EdgeStatus::kNotFound);
  EXPECT_THAT(flat.failure_message, HasSubstr("needs 3"));
  EXPECT_EQ(LearnEdgeModel(good, ProfileRegion::YRange(-10, 10), static_cast<EdgeType>(9)).status,
            EdgeStatus::kInvalidInput);
}

TEST(EdgeModel, ALearnedModelSurvivesItsStoredFormAndLocatesTheSame) {
  const EdgeModel model = Learn(Fillet(90.0, 2.0, true), EdgeType::kFillet, 51);
  const EdgeModelParseResult back = EdgeModelFromJson(EdgeModelToJson(model));
  ASSERT_TRUE(back.ok()) << back.failure_message;
  EXPECT_EQ(back.model.turn_rad, model.turn_rad);
  EXPECT_EQ(back.model.fillet_radius_mm, model.fillet_radius_mm);
  EXPECT_EQ(back.model.sample_point_mm, model.sample_point_mm);
  EXPECT_EQ(EdgeModelToJson(back.model), EdgeModelToJson(model));
  // A well-formed document of an inconsistent model is refused.
  EdgeModel bad = model;
  bad.fillet_radius_mm = -1.0;
  const EdgeModelParseResult refused = EdgeModelFromJson(EdgeModelToJson(bad));
  EXPECT_EQ(refused.status, EdgeStatus::kInvalidModel);
  EXPECT_THAT(refused.failure_message, HasSubstr("fillet_radius_mm = -1"));
}

}  // namespace
}  // namespace cellsrv::teaching
