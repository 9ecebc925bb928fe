#pragma once

// Triangle meshes of parts: the in-memory form, strict readers and exact writers for STL (ASCII
// and binary), PLY (ASCII and binary, either byte order) and OBJ, and the sharp-edge polylines
// used as feature truth for a loaded part.
//
// Units: millimetres, in the part frame. Triangles wind counter-clockwise seen from outside.
//
// Why own readers rather than Assimp (tried with Debian's Assimp 5.2.5 on the broken files of
// tests/drivers/sim/scene/test_sim_scene_mesh.cpp): Assimp silently loaded an ASCII PLY cut at
// 70% (640 of its faces), reported a vertex with two coordinates as "OBJ: vertex index out of
// range", and its messages name neither the file nor the line ("Cannot parse string \"\" as a
// real number"). These readers reject every structural error with the file name, the line
// (text) or byte offset (binary) and the problem, check every count a header declares against
// what the file can hold before sizing anything by it (a corrupt count is an error, not an
// allocation failure), keep float coordinates bit-exact and the triangle order of the file
// (Assimp's post-processing may reorder), so one part gives the same triangles from every
// format. The formats are small; the readers are about 600 lines.
//
// Threading: free functions without shared state; safe from any thread.

#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace cellsrv::sim {

struct TriangleMesh {
  /// Vertex positions [mm]. Float because that is what the file formats and the ray caster
  /// store; a part 1 m across keeps 0.06 um resolution.
  std::vector<Eigen::Vector3f> vertices;
  /// Vertex indices per triangle, counter-clockwise seen from outside.
  std::vector<Eigen::Vector3i> triangles;

  std::size_t num_triangles() const { return triangles.size(); }
  /// Throws std::invalid_argument naming the triangle when an index is out of range or a vertex
  /// is not finite.
  void Validate() const;

  friend bool operator==(const TriangleMesh&, const TriangleMesh&) = default;
};

/// Thrown by the readers: what() names the file and the problem ("mesh file 'a.stl': binary
/// STL declares 1000 triangles (50084 bytes) but the file has 3000 bytes (truncated?)").
class MeshLoadError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Reads an STL, PLY or OBJ file chosen by its extension (case-insensitive). Polygons with more
/// than three corners are split into a fan. STL triangles are welded where their corners are
/// bit-identical (first appearance order) so that edges are shared. Throws MeshLoadError on any
/// I/O or format error, on a declared count (PLY elements and lists, binary STL triangles) the
/// rest of the file cannot hold, on out-of-range indices, non-finite coordinates and on an empty
/// mesh.
TriangleMesh LoadMesh(const std::filesystem::path& path);

/// Writers. Coordinates are written so that reading them back gives the same floats (shortest
/// round-trip decimal form in the text formats). Throw std::runtime_error naming the file on
/// I/O errors.
void WriteStlAscii(const TriangleMesh& mesh, const std::filesystem::path& path);
void WriteStlBinary(const TriangleMesh& mesh, const std::filesystem::path& path);
void WritePlyAscii(const TriangleMesh& mesh, const std::filesystem::path& path);
/// Little-endian binary PLY.
void WritePlyBinary(const TriangleMesh& mesh, const std::filesystem::path& path);
void WriteObj(const TriangleMesh& mesh, const std::filesystem::path& path);

/// Sharp edges of a mesh as polylines in the mesh frame [mm]: edges whose two faces meet at a
/// dihedral angle (angle between the face normals) above `min_dihedral_rad`, plus boundary
/// edges (one face) when `include_boundary`. Edges are chained into polylines through vertices
/// where exactly two sharp edges meet; a closed loop repeats its first point at the end.
/// Edges used by more than two faces (non-manifold) count as sharp. Deterministic order. The
/// polylines hold the mesh's vertices only (one segment per edge); DensifyPolyline samples them.
std::vector<std::vector<Eigen::Vector3d>> SharpEdgePolylines(const TriangleMesh& mesh,
                                                             double min_dihedral_rad,
                                                             bool include_boundary = true);

/// `polyline` with points inserted so that no two consecutive points are more than
/// `max_spacing_mm` apart: every original point is kept, in order, and each segment longer than
/// the spacing is split into the fewest equal parts that are not longer. Points between the
/// originals lie on the straight segments (exact for a mesh's edges). Throws
/// std::invalid_argument unless max_spacing_mm > 0 and finite.
std::vector<Eigen::Vector3d> DensifyPolyline(const std::vector<Eigen::Vector3d>& polyline,
                                             double max_spacing_mm);

}  // namespace cellsrv::sim
