// Organised scans of key areas: normals from the organised neighbours, the stored binary form,
// and the PLY and PCD written for other tools.

#include <cmath>
#include <cstring>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "cellsrv/localisation/scan_cloud.h"

namespace cellsrv::localisation {
namespace {

const double kNaN = std::numeric_limits<double>::quiet_NaN();

// A scan of a tilted plane z = 0.1 x + 0.2 y seen from 150 mm above, with a 3 mm step up for
// x > 10 and a few invalid points; rows along y at 0.2 mm, points along x at 0.1 mm. Placed far
// from the base origin, as key areas are.
ScanCloud TiltedStep() {
  ScanCloud s;
  s.key_area = "area-1";
  s.width = 200;
  s.height = 60;
  const Eigen::Vector3d offset(412.0, -233.0, 57.0);
  for (int r = 0; r < s.height; ++r) {
    const double y = 0.2 * r;
    s.origins.push_back(offset + Eigen::Vector3d(10.0, y, 150.0));
    for (int c = 0; c < s.width; ++c) {
      const double x = 0.1 * c;
      const double z = 0.1 * x + 0.2 * y + (x > 10.0 ? 3.0 : 0.0);
      const bool dropout = (r == 7 && c > 40 && c < 44) || (c == 150 && r % 9 == 0);
      s.points.push_back(dropout ? Eigen::Vector3d::Constant(kNaN)
                                 : Eigen::Vector3d(offset + Eigen::Vector3d(x, y, z)));
    }
  }
  return s;
}

TEST(ScanCloud, NormalsFollowTheSurfaceTowardTheLaserAndDoNotMixAcrossAStep) {
  const ScanCloud scan = TiltedStep();
  std::vector<std::uint32_t> indices;
  const OrientedCloud oriented = OrganisedNormals(scan, {}, &indices);
  ASSERT_EQ(oriented.points.size(), indices.size());
  EXPECT_GT(oriented.points.size(), scan.ValidCount() * 95 / 100);
  EXPECT_LE(oriented.points.size(), scan.ValidCount());
  const Eigen::Vector3d expected = Eigen::Vector3d(-0.1, -0.2, 1.0).normalized();  // up, to it
  double worst = 0.0;
  for (std::size_t i = 0; i < oriented.points.size(); ++i) {
    EXPECT_EQ(oriented.points[i], scan.points[indices[i]]);
    worst = std::max(worst, std::acos(std::min(1.0, oriented.normals[i].dot(expected))));
  }
  // Every normal, those next to the step and the dropouts included, is the plane's.
  EXPECT_LT(worst, 1e-6);
}

TEST(ScanCloud, TheBoundaryIsTheScansEdgesTheDropoutsAndTheStep) {
  const ScanCloud scan = TiltedStep();
  std::vector<std::uint32_t> indices;
  const OrientedCloud oriented = OrganisedNormals(scan, {}, &indices);
  ASSERT_EQ(oriented.boundary.size(), oriented.points.size());
  for (std::size_t i = 0; i < indices.size(); ++i) {
    const int r = static_cast<int>(indices[i]) / scan.width;
    const int c = static_cast<int>(indices[i]) % scan.width;
    const bool edge = r < 3 || r >= scan.height - 3 || c < 3 || c >= scan.width - 3;
    // Column 100 is the last before the 3 mm step, 101 the first after it: each has a side
    // without a neighbour of its surface. The 3 missing points of row 7 (41 to 43) leave 40 and
    // 44 without one side; the single missing points of column 150 leave every side a neighbour.
    const bool expected = edge || c == 100 || c == 101 || (r == 7 && (c == 40 || c == 44));
    EXPECT_EQ(oriented.boundary[i], expected ? 1 : 0) << "row " << r << " column " << c;
  }
}

TEST(ScanCloud, TheStoredFormRoundTripsToASmallFractionOfAMicrometre) {
  ScanCloud empty;
  empty.key_area = "area-2";
  const std::vector<ScanCloud> scans{TiltedStep(), empty};
  const std::vector<std::uint8_t> blob = EncodeScans(scans);
  // 12 bytes a point: half of what doubles would take.
  EXPECT_LT(blob.size(), 12 * scans[0].points.size() + std::size_t{12 * 60 + 200});
  const std::vector<ScanCloud> back = DecodeScans(blob);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].key_area, "area-1");
  EXPECT_EQ(back[0].width, 200);
  EXPECT_EQ(back[0].height, 60);
  EXPECT_EQ(back[1].key_area, "area-2");
  EXPECT_EQ(back[1].points.size(), 0u);
  double worst = 0.0;
  for (std::size_t i = 0; i < scans[0].points.size(); ++i) {
    const Eigen::Vector3d& a = scans[0].points[i];
    const Eigen::Vector3d& b = back[0].points[i];
    ASSERT_EQ(std::isnan(a.x()), std::isnan(b.x())) << i;
    if (!std::isnan(a.x())) worst = std::max(worst, (a - b).norm());
  }
  for (int r = 0; r < 60; ++r) {
    worst = std::max(worst, (scans[0].origins[static_cast<std::size_t>(r)] -
                             back[0].origins[static_cast<std::size_t>(r)])
                                .norm());
  }
  EXPECT_LT(worst, 2e-5);  // mm
}

TEST(ScanCloud, ABadBlobIsRefusedNamingWhatIsWrong) {
  const std::vector<std::uint8_t> blob = EncodeScans({TiltedStep()});
  const auto message = [](const std::vector<std::uint8_t>& b) -> std::string {
    try {
      DecodeScans(b);
    } catch (const ScanCloudError& e) {
      return e.what();
    }
    return "";
  };
  std::vector<std::uint8_t> truncated(blob.begin(), blob.end() - 5);
  EXPECT_NE(message(truncated).find("truncated"), std::string::npos) << message(truncated);
  std::vector<std::uint8_t> magic = blob;
  magic[0] = 'X';
  EXPECT_NE(message(magic).find("CSCN"), std::string::npos);
  std::vector<std::uint8_t> version = blob;
  version[4] = 9;
  EXPECT_NE(message(version).find("version 9"), std::string::npos);
  std::vector<std::uint8_t> trailing = blob;
  trailing.push_back(0);
  EXPECT_NE(message(trailing).find("1 bytes after"), std::string::npos);
  // A corrupt height claiming 2^20 rows: refused before anything is allocated for them.
  std::vector<std::uint8_t> huge = blob;
  const std::size_t height_at = 4 + 4 + 4 + 1 + 6 + 4;
  const std::uint32_t height = 1u << 20;
  std::memcpy(huge.data() + height_at, &height, 4);
  EXPECT_NE(message(huge).find("of 200 x 1048576 points"), std::string::npos) << message(huge);
  EXPECT_EQ(message({}).find("truncated") != std::string::npos, true);
}

TEST(ScanCloud, AnInconsistentScanIsRefusedNamingTheField) {
  ScanCloud s = TiltedStep();
  s.origins.pop_back();
  EXPECT_THROW(EncodeScans({s}), ScanCloudError);
  s = TiltedStep();
  s.points.pop_back();
  try {
    CheckScanCloud(s);
    ADD_FAILURE() << "accepted";
  } catch (const ScanCloudError& e) {
    EXPECT_NE(std::string(e.what()).find("width x height is 200 x 60"), std::string::npos);
  }
  s = TiltedStep();
  s.points[3].y() = kNaN;  // half NaN
  EXPECT_THROW(CheckScanCloud(s), ScanCloudError);
  s = TiltedStep();
  s.key_area = std::string(256, 'a');
  EXPECT_THROW(CheckScanCloud(s), ScanCloudError);
}

// The header's value of `key` ("WIDTH 200" -> "200").
std::string HeaderValue(const std::string& text, const std::string& key) {
  const std::size_t at = text.find("\n" + key + " ");
  if (at == std::string::npos) return "";
  const std::size_t from = at + key.size() + 2;
  return text.substr(from, text.find('\n', from) - from);
}

TEST(ScanCloud, PlyAndPcdHoldThePointsAndNormals) {
  const ScanCloud scan = TiltedStep();
  const OrientedCloud oriented = OrganisedNormals(scan);

  const std::string ply = ToPly(scan);
  ASSERT_EQ(ply.rfind("ply\nformat binary_little_endian 1.0\n", 0), 0u);
  const std::size_t ply_body = ply.find("end_header\n") + 11;
  EXPECT_EQ(std::stoul(HeaderValue(ply, "element vertex")), oriented.points.size());
  ASSERT_EQ(ply.size() - ply_body, 24 * oriented.points.size());
  float first[6];
  std::memcpy(first, ply.data() + ply_body, sizeof(first));
  for (int k = 0; k < 3; ++k) {
    EXPECT_NEAR(first[k], oriented.points[0](k), 1e-4);
    EXPECT_NEAR(first[3 + k], oriented.normals[0](k), 1e-6);
  }

  const std::string pcd = ToPcd(scan);
  EXPECT_EQ(HeaderValue(pcd, "WIDTH"), "200");
  EXPECT_EQ(HeaderValue(pcd, "HEIGHT"), "60");
  EXPECT_EQ(HeaderValue(pcd, "POINTS"), "12000");
  EXPECT_EQ(HeaderValue(pcd, "FIELDS"), "x y z normal_x normal_y normal_z");
  const std::size_t pcd_body = pcd.find("DATA binary\n") + 12;
  ASSERT_EQ(pcd.size() - pcd_body, 24u * 12000u);
  // Row 7, column 42 is a dropout: NaN in the organised PCD.
  float dropout[6];
  std::memcpy(dropout, pcd.data() + pcd_body + std::size_t{24} * (7 * 200 + 42), sizeof(dropout));
  EXPECT_TRUE(std::isnan(dropout[0]));
  EXPECT_TRUE(std::isnan(dropout[3]));
}

}  // namespace
}  // namespace cellsrv::localisation
