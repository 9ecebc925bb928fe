// Mesh files: the same part read from every format scans the same; broken files are refused
// with the file and the problem named. And the procedural part and its feature truth.

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "cellsrv/drivers/sim/scene/laser_scanner_model.h"
#include "cellsrv/drivers/sim/scene/mesh.h"
#include "cellsrv/drivers/sim/scene/procedural_part.h"
#include "cellsrv/drivers/sim/scene/scene.h"

namespace cellsrv::sim {
namespace {

namespace fs = std::filesystem;
constexpr double kPi = 3.14159265358979323846;

class TempDir {
 public:
  TempDir() {
    path_ =
        fs::temp_directory_path() /
        ("cellsrv_mesh_test_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) +
         "_" + ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  fs::path operator/(const std::string& name) const { return path_ / name; }

 private:
  fs::path path_;
};

std::string ReadBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}
void WriteBytes(const fs::path& p, const std::string& s) {
  std::ofstream(p, std::ios::binary) << s;
}

std::vector<unsigned char> Bytes(const Profile& p) {
  std::vector<unsigned char> b;
  auto append = [&b](const void* data, std::size_t n) {
    const auto* c = static_cast<const unsigned char*>(data);
    b.insert(b.end(), c, c + n);
  };
  append(p.points_mm.data(), p.points_mm.size() * sizeof(Eigen::Vector2d));
  append(p.valid.data(), p.valid.size());
  append(p.intensity.data(), p.intensity.size() * sizeof(float));
  return b;
}

// Triangle corner positions, which is what the ray caster sees (STL has no shared vertices).
std::vector<float> Corners(const TriangleMesh& m) {
  std::vector<float> c;
  for (const auto& t : m.triangles) {
    for (int k = 0; k < 3; ++k) {
      for (int i = 0; i < 3; ++i) c.push_back(m.vertices[t[k]][i]);
    }
  }
  return c;
}

TEST(MeshTest, SamePartAsStlPlyAndObjGivesIdenticalProfiles) {
  TempDir dir;
  const FilletedBlock part = MakeFilletedBlock();
  WriteStlAscii(part.mesh, dir / "part_ascii.stl");
  WriteStlBinary(part.mesh, dir / "part_binary.STL");
  WritePlyAscii(part.mesh, dir / "part_ascii.ply");
  WritePlyBinary(part.mesh, dir / "part_binary.ply");
  WriteObj(part.mesh, dir / "part.obj");

  std::vector<TriangleMesh> meshes;
  for (const char* name :
       {"part_ascii.stl", "part_binary.STL", "part_ascii.ply", "part_binary.ply", "part.obj"}) {
    meshes.push_back(LoadMesh(dir / name));
    EXPECT_EQ(Corners(meshes.back()), Corners(part.mesh)) << name;
  }
  // Indexed formats come back exactly; STL is welded back to shared vertices.
  EXPECT_EQ(meshes[2], part.mesh);
  EXPECT_EQ(meshes[3], part.mesh);
  EXPECT_EQ(meshes[4], part.mesh);
  EXPECT_EQ(meshes[0].vertices.size(), part.mesh.vertices.size());

  // Sweep across the fillet edge with each mesh in its own scene.
  Eigen::Isometry3d T_world_part = Eigen::Isometry3d::Identity();
  T_world_part.translation() = Eigen::Vector3d(450, 10, 0);
  T_world_part.linear() = Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitZ()).matrix();
  const Eigen::Vector3d edge_world = T_world_part * part.feature_curve_part[600];
  std::vector<std::vector<std::vector<unsigned char>>> sweeps;
  for (const TriangleMesh& mesh : meshes) {
    Scene scene;
    scene.AddPart("block", mesh, T_world_part);
    const LaserScannerModel scanner(scene, LaserScannerSettings{});
    std::vector<std::vector<unsigned char>> sweep;
    for (int k = 0; k < 40; ++k) {
      Eigen::Isometry3d T_world_laser = Eigen::Isometry3d::Identity();
      T_world_laser.linear() = Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitX()).matrix() *
                               Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitY()).matrix();
      T_world_laser.translation() = edge_world + Eigen::Vector3d(-10.0 + 0.5 * k, 0, 100);
      sweep.push_back(Bytes(scanner.Measure(T_world_laser, k + 1)));
    }
    sweeps.push_back(sweep);
  }
  for (std::size_t i = 1; i < sweeps.size(); ++i) EXPECT_TRUE(sweeps[i] == sweeps[0]) << i;
}

struct BrokenFile {
  std::string name;
  std::string contents;
  std::string problem;  // must appear in the message
};

std::string Cut(const std::string& s, double fraction) {
  return s.substr(0, static_cast<std::size_t>(s.size() * fraction));
}

TEST(MeshTest, MalformedAndTruncatedFilesAreRejectedNamingFileAndProblem) {
  TempDir dir;
  FilletedBlockSettings coarse;
  coarse.station_spacing_mm = 20.0;
  const TriangleMesh mesh = MakeFilletedBlock(coarse).mesh;
  WriteStlAscii(mesh, dir / "a.stl");
  WriteStlBinary(mesh, dir / "b.stl");
  WritePlyAscii(mesh, dir / "a.ply");
  WritePlyBinary(mesh, dir / "b.ply");
  WriteObj(mesh, dir / "a.obj");
  const std::string stl_ascii = ReadBytes(dir / "a.stl"), stl_binary = ReadBytes(dir / "b.stl");
  const std::string ply_ascii = ReadBytes(dir / "a.ply"), ply_binary = ReadBytes(dir / "b.ply");
  const std::string obj = ReadBytes(dir / "a.obj");

  std::string bad_number = stl_ascii;
  bad_number.replace(bad_number.find("vertex ") + 7, 1, "x");
  std::string bad_index = ply_ascii;
  bad_index.replace(bad_index.rfind("\n3 ") + 3, 1, "99999");
  const std::vector<BrokenFile> cases = {
      {"cut_binary.stl", Cut(stl_binary, 0.6), "truncated"},
      {"cut_ascii.stl", Cut(stl_ascii, 0.6), "truncated"},
      {"tiny.stl", "abc", "84-byte header"},
      {"bad_number.stl", bad_number, "expected a number"},
      {"cut_binary.ply", Cut(ply_binary, 0.7), "beyond the end of the file"},
      {"cut_ascii.ply", Cut(ply_ascii, 0.7), "truncated"},
      {"cut_header.ply", ply_ascii.substr(0, 40), "without 'end_header'"},
      {"bad_index.ply", bad_index, "refers to vertex 99999"},
      {"trailing.ply", ply_binary + "xx", "unexpected bytes after the last element"},
      {"not.ply", "hello\n", "not a PLY file"},
      {"two_corners.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", "at least 3 corners"},
      {"undefined.obj", "v 0 0 0\nv 1 0 0\nf 1 2 3\n", "refers to vertex 3"},
      {"short_vertex.obj", "v 0 0 0\nv 1 0\n", "vertex needs 3 numbers"},
      {"cut.obj", obj.substr(0, obj.rfind('\n', obj.size() * 8 / 10) + 1) + "f 1 2 9999999\n",
       "refers to vertex 9999999"},
      {"unknown.obj", "v 0 0 0\nfoo 1\n", "unknown statement 'foo'"},
      {"nan.obj", "v 0 nan 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "not finite"},
      {"empty.obj", "# nothing\n", "no triangles"},
      {"part.step", "ISO-10303-21;", "unknown mesh format"},
  };
  for (const BrokenFile& c : cases) {
    const fs::path path = dir / c.name;
    WriteBytes(path, c.contents);
    try {
      LoadMesh(path);
      ADD_FAILURE() << c.name << " was accepted";
    } catch (const MeshLoadError& e) {
      const std::string message = e.what();
      EXPECT_NE(message.find(path.string()), std::string::npos) << message;
      EXPECT_NE(message.find(c.problem), std::string::npos) << c.name << ": " << message;
    }
  }
  try {
    LoadMesh(dir / "missing.stl");
    ADD_FAILURE() << "a missing file was accepted";
  } catch (const MeshLoadError& e) {
    EXPECT_NE(std::string(e.what()).find("cannot open"), std::string::npos) << e.what();
  }
}

TEST(ProceduralPartTest, FeatureCurveIsOnTheFilletAndHasAHighCurvatureMiddle) {
  const FilletedBlockSettings settings;
  const FilletedBlock part = MakeFilletedBlock(settings);
  const auto& curve = part.feature_curve_part;
  ASSERT_GT(curve.size(), 1000u);
  double length = 0.0;
  for (std::size_t i = 1; i < curve.size(); ++i) length += (curve[i] - curve[i - 1]).norm();
  EXPECT_GT(length, 290.0);
  EXPECT_LT(length, 320.0);
  // 3D: the edge rises in the middle.
  EXPECT_NEAR(curve[curve.size() / 2].z() - curve.front().z(), settings.height_rise_mm, 1e-6);
  // Plan curvature from three points 5 mm apart: tight in the middle, nearly straight at ends.
  auto curvature = [&](std::size_t i) {
    const std::size_t step = 20;  // 5 mm at 0.25 mm spacing
    const Eigen::Vector2d a = curve[i - step].head<2>(), b = curve[i].head<2>(),
                          c = curve[i + step].head<2>();
    const double cross = (b - a).x() * (c - b).y() - (b - a).y() * (c - b).x();
    return 2.0 * std::abs(cross) / ((b - a).norm() * (c - b).norm() * (c - a).norm());
  };
  EXPECT_GT(curvature(curve.size() / 2), 1.0 / 40.0);
  EXPECT_LT(curvature(40), 1.0 / 1000.0);
  // Every feature point lies on the fillet: 4 mm from the fillet's centre line, which is
  // r from both the wall and the top, i.e. its distance to the corner curve is r (sqrt2 - 1).
  const double r = settings.fillet_radius_mm;
  for (std::size_t i = 0; i < curve.size(); i += 97) {
    EXPECT_NEAR((curve[i] - part.corner_curve_part[i]).norm(), r * (std::sqrt(2.0) - 1.0), 1e-9);
  }
  // The mesh is closed: every edge is shared by exactly two triangles, so no sharp boundary.
  const auto boundary = SharpEdgePolylines(part.mesh, kPi, true);
  EXPECT_TRUE(boundary.empty());
}

TEST(ProceduralPartTest, SharpEdgesOfALoadedMeshAreItsCornersNotItsFillet) {
  const FilletedBlock part = MakeFilletedBlock();
  // Fillet facets meet at 90/16 deg, the block's other corners at 90 deg: a 30 deg threshold
  // finds the three sharp long edges plus the two end-cap outlines, never the fillet.
  const auto edges = SharpEdgePolylines(part.mesh, 30.0 * kPi / 180.0);
  ASSERT_FALSE(edges.empty());
  double fillet_distance_min = 1e9;
  for (const auto& line : edges) {
    for (const auto& p : line) {
      // Away from the end caps, whose outlines run through the fillet's end sections.
      for (std::size_t i = 40; i + 40 < part.feature_curve_part.size(); i += 8) {
        fillet_distance_min =
            std::min(fillet_distance_min, (p - part.feature_curve_part[i]).norm());
      }
    }
  }
  // The nearest sharp edges (the wall's foot, the cap outlines) stay well away from the fillet.
  EXPECT_GT(fillet_distance_min, 1.0);
  double total = 0.0;
  for (const auto& line : edges) {
    for (std::size_t i = 1; i < line.size(); ++i) total += (line[i] - line[i - 1]).norm();
  }
  EXPECT_GT(total, 3 * 290.0);  // three long edges of about 300 mm each, plus the caps
}

}  // namespace
}  // namespace cellsrv::sim
