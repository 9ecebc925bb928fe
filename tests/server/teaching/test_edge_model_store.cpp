// The stored forms: an edge model as JSON and a sample profile as a blob, both exact, and
// malformed input refused with the reason.

#include <cmath>
#include <limits>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cellsrv/teaching/edge_model_store.h"

namespace cellsrv::teaching {
namespace {

using ::testing::HasSubstr;

EdgeModel Groove() {
  EdgeModel m;
  m.type = EdgeType::kGroove;
  m.num_faces = 4;
  m.feature_vertex = 1;
  m.turn_rad = {0.7853981633974483, -1.5707963267948966, 0.7853981633974483};
  m.inner_length_mm = {5.656854249492381, 5.656854249492381};
  m.min_outer_length_mm = 2.0;
  m.height_mm = 4.0000000000000009;
  m.width_mm = 8.0;
  m.sample_point_mm = Eigen::Vector2d(0.1 + 0.2, -105.25);
  m.sample_orientation_rad = 1e-17;
  m.sample_noise_mm = 0.0301;
  return m;
}

TEST(EdgeModelStore, JsonKeepsEveryValueExactly) {
  const EdgeModel m = Groove();
  ASSERT_EQ(ValidateEdgeModel(m), "");
  const std::string json = EdgeModelToJson(m);
  EXPECT_THAT(json, HasSubstr("\"type\":\"groove\""));
  const EdgeModelParseResult back = EdgeModelFromJson(json);
  ASSERT_TRUE(back.ok()) << back.failure_message;
  const EdgeModel& b = back.model;
  EXPECT_EQ(b.type, m.type);
  EXPECT_EQ(b.num_faces, m.num_faces);
  EXPECT_EQ(b.feature_vertex, m.feature_vertex);
  EXPECT_EQ(b.turn_rad, m.turn_rad);
  EXPECT_EQ(b.inner_length_mm, m.inner_length_mm);
  EXPECT_EQ(b.height_mm, m.height_mm);
  EXPECT_EQ(b.width_mm, m.width_mm);
  EXPECT_EQ(b.sample_point_mm, m.sample_point_mm);
  EXPECT_EQ(b.sample_orientation_rad, m.sample_orientation_rad);
  EXPECT_EQ(b.sample_noise_mm, m.sample_noise_mm);
  EXPECT_EQ(EdgeModelToJson(b), json);
}

TEST(EdgeModelStore, MalformedJsonIsRefusedWithTheKey) {
  const std::string json = EdgeModelToJson(Groove());
  EXPECT_EQ(EdgeModelFromJson("").status, EdgeStatus::kInvalidModel);
  EXPECT_EQ(EdgeModelFromJson("[1, 2]").status, EdgeStatus::kInvalidModel);
  std::string no_type = json;
  no_type.replace(no_type.find("\"groove\""), 8, "\"gear\"");
  EXPECT_THAT(EdgeModelFromJson(no_type).failure_message, HasSubstr("unknown \"type\" \"gear\""));
  std::string bad_height = json;
  const auto at = bad_height.find("\"height_mm\":");
  bad_height.replace(at, std::string("\"height_mm\":").size(), "\"height_mm\":\"x\",\"h\":");
  EXPECT_THAT(EdgeModelFromJson(bad_height).failure_message, HasSubstr("\"height_mm\""));
  // An inconsistent model (a groove with two faces) is refused by ValidateEdgeModel.
  std::string two_faces = json;
  two_faces.replace(two_faces.find("\"num_faces\":4"), 13, "\"num_faces\":2");
  const EdgeModelParseResult r = EdgeModelFromJson(two_faces);
  EXPECT_EQ(r.status, EdgeStatus::kInvalidModel);
  EXPECT_FALSE(r.failure_message.empty());
}

TEST(EdgeModelStore, ProfileBlobIsExactWithNaNForInvalidPoints) {
  Profile p;
  p.sequence = std::numeric_limits<std::uint64_t>::max();
  p.exposure_start = CellTime(CellDuration(-5));
  p.exposure_end = CellTime(CellDuration(std::numeric_limits<std::int64_t>::max()));
  for (int i = 0; i < 5; ++i) {
    const bool valid = i != 2;
    const double nan = std::numeric_limits<double>::quiet_NaN();
    p.points_mm.emplace_back(valid ? 0.1 * i - 3.3 : nan, valid ? 100.0 + 1e-9 * i : nan);
    p.valid.push_back(valid ? 1 : 0);
    p.intensity.push_back(valid ? 0.25f * static_cast<float>(i) : 0.0f);
  }
  const auto blob = SerializeProfile(p);
  const Profile b = DeserializeProfile(blob);
  EXPECT_EQ(b.sequence, p.sequence);
  EXPECT_EQ(b.exposure_start, p.exposure_start);
  EXPECT_EQ(b.exposure_end, p.exposure_end);
  ASSERT_EQ(b.size(), p.size());
  for (std::size_t i = 0; i < p.size(); ++i) {
    EXPECT_EQ(b.valid[i], p.valid[i]);
    EXPECT_EQ(b.intensity[i], p.intensity[i]);
    if (p.valid[i]) {
      EXPECT_EQ(b.points_mm[i], p.points_mm[i]);
    } else {
      EXPECT_TRUE(std::isnan(b.points_mm[i].x()) && std::isnan(b.points_mm[i].y()));
    }
  }
  EXPECT_EQ(SerializeProfile(b), blob);
}

TEST(EdgeModelStore, MalformedProfileBlobsThrow) {
  Profile p;
  p.points_mm = {Eigen::Vector2d(1.0, 2.0)};
  p.valid = {1};
  p.intensity = {0.5f};
  auto blob = SerializeProfile(p);
  EXPECT_THROW(DeserializeProfile(std::span(blob).first(10)), std::invalid_argument);
  auto truncated = blob;
  truncated.pop_back();
  EXPECT_THROW(DeserializeProfile(truncated), std::invalid_argument);
  auto magic = blob;
  magic[0] = 'X';
  EXPECT_THROW(DeserializeProfile(magic), std::invalid_argument);
  auto version = blob;
  version[4] = 9;
  EXPECT_THROW(DeserializeProfile(version), std::invalid_argument);
  p.valid.clear();
  EXPECT_THROW(SerializeProfile(p), std::invalid_argument);
}

}  // namespace
}  // namespace cellsrv::teaching
