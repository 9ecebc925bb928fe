// Organised laser scans; see scan_cloud.h.

#include "cellsrv/localisation/scan_cloud.h"

#include <cmath>
#include <cstring>
#include <limits>

#include <fmt/format.h>

namespace cellsrv::localisation {

namespace {

constexpr std::uint32_t kVersion = 1;
constexpr char kMagic[4] = {'C', 'S', 'C', 'N'};
const double kNaN = std::numeric_limits<double>::quiet_NaN();

bool IsNaN(const Eigen::Vector3d& p) { return std::isnan(p.x()); }

class Writer {
 public:
  template <typename T>
  void Put(T value) {
    unsigned char bytes[sizeof(T)];
    std::memcpy(bytes, &value, sizeof(T));
    out.insert(out.end(), bytes, bytes + sizeof(T));
  }
  void PutBytes(const void* data, std::size_t size) {
    const auto* bytes = static_cast<const std::uint8_t*>(data);
    out.insert(out.end(), bytes, bytes + size);
  }
  std::vector<std::uint8_t> out;
};

class Reader {
 public:
  explicit Reader(const std::vector<std::uint8_t>& in) : in_(in) {}
  template <typename T>
  T Get(const char* what) {
    Need(sizeof(T), what);
    T value;
    std::memcpy(&value, in_.data() + at_, sizeof(T));
    at_ += sizeof(T);
    return value;
  }
  std::string GetString(std::size_t size, const char* what) {
    Need(size, what);
    std::string s(reinterpret_cast<const char*>(in_.data() + at_), size);
    at_ += size;
    return s;
  }
  void Need(std::size_t size, const char* what) const {
    if (in_.size() - at_ < size) {
      throw ScanCloudError(
          fmt::format("the scans blob is truncated: {} needs {} bytes at offset "
                      "{}, {} are left",
                      what, size, at_, in_.size() - at_));
    }
  }
  std::size_t left() const { return in_.size() - at_; }

 private:
  const std::vector<std::uint8_t>& in_;
  std::size_t at_ = 0;
};

// The nearest valid neighbour of (row, column) going (dr, dc) steps outward, within the reach and
// max_neighbour_mm; nullptr if none.
const Eigen::Vector3d* Neighbour(const ScanCloud& cloud, int row, int column, int dr, int dc,
                                 const NormalSettings& settings) {
  const Eigen::Vector3d& p = cloud.At(row, column);
  for (int k = 1; k <= settings.reach; ++k) {
    const int r = row + k * dr;
    const int c = column + k * dc;
    if (r < 0 || r >= cloud.height || c < 0 || c >= cloud.width) return nullptr;
    if (!cloud.Valid(r, c)) continue;
    const Eigen::Vector3d& q = cloud.At(r, c);
    return (q - p).norm() <= settings.max_neighbour_mm ? &q : nullptr;
  }
  return nullptr;
}

// The normal at (row, column) from its row's and column's neighbours, toward the laser; or NaN.
Eigen::Vector3d NormalAt(const ScanCloud& cloud, int row, int column,
                         const NormalSettings& settings) {
  const Eigen::Vector3d& p = cloud.At(row, column);
  const Eigen::Vector3d* left = Neighbour(cloud, row, column, 0, -1, settings);
  const Eigen::Vector3d* right = Neighbour(cloud, row, column, 0, 1, settings);
  const Eigen::Vector3d* up = Neighbour(cloud, row, column, -1, 0, settings);
  const Eigen::Vector3d* down = Neighbour(cloud, row, column, 1, 0, settings);
  if ((left == nullptr && right == nullptr) || (up == nullptr && down == nullptr)) {
    return Eigen::Vector3d::Constant(kNaN);
  }
  const Eigen::Vector3d along_row = (right != nullptr ? *right : p) - (left != nullptr ? *left : p);
  const Eigen::Vector3d along_column = (down != nullptr ? *down : p) - (up != nullptr ? *up : p);
  Eigen::Vector3d n = along_row.cross(along_column);
  const double norm = n.norm();
  if (!(norm > 1e-12)) return Eigen::Vector3d::Constant(kNaN);
  n /= norm;
  if (n.dot(cloud.origins[static_cast<std::size_t>(row)] - p) < 0.0) n = -n;
  return n;
}

// Whether (row, column) lies within the reach of the scan's edge: a side of it (row or column,
// either way) without a valid neighbour of the same surface, or the first or last rows/columns.
bool OnBoundary(const ScanCloud& cloud, int row, int column, const NormalSettings& settings) {
  const Eigen::Vector3d& p = cloud.At(row, column);
  for (const auto& [dr, dc] :
       {std::pair{0, -1}, std::pair{0, 1}, std::pair{-1, 0}, std::pair{1, 0}}) {
    const int r = row + settings.reach * dr;
    const int c = column + settings.reach * dc;
    if (r < 0 || r >= cloud.height || c < 0 || c >= cloud.width) return true;
    bool any = false;
    for (int k = 1; k <= settings.reach && !any; ++k) {
      const int rk = row + k * dr;
      const int ck = column + k * dc;
      any = cloud.Valid(rk, ck) && (cloud.At(rk, ck) - p).norm() <= settings.max_neighbour_mm;
    }
    if (!any) return true;
  }
  return false;
}

}  // namespace

bool ScanCloud::Valid(int row, int column) const { return !IsNaN(At(row, column)); }

std::size_t ScanCloud::ValidCount() const {
  std::size_t n = 0;
  for (const Eigen::Vector3d& p : points) n += IsNaN(p) ? 0 : 1;
  return n;
}

void CheckScanCloud(const ScanCloud& cloud) {
  if (cloud.key_area.size() > 255) {
    throw ScanCloudError(
        fmt::format("key_area is {} bytes, at most 255 can be", cloud.key_area.size()));
  }
  if (cloud.width < 0 || cloud.height < 0) {
    throw ScanCloudError(fmt::format("width and height must not be negative, got {} x {}",
                                     cloud.width, cloud.height));
  }
  const std::size_t expected =
      static_cast<std::size_t>(cloud.width) * static_cast<std::size_t>(cloud.height);
  if (cloud.points.size() != expected) {
    throw ScanCloudError(fmt::format("points holds {}, width x height is {} x {} = {}",
                                     cloud.points.size(), cloud.width, cloud.height, expected));
  }
  if (cloud.origins.size() != static_cast<std::size_t>(cloud.height)) {
    throw ScanCloudError(
        fmt::format("origins holds {}, one per row is {}", cloud.origins.size(), cloud.height));
  }
  for (std::size_t i = 0; i < cloud.points.size(); ++i) {
    const Eigen::Vector3d& p = cloud.points[i];
    if (!p.allFinite() && !p.array().isNaN().all()) {
      throw ScanCloudError(fmt::format(
          "point {} is ({}, {}, {}): each point must be finite, or all NaN where invalid", i, p.x(),
          p.y(), p.z()));
    }
  }
  for (std::size_t i = 0; i < cloud.origins.size(); ++i) {
    if (!cloud.origins[i].allFinite()) {
      throw ScanCloudError(fmt::format("origin of row {} is not finite", i));
    }
  }
}

OrientedCloud OrganisedNormals(const ScanCloud& cloud, const NormalSettings& settings,
                               std::vector<std::uint32_t>* indices) {
  CheckScanCloud(cloud);
  OrientedCloud out;
  out.points.reserve(cloud.points.size());
  out.normals.reserve(cloud.points.size());
  if (indices != nullptr) indices->clear();
  for (int r = 0; r < cloud.height; ++r) {
    for (int c = 0; c < cloud.width; ++c) {
      if (!cloud.Valid(r, c)) continue;
      const Eigen::Vector3d n = NormalAt(cloud, r, c, settings);
      if (IsNaN(n)) continue;
      out.points.push_back(cloud.At(r, c));
      out.normals.push_back(n);
      out.boundary.push_back(OnBoundary(cloud, r, c, settings) ? 1 : 0);
      if (indices != nullptr) {
        indices->push_back(static_cast<std::uint32_t>(r * cloud.width + c));
      }
    }
  }
  return out;
}

std::vector<std::uint8_t> EncodeScans(const std::vector<ScanCloud>& scans) {
  Writer w;
  w.PutBytes(kMagic, sizeof(kMagic));
  w.Put<std::uint32_t>(kVersion);
  w.Put<std::uint32_t>(static_cast<std::uint32_t>(scans.size()));
  for (const ScanCloud& scan : scans) {
    CheckScanCloud(scan);
    w.Put<std::uint8_t>(static_cast<std::uint8_t>(scan.key_area.size()));
    w.PutBytes(scan.key_area.data(), scan.key_area.size());
    w.Put<std::uint32_t>(static_cast<std::uint32_t>(scan.width));
    w.Put<std::uint32_t>(static_cast<std::uint32_t>(scan.height));
    // The origin: the first row's laser position (or zero for an empty scan).
    const Eigen::Vector3d origin =
        scan.origins.empty() ? Eigen::Vector3d::Zero() : scan.origins.front();
    for (int k = 0; k < 3; ++k) w.Put<double>(origin(k));
    const auto put_relative = [&](const Eigen::Vector3d& p) {
      for (int k = 0; k < 3; ++k) {
        w.Put<float>(IsNaN(p) ? std::numeric_limits<float>::quiet_NaN()
                              : static_cast<float>(p(k) - origin(k)));
      }
    };
    for (const Eigen::Vector3d& o : scan.origins) put_relative(o);
    for (const Eigen::Vector3d& p : scan.points) put_relative(p);
  }
  return w.out;
}

std::vector<ScanCloud> DecodeScans(const std::vector<std::uint8_t>& blob) {
  Reader r(blob);
  if (r.GetString(4, "the magic") != std::string(kMagic, 4)) {
    throw ScanCloudError("the scans blob does not start with \"CSCN\": not a scans blob");
  }
  const auto version = r.Get<std::uint32_t>("the version");
  if (version != kVersion) {
    throw ScanCloudError(fmt::format("the scans blob is version {}; this server reads version {}",
                                     version, kVersion));
  }
  const auto count = r.Get<std::uint32_t>("the scan count");
  std::vector<ScanCloud> scans;
  for (std::uint32_t s = 0; s < count; ++s) {
    ScanCloud scan;
    const auto name_size = r.Get<std::uint8_t>("a key area's name size");
    scan.key_area = r.GetString(name_size, "a key area's name");
    const auto width = r.Get<std::uint32_t>("a scan's width");
    const auto height = r.Get<std::uint32_t>("a scan's height");
    const std::uint64_t cells = static_cast<std::uint64_t>(width) * height;
    // Check the size before allocating: a corrupt header must not ask for gigabytes.
    const std::uint64_t bytes = 24 + 12 * (static_cast<std::uint64_t>(height) + cells);
    if (width > 1u << 20 || height > 1u << 20 || bytes > r.left()) {
      throw ScanCloudError(fmt::format(
          "the scans blob is truncated or corrupt: scan {} ('{}') of {} x {} points needs {} "
          "bytes, {} are left",
          s, scan.key_area, width, height, bytes, r.left()));
    }
    scan.width = static_cast<int>(width);
    scan.height = static_cast<int>(height);
    Eigen::Vector3d origin;
    for (int k = 0; k < 3; ++k) origin(k) = r.Get<double>("a scan's origin");
    const auto get_relative = [&]() {
      Eigen::Vector3d p;
      for (int k = 0; k < 3; ++k) p(k) = static_cast<double>(r.Get<float>("a point"));
      return IsNaN(p) ? Eigen::Vector3d::Constant(kNaN) : Eigen::Vector3d(p + origin);
    };
    scan.origins.reserve(height);
    for (std::uint32_t i = 0; i < height; ++i) scan.origins.push_back(get_relative());
    scan.points.reserve(cells);
    for (std::uint64_t i = 0; i < cells; ++i) scan.points.push_back(get_relative());
    CheckScanCloud(scan);
    scans.push_back(std::move(scan));
  }
  if (r.left() != 0) {
    throw ScanCloudError(
        fmt::format("the scans blob has {} bytes after its {} scans", r.left(), count));
  }
  return scans;
}

std::string ToPly(const ScanCloud& cloud, const NormalSettings& settings) {
  const OrientedCloud oriented = OrganisedNormals(cloud, settings);
  std::string out = fmt::format(
      "ply\nformat binary_little_endian 1.0\ncomment cell server scan of key area {}\n"
      "element vertex {}\nproperty float x\nproperty float y\nproperty float z\n"
      "property float nx\nproperty float ny\nproperty float nz\nend_header\n",
      cloud.key_area.empty() ? "(unnamed)" : cloud.key_area, oriented.points.size());
  Writer w;
  for (std::size_t i = 0; i < oriented.points.size(); ++i) {
    for (int k = 0; k < 3; ++k) w.Put<float>(static_cast<float>(oriented.points[i](k)));
    for (int k = 0; k < 3; ++k) w.Put<float>(static_cast<float>(oriented.normals[i](k)));
  }
  out.append(w.out.begin(), w.out.end());
  return out;
}

std::string ToPcd(const ScanCloud& cloud, const NormalSettings& settings) {
  std::vector<std::uint32_t> indices;
  const OrientedCloud oriented = OrganisedNormals(cloud, settings, &indices);
  std::vector<Eigen::Vector3d> normals(cloud.points.size(), Eigen::Vector3d::Constant(kNaN));
  for (std::size_t i = 0; i < indices.size(); ++i) normals[indices[i]] = oriented.normals[i];
  std::string out = fmt::format(
      "# .PCD v0.7 - cell server scan of key area {}\nVERSION 0.7\n"
      "FIELDS x y z normal_x normal_y normal_z\nSIZE 4 4 4 4 4 4\nTYPE F F F F F F\n"
      "COUNT 1 1 1 1 1 1\nWIDTH {}\nHEIGHT {}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {}\n"
      "DATA binary\n",
      cloud.key_area.empty() ? "(unnamed)" : cloud.key_area, cloud.width, cloud.height,
      cloud.points.size());
  Writer w;
  for (std::size_t i = 0; i < cloud.points.size(); ++i) {
    for (int k = 0; k < 3; ++k) w.Put<float>(static_cast<float>(cloud.points[i](k)));
    for (int k = 0; k < 3; ++k) w.Put<float>(static_cast<float>(normals[i](k)));
  }
  out.append(w.out.begin(), w.out.end());
  return out;
}

}  // namespace cellsrv::localisation
