// Mesh files: the same part read from every format scans the same; broken files are refused
// with the file and the problem named. And the procedural part and its feature truth.

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <stdexcept>
#include <string>
#include <typeinfo>
#include <vector>

#include <gtest/gtest.h>

#include "cellsrv/drivers/sim/scene/laser_scanner_model.h"
#include "cellsrv/drivers/sim/scene/mesh.h"
#include "cellsrv/drivers/sim/scene/procedural_part.h"
#include "cellsrv/drivers/sim/scene/scene.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {
namespace {

namespace fs = std::filesystem;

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
  const Eigen::Vector3d edge_world =
      T_world_part * part.feature_curve_part[part.feature_curve_part.size() / 2];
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

// Little-endian bytes of a value, for hand-made binary files.
template <typename T>
std::string Le(T value) {
  std::string bytes(sizeof(T), '\0');
  std::memcpy(bytes.data(), &value, sizeof(T));
  if constexpr (std::endian::native == std::endian::big) std::reverse(bytes.begin(), bytes.end());
  return bytes;
}

// A triangle as binary PLY data (three float vertices, then faces of uchar count, int indices).
std::string PlyBinaryBody(int faces) {
  std::string body;
  for (const float v : {0.f, 0.f, 0.f, 1.f, 0.f, 0.f, 0.f, 1.f, 0.f}) body += Le(v);
  for (int f = 0; f < faces; ++f) {
    body += Le<std::uint8_t>(3);
    for (const std::int32_t i : {0, 1, 2}) body += Le(i);
  }
  return body;
}

std::string PlyHeader(const std::string& format, const std::string& vertices,
                      const std::string& faces, const std::string& count_type = "uchar") {
  return "ply\nformat " + format + " 1.0\nelement vertex " + vertices +
         "\nproperty float x\nproperty float y\nproperty float z\nelement face " + faces +
         "\nproperty list " + count_type + " int vertex_indices\nend_header\n";
}

// A header's counts size the mesh only after they are checked against the bytes that follow: a
// file of a few hundred bytes declaring 4294967295 faces is a MeshLoadError naming the file,
// the element and the count (it used to die in std::bad_alloc). The same for every count a
// loader reads: PLY vertex and face counts (ASCII and binary), list sizes, binary STL triangles.
TEST(MeshTest, CountsBeyondWhatTheFileCanHoldAreRejectedBeforeAnythingIsSized) {
  TempDir dir;
  const std::string huge = "4294967295";
  const std::string ascii_body = "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
  std::string stl_header(80, ' ');
  stl_header.replace(0, 6, "binary");
  const std::string stl_triangle = std::string(48, '\0') + Le<std::uint16_t>(0);
  const std::vector<BrokenFile> cases = {
      {"faces.ply", PlyHeader("binary_little_endian", "3", huge) + PlyBinaryBody(1),
       "line 7: element 'face' declares 4294967295 items"},
      {"faces_big_endian.ply", PlyHeader("binary_big_endian", "3", huge) + PlyBinaryBody(1),
       "element 'face' declares 4294967295 items"},
      {"vertices.ply", PlyHeader("binary_little_endian", huge, "1") + PlyBinaryBody(1),
       "line 3: element 'vertex' declares 4294967295 items of at least 12 bytes"},
      {"faces_ascii.ply", PlyHeader("ascii", "3", huge) + ascii_body,
       "element 'face' declares 4294967295 items"},
      {"vertices_ascii.ply", PlyHeader("ascii", huge, "1") + ascii_body,
       "element 'vertex' declares 4294967295 items"},
      {"list_size.ply",
       PlyHeader("binary_little_endian", "3", "1", "uint") + PlyBinaryBody(0) +
           Le<std::uint32_t>(4294967295u) + Le<std::int32_t>(0),
       "list size 4294967295 needs at least 4 bytes per entry"},
      {"list_size_ascii.ply",
       PlyHeader("ascii", "3", "1") + "0 0 0\n1 0 0\n0 1 0\n" + huge + " 0 1 2\n",
       "list size 4294967295 needs at least 2 characters per entry"},
      {"index.ply",
       PlyHeader("binary_little_endian", "3", "1") + PlyBinaryBody(0) + Le<std::uint8_t>(3) +
           Le<std::int32_t>(0) + Le<std::int32_t>(1) + Le<std::int32_t>(2),
       ""},  // a valid file: the checks must not reject it
      {"triangles.stl", stl_header + Le<std::uint32_t>(4294967295u) + stl_triangle,
       "binary STL declares 4294967295 triangles"},
  };
  for (const BrokenFile& c : cases) {
    SCOPED_TRACE(c.name);
    const fs::path path = dir / c.name;
    WriteBytes(path, c.contents);
    if (c.problem.empty()) {
      EXPECT_EQ(LoadMesh(path).num_triangles(), 1u);
      continue;
    }
    try {
      LoadMesh(path);
      ADD_FAILURE() << c.name << " was accepted";
    } catch (const MeshLoadError& e) {
      const std::string message = e.what();
      EXPECT_NE(message.find(path.string()), std::string::npos) << message;
      EXPECT_NE(message.find(c.problem), std::string::npos) << message;
    } catch (const std::exception& e) {
      ADD_FAILURE() << c.name << ": " << typeid(e).name() << ": " << e.what();
    }
  }
}

TEST(MeshTest, DensifyPolylineKeepsEveryVertexAndSplitsLongSegmentsEvenly) {
  const std::vector<Eigen::Vector3d> line = {
      {0, 0, 0}, {1, 0, 0}, {1, 0.05, 0}, {1, 0.05, 0.35}, {0, 0, 0}};
  const std::vector<Eigen::Vector3d> dense = DensifyPolyline(line, 0.1);
  // 10 + 1 + 4 parts, then ceil(1.0607 / 0.1) = 11.
  ASSERT_EQ(dense.size(), 1u + 10 + 1 + 4 + 11);
  std::size_t next = 0;
  for (const Eigen::Vector3d& p : dense) {
    if (next < line.size() && p == line[next]) ++next;  // bit-identical originals, in order
  }
  EXPECT_EQ(next, line.size());
  EXPECT_EQ(dense.front(), line.front());
  EXPECT_EQ(dense.back(), line.back());
  for (std::size_t i = 1; i < dense.size(); ++i) {
    EXPECT_LE((dense[i] - dense[i - 1]).norm(), 0.1 + 1e-12) << i;
  }
  EXPECT_EQ(DensifyPolyline(line, 10.0), line);
  EXPECT_TRUE(DensifyPolyline({}, 0.1).empty());
  EXPECT_THROW(DensifyPolyline(line, 0.0), std::invalid_argument);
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
  // The truth is dense: no two points more than feature_spacing_mm apart.
  for (std::size_t i = 1; i < curve.size(); ++i) {
    ASSERT_LE((curve[i] - curve[i - 1]).norm(), settings.feature_spacing_mm) << i;
    ASSERT_LE((part.corner_curve_part[i] - part.corner_curve_part[i - 1]).norm(),
              settings.feature_spacing_mm)
        << i;
  }
  // Plan curvature from three points 5 mm apart: tight in the middle, nearly straight at ends.
  const std::size_t step = static_cast<std::size_t>(
      std::lround(5.0 / settings.length_mm * static_cast<double>(curve.size() - 1)));
  auto curvature = [&](std::size_t i) {
    const Eigen::Vector2d a = curve[i - step].head<2>(), b = curve[i].head<2>(),
                          c = curve[i + step].head<2>();
    const double cross = (b - a).x() * (c - b).y() - (b - a).y() * (c - b).x();
    return 2.0 * std::abs(cross) / ((b - a).norm() * (c - b).norm() * (c - a).norm());
  };
  EXPECT_GT(curvature(curve.size() / 2), 1.0 / 40.0);
  EXPECT_LT(curvature(2 * step), 1.0 / 1000.0);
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
  const auto edges = SharpEdgePolylines(part.mesh, DegToRad(30.0));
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
