#include <algorithm>
#include <array>
#include <bit>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/drivers/sim/scene/mesh.h"

namespace cellsrv::sim {
namespace {

[[noreturn]] void Fail(const std::filesystem::path& path, const std::string& problem) {
  throw MeshLoadError("mesh file '" + path.string() + "': " + problem);
}

std::string ReadWholeFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) Fail(path, "cannot open for reading (" + std::string(std::strerror(errno)) + ")");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  if (in.bad()) Fail(path, "read error");
  return std::move(buffer).str();
}

// Splits text into whitespace-separated tokens and remembers each token's line, so that every
// error can say where the file went wrong.
class Tokens {
 public:
  explicit Tokens(std::string_view text, std::size_t start = 0, int first_line = 1)
      : text_(text), pos_(start), line_(first_line) {}

  bool AtEnd() {
    SkipSpace();
    return pos_ >= text_.size();
  }
  /// Next token, or empty at the end of the text.
  std::string_view Next() {
    SkipSpace();
    const std::size_t begin = pos_;
    while (pos_ < text_.size() && !std::isspace(static_cast<unsigned char>(text_[pos_]))) ++pos_;
    token_line_ = line_;
    return text_.substr(begin, pos_ - begin);
  }
  /// Line of the token Next() returned last.
  int line() const { return token_line_; }
  /// Whether the text ended right after (or before) the token Next() returned last: a file cut
  /// short shows up as a missing or a partial token there.
  bool hit_end() const { return pos_ >= text_.size(); }
  int current_line() {
    SkipSpace();
    return line_;
  }
  /// Characters not read yet.
  std::size_t remaining() const { return text_.size() - std::min(pos_, text_.size()); }

 private:
  void SkipSpace() {
    while (pos_ < text_.size() && std::isspace(static_cast<unsigned char>(text_[pos_]))) {
      if (text_[pos_] == '\n') ++line_;
      ++pos_;
    }
  }
  std::string_view text_;
  std::size_t pos_;
  int line_;
  int token_line_ = 0;
};

template <typename T>
bool ParseNumber(std::string_view token, T& value) {
  if (token.empty()) return false;
  const char* begin = token.data();
  if (*begin == '+') ++begin;  // from_chars rejects a leading '+', some exporters write it
  const auto [end, ec] = std::from_chars(begin, token.data() + token.size(), value);
  return ec == std::errc() && end == token.data() + token.size();
}

// 'text', for messages.
std::string InQuotes(std::string_view text) { return "'" + std::string(text) + "'"; }

std::string Quote(std::string_view token) {
  if (token.empty()) return "end of file";
  return "'" + std::string(token.substr(0, 40)) + "'";
}

// A value read from a file, for messages: integers without a fraction.
std::string ValueText(double v) {
  if (std::isfinite(v) && v == std::floor(v) && std::abs(v) < 9.0e18) {
    return std::to_string(static_cast<long long>(v));
  }
  return std::to_string(v);
}

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

void CheckFinite(const std::filesystem::path& path, const Eigen::Vector3f& v,
                 const std::string& where) {
  if (!v.allFinite()) Fail(path, where + ": vertex coordinate is not finite");
}

// Joins STL corners that are bit-identical (with -0 == +0), in first-appearance order.
class Welder {
 public:
  int Add(const Eigen::Vector3f& v) {
    Key key;
    for (int i = 0; i < 3; ++i) {
      const float c = v[i] == 0.0f ? 0.0f : v[i];
      key[i] = std::bit_cast<std::uint32_t>(c);
    }
    const auto [it, inserted] = index_.try_emplace(key, static_cast<int>(mesh_.vertices.size()));
    if (inserted) mesh_.vertices.push_back(v);
    return it->second;
  }
  TriangleMesh& mesh() { return mesh_; }

 private:
  using Key = std::array<std::uint32_t, 3>;
  struct KeyHash {
    std::size_t operator()(const Key& k) const {
      std::uint64_t h = 1469598103934665603ull;
      for (const std::uint32_t c : k) h = (h ^ c) * 1099511628211ull;
      return static_cast<std::size_t>(h);
    }
  };
  TriangleMesh mesh_;
  std::unordered_map<Key, int, KeyHash> index_;
};

void ExpectKeyword(const std::filesystem::path& path, Tokens& tokens, std::string_view keyword) {
  const std::string_view t = tokens.Next();
  if (t != keyword) {
    const int line = t.empty() ? tokens.current_line() : tokens.line();
    Fail(path, "ASCII STL line " + std::to_string(line) + ": expected '" + std::string(keyword) +
                   "', found " + Quote(t) + (tokens.hit_end() ? " (truncated?)" : ""));
  }
}

float ExpectFloat(const std::filesystem::path& path, Tokens& tokens, const char* format) {
  const std::string_view t = tokens.Next();
  float value = 0.0f;
  if (!ParseNumber(t, value)) {
    const int line = t.empty() ? tokens.current_line() : tokens.line();
    Fail(path, std::string(format) + " line " + std::to_string(line) +
                   ": expected a number, found " + Quote(t) +
                   (tokens.hit_end() ? " (truncated?)" : ""));
  }
  return value;
}

TriangleMesh ParseStlAscii(const std::filesystem::path& path, std::string_view text) {
  Tokens tokens(text);
  ExpectKeyword(path, tokens, "solid");
  // The solid's name runs to the end of the line.
  const std::size_t first_newline = text.find('\n');
  if (first_newline == std::string_view::npos) Fail(path, "ASCII STL has no facets (truncated?)");
  tokens = Tokens(text, first_newline + 1, 2);
  Welder welder;
  while (true) {
    const std::string_view t = tokens.Next();
    if (t == "endsolid") break;
    if (t != "facet") {
      const int line = t.empty() ? tokens.current_line() : tokens.line();
      Fail(path, "ASCII STL line " + std::to_string(line) +
                     ": expected 'facet' or 'endsolid', found " + Quote(t) +
                     (tokens.hit_end() ? " (truncated?)" : ""));
    }
    ExpectKeyword(path, tokens, "normal");
    for (int i = 0; i < 3; ++i) ExpectFloat(path, tokens, "ASCII STL");
    ExpectKeyword(path, tokens, "outer");
    ExpectKeyword(path, tokens, "loop");
    Eigen::Vector3i tri;
    for (int corner = 0; corner < 3; ++corner) {
      ExpectKeyword(path, tokens, "vertex");
      Eigen::Vector3f v;
      for (int i = 0; i < 3; ++i) v[i] = ExpectFloat(path, tokens, "ASCII STL");
      CheckFinite(path, v, "ASCII STL line " + std::to_string(tokens.line()));
      tri[corner] = welder.Add(v);
    }
    ExpectKeyword(path, tokens, "endloop");
    ExpectKeyword(path, tokens, "endfacet");
    welder.mesh().triangles.push_back(tri);
  }
  return std::move(welder.mesh());
}

template <typename T>
T ReadLittle(const char* p) {
  T value;
  std::memcpy(&value, p, sizeof(T));
  if constexpr (std::endian::native == std::endian::big) {
    auto bytes = std::bit_cast<std::array<unsigned char, sizeof(T)>>(value);
    std::reverse(bytes.begin(), bytes.end());
    value = std::bit_cast<T>(bytes);
  }
  return value;
}

// Only for a file of exactly 84 + 50 n bytes (ReadStl checks), so that the declared count `n`
// cannot size anything beyond what the file holds.
TriangleMesh ParseStlBinary(const std::filesystem::path& path, std::string_view data) {
  const std::uint64_t n = ReadLittle<std::uint32_t>(data.data() + 80);
  if (data.size() != 84 + 50 * n) {
    Fail(path, "binary STL declares " + std::to_string(n) + " triangles (" +
                   std::to_string(84 + 50 * n) + " bytes) but the file has " +
                   std::to_string(data.size()) + " bytes");
  }
  Welder welder;
  welder.mesh().triangles.reserve(n);
  for (std::uint64_t f = 0; f < n; ++f) {
    const char* p = data.data() + 84 + 50 * f;
    Eigen::Vector3i tri;
    for (int corner = 0; corner < 3; ++corner) {
      Eigen::Vector3f v;
      const char* xyz = p + 12 + std::ptrdiff_t{12} * corner;
      for (int i = 0; i < 3; ++i) v[i] = ReadLittle<float>(xyz + std::ptrdiff_t{4} * i);
      CheckFinite(path, v,
                  "binary STL triangle " + std::to_string(f) + " (byte offset " +
                      std::to_string(84 + 50 * f) + ")");
      tri[corner] = welder.Add(v);
    }
    welder.mesh().triangles.push_back(tri);
  }
  return std::move(welder.mesh());
}

TriangleMesh ReadStl(const std::filesystem::path& path) {
  const std::string data = ReadWholeFile(path);
  if (data.size() >= 84) {
    const std::uint64_t n = ReadLittle<std::uint32_t>(data.data() + 80);
    if (84 + 50 * n == data.size()) return ParseStlBinary(path, data);
  }
  std::size_t first = 0;
  while (first < data.size() && std::isspace(static_cast<unsigned char>(data[first]))) ++first;
  if (data.compare(first, 5, "solid") == 0 && data.find('\0') == std::string::npos) {
    return ParseStlAscii(path, data);
  }
  if (data.size() < 84) {
    Fail(path, "binary STL needs an 84-byte header, the file has " + std::to_string(data.size()) +
                   " bytes (truncated?)");
  }
  const std::uint64_t n = ReadLittle<std::uint32_t>(data.data() + 80);
  Fail(path, "binary STL declares " + std::to_string(n) + " triangles (" +
                 std::to_string(84 + 50 * n) + " bytes) but the file has " +
                 std::to_string(data.size()) + " bytes (truncated?)");
}

// ---- PLY -------------------------------------------------------------------------------------

enum class PlyType { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

bool ParsePlyType(std::string_view name, PlyType& type) {
  static const std::map<std::string_view, PlyType> kTypes = {
      {"char", PlyType::kInt8},      {"int8", PlyType::kInt8},       {"uchar", PlyType::kUint8},
      {"uint8", PlyType::kUint8},    {"short", PlyType::kInt16},     {"int16", PlyType::kInt16},
      {"ushort", PlyType::kUint16},  {"uint16", PlyType::kUint16},   {"int", PlyType::kInt32},
      {"int32", PlyType::kInt32},    {"uint", PlyType::kUint32},     {"uint32", PlyType::kUint32},
      {"float", PlyType::kFloat32},  {"float32", PlyType::kFloat32}, {"double", PlyType::kFloat64},
      {"float64", PlyType::kFloat64}};
  const auto it = kTypes.find(name);
  if (it == kTypes.end()) return false;
  type = it->second;
  return true;
}

int PlySize(PlyType type) {
  switch (type) {
    case PlyType::kInt8:
    case PlyType::kUint8:
      return 1;
    case PlyType::kInt16:
    case PlyType::kUint16:
      return 2;
    case PlyType::kInt32:
    case PlyType::kUint32:
    case PlyType::kFloat32:
      return 4;
    case PlyType::kFloat64:
      return 8;
  }
  return 0;
}

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::kFloat32;
  bool is_list = false;
  PlyType count_type = PlyType::kUint8;
};

struct PlyElement {
  std::string name;
  std::uint64_t count = 0;
  std::vector<PlyProperty> properties;
  int header_line = 0;  // where it is declared, for messages
};

// The fewest bytes (binary) or characters (ASCII: a digit and a separator per value) one item
// of `element` can take in the file: every scalar at its size, every list empty.
std::uint64_t MinPlyItemSize(const PlyElement& element, int format) {
  std::uint64_t size = 0;
  for (const PlyProperty& p : element.properties) {
    size +=
        format == 0 ? 2 : static_cast<std::uint64_t>(PlySize(p.is_list ? p.count_type : p.type));
  }
  return size;
}

// Rejects a header whose element counts cannot fit in the `available` bytes after it, before
// anything is sized by them: a corrupt count (a few hundred bytes declaring 4294967295 faces)
// must be an error naming the file and the count, not an allocation failure.
void CheckPlyCounts(const std::filesystem::path& path, const std::vector<PlyElement>& elements,
                    int format, std::uint64_t available) {
  const char* unit = format == 0 ? "characters" : "bytes";
  // The last ASCII value needs no separator after it.
  std::uint64_t left = available + (format == 0 ? 1 : 0);
  for (const PlyElement& element : elements) {
    const std::uint64_t item = MinPlyItemSize(element, format);
    if (item == 0 || element.count == 0) continue;
    if (element.count > left / item) {
      Fail(path, "PLY header line " + std::to_string(element.header_line) + ": element '" +
                     element.name + "' declares " + std::to_string(element.count) +
                     " items of at least " + std::to_string(item) + " " + unit +
                     " each, but only " + std::to_string(available) + " " + unit +
                     " follow the header, " + std::to_string(left - (format == 0 ? 1 : 0)) +
                     " of them for this element (truncated file or corrupt count?)");
    }
    left -= element.count * item;
  }
}

// Reads PLY values either from text tokens or from bytes, with the position for error messages.
class PlyReader {
 public:
  PlyReader(const std::filesystem::path& path, std::string_view data, std::size_t start,
            int first_line, int format)
      : path_(path), data_(data), pos_(start), tokens_(data, start, first_line), format_(format) {}

  // Reads one value; floats keep their exact file value (float) so that a part read from PLY
  // matches the same part read from STL bit for bit.
  double Read(PlyType type, const std::string& what) {
    if (format_ == 0) {
      const std::string_view t = tokens_.Next();
      double value = 0.0;
      bool ok;
      if (type == PlyType::kFloat32) {
        float f = 0.0f;
        ok = ParseNumber(t, f);
        value = f;
      } else if (type == PlyType::kFloat64) {
        ok = ParseNumber(t, value);
      } else {
        std::int64_t i = 0;
        ok = ParseNumber(t, i);
        value = static_cast<double>(i);
      }
      if (!ok) {
        const int line = t.empty() ? tokens_.current_line() : tokens_.line();
        Fail(path_, "ASCII PLY line " + std::to_string(line) + ": " + what +
                        ": expected a number, found " + Quote(t) +
                        (tokens_.hit_end() ? " (truncated?)" : ""));
      }
      return value;
    }
    const int size = PlySize(type);
    if (pos_ + size > data_.size()) {
      Fail(path_, "binary PLY: " + what + " at byte offset " + std::to_string(pos_) +
                      " lies beyond the end of the file (" + std::to_string(data_.size()) +
                      " bytes; truncated?)");
    }
    std::array<unsigned char, 8> bytes{};
    std::memcpy(bytes.data(), data_.data() + pos_, size);
    pos_ += size;
    const bool swap = (format_ == 2) != (std::endian::native == std::endian::big);
    if (swap) std::reverse(bytes.begin(), bytes.begin() + size);
    switch (type) {
      case PlyType::kInt8:
        return static_cast<double>(static_cast<std::int8_t>(bytes[0]));
      case PlyType::kUint8:
        return bytes[0];
      case PlyType::kInt16:
        return Load<std::int16_t>(bytes);
      case PlyType::kUint16:
        return Load<std::uint16_t>(bytes);
      case PlyType::kInt32:
        return Load<std::int32_t>(bytes);
      case PlyType::kUint32:
        return Load<std::uint32_t>(bytes);
      case PlyType::kFloat32:
        return Load<float>(bytes);
      case PlyType::kFloat64:
        return Load<double>(bytes);
    }
    return 0.0;
  }

  /// Bytes (binary) or characters (ASCII) not read yet.
  std::uint64_t remaining() const {
    return format_ == 0 ? tokens_.remaining() : data_.size() - std::min(pos_, data_.size());
  }

  void ExpectEnd() {
    if (format_ == 0) {
      if (!tokens_.AtEnd()) {
        const std::string_view t = tokens_.Next();
        Fail(path_, "ASCII PLY line " + std::to_string(tokens_.line()) + ": unexpected " +
                        Quote(t) + " after the last element");
      }
    } else if (pos_ != data_.size()) {
      Fail(path_, "binary PLY: " + std::to_string(data_.size() - pos_) +
                      " unexpected bytes after the last element (byte offset " +
                      std::to_string(pos_) + ")");
    }
  }

 private:
  template <typename T>
  static double Load(const std::array<unsigned char, 8>& bytes) {
    T value;
    std::memcpy(&value, bytes.data(), sizeof(T));
    return static_cast<double>(value);
  }

  const std::filesystem::path& path_;
  std::string_view data_;
  std::size_t pos_;
  Tokens tokens_;
  int format_;  // 0 ascii, 1 little endian, 2 big endian
};

TriangleMesh ReadPly(const std::filesystem::path& path) {
  const std::string data = ReadWholeFile(path);
  // The header is text, lines ending in '\n' (tolerating '\r\n').
  std::size_t pos = 0;
  int line_number = 0;
  auto next_line = [&]() -> std::string {
    if (pos >= data.size()) {
      Fail(path, "PLY header ends at line " + std::to_string(line_number) +
                     " without 'end_header' (truncated?)");
    }
    std::size_t end = data.find('\n', pos);
    if (end == std::string::npos) end = data.size();
    std::string line = data.substr(pos, end - pos);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    pos = std::min(end + 1, data.size() + 1);
    ++line_number;
    return line;
  };
  if (next_line() != "ply") Fail(path, "not a PLY file: line 1 is not 'ply'");
  int format = -1;
  std::vector<PlyElement> elements;
  while (true) {
    const std::string line = next_line();
    std::istringstream words(line);
    std::string keyword;
    words >> keyword;
    const std::string where = "PLY header line " + std::to_string(line_number);
    if (keyword == "end_header") break;
    if (keyword.empty() || keyword == "comment" || keyword == "obj_info") continue;
    if (keyword == "format") {
      std::string name, version;
      words >> name >> version;
      if (name == "ascii") {
        format = 0;
      } else if (name == "binary_little_endian") {
        format = 1;
      } else if (name == "binary_big_endian") {
        format = 2;
      } else {
        Fail(path, where + ": unknown format " + InQuotes(name));
      }
      if (version != "1.0") Fail(path, where + ": unsupported PLY version " + InQuotes(version));
    } else if (keyword == "element") {
      PlyElement element;
      element.header_line = line_number;
      std::string count;
      words >> element.name >> count;
      if (element.name.empty() || !ParseNumber(count, element.count)) {
        Fail(path, where + ": malformed element line " + InQuotes(line));
      }
      elements.push_back(element);
    } else if (keyword == "property") {
      if (elements.empty()) Fail(path, where + ": property before any element");
      PlyProperty property;
      std::string type;
      words >> type;
      if (type == "list") {
        property.is_list = true;
        std::string count_type, item_type;
        words >> count_type >> item_type >> property.name;
        if (!ParsePlyType(count_type, property.count_type) ||
            !ParsePlyType(item_type, property.type) || property.name.empty()) {
          Fail(path, where + ": malformed list property " + InQuotes(line));
        }
      } else {
        words >> property.name;
        if (!ParsePlyType(type, property.type) || property.name.empty()) {
          Fail(path, where + ": malformed property " + InQuotes(line));
        }
      }
      elements.back().properties.push_back(property);
    } else {
      Fail(path, where + ": unknown header keyword " + InQuotes(keyword));
    }
  }
  if (format < 0) Fail(path, "PLY header has no 'format' line");

  CheckPlyCounts(path, elements, format, data.size() - std::min(pos, data.size()));

  TriangleMesh mesh;
  bool have_vertices = false, have_faces = false;
  PlyReader reader(path, data, pos, line_number + 1, format);
  for (const PlyElement& element : elements) {
    const bool is_vertex = element.name == "vertex";
    const bool is_face = element.name == "face";
    int xyz[3] = {-1, -1, -1};
    int indices_property = -1;
    for (int p = 0; p < static_cast<int>(element.properties.size()); ++p) {
      const PlyProperty& property = element.properties[p];
      if (is_vertex && !property.is_list) {
        if (property.name == "x") xyz[0] = p;
        if (property.name == "y") xyz[1] = p;
        if (property.name == "z") xyz[2] = p;
      }
      if (is_face && property.is_list &&
          (property.name == "vertex_indices" || property.name == "vertex_index")) {
        indices_property = p;
      }
    }
    if (is_vertex) {
      if (xyz[0] < 0 || xyz[1] < 0 || xyz[2] < 0) {
        Fail(path, "PLY element 'vertex' lacks an x, y or z property");
      }
      have_vertices = true;
      mesh.vertices.reserve(element.count);
    }
    if (is_face) {
      if (indices_property < 0) Fail(path, "PLY element 'face' has no vertex_indices list");
      have_faces = true;
      mesh.triangles.reserve(element.count);
    }
    std::vector<int> polygon;
    if (element.properties.empty()) continue;  // nothing to read, however many items
    for (std::uint64_t item = 0; item < element.count; ++item) {
      Eigen::Vector3f v = Eigen::Vector3f::Zero();
      for (int p = 0; p < static_cast<int>(element.properties.size()); ++p) {
        const PlyProperty& property = element.properties[p];
        const std::string what = "element '" + element.name + "' item " + std::to_string(item) +
                                 " property '" + property.name + "'";
        if (!property.is_list) {
          const double value = reader.Read(property.type, what);
          for (int i = 0; i < 3; ++i) {
            if (is_vertex && p == xyz[i]) v[i] = static_cast<float>(value);
          }
          continue;
        }
        const double count = reader.Read(property.count_type, what + " (list size)");
        if (count < 0 || count != std::floor(count)) {
          Fail(path, what + ": list size " + ValueText(count) + " is not a count");
        }
        // Check the size against the rest of the file before using it.
        const std::uint64_t entry = format == 0 ? 2 : PlySize(property.type);
        const std::uint64_t left = reader.remaining() + (format == 0 ? 1 : 0);
        if (count > static_cast<double>(left) / static_cast<double>(entry)) {
          const char* unit = format == 0 ? "characters" : "bytes";
          Fail(path, what + ": list size " + ValueText(count) + " needs at least " +
                         std::to_string(entry) + " " + unit +
                         " per entry, beyond the end of the file (" +
                         std::to_string(reader.remaining()) + " " + unit +
                         " left; truncated file or corrupt list size?)");
        }
        polygon.clear();
        for (std::uint64_t k = 0; k < static_cast<std::uint64_t>(count); ++k) {
          const double index = reader.Read(property.type, what);
          if (!(index >= std::numeric_limits<int>::min() &&
                index <= std::numeric_limits<int>::max())) {
            Fail(path, what + ": vertex index " + ValueText(index) + " is out of range");
          }
          polygon.push_back(static_cast<int>(index));
        }
        if (is_face && p == indices_property) {
          if (polygon.size() < 3) {
            Fail(path, what + ": a face needs at least 3 vertices, has " +
                           std::to_string(polygon.size()));
          }
          for (std::size_t k = 1; k + 1 < polygon.size(); ++k) {
            mesh.triangles.emplace_back(polygon[0], polygon[k], polygon[k + 1]);
          }
        }
      }
      if (is_vertex) {
        CheckFinite(path, v, "PLY vertex " + std::to_string(item));
        mesh.vertices.push_back(v);
      }
    }
  }
  reader.ExpectEnd();
  if (!have_vertices || !have_faces) Fail(path, "PLY file needs a 'vertex' and a 'face' element");
  return mesh;
}

// ---- OBJ -------------------------------------------------------------------------------------

TriangleMesh ReadObj(const std::filesystem::path& path) {
  const std::string data = ReadWholeFile(path);
  TriangleMesh mesh;
  std::istringstream lines(data);
  std::string line;
  int line_number = 0;
  std::vector<int> polygon;
  std::vector<int> face_lines;  // for messages about indices checked at the end
  while (std::getline(lines, line)) {
    ++line_number;
    if (const std::size_t hash = line.find('#'); hash != std::string::npos) line.resize(hash);
    Tokens tokens(line);
    const std::string_view keyword = tokens.Next();
    const std::string where = "OBJ line " + std::to_string(line_number);
    if (keyword.empty()) continue;
    if (keyword == "v") {
      Eigen::Vector3f v;
      for (int i = 0; i < 3; ++i) {
        const std::string_view t = tokens.Next();
        if (!ParseNumber(t, v[i])) {
          Fail(path, where + ": vertex needs 3 numbers, found " + Quote(t) +
                         (t.empty() ? " (truncated?)" : ""));
        }
      }
      if (!tokens.AtEnd()) {  // optional weight w
        float w = 0.0f;
        if (!ParseNumber(tokens.Next(), w) || !tokens.AtEnd()) {
          Fail(path, where + ": unexpected text after the vertex coordinates");
        }
      }
      CheckFinite(path, v, where);
      mesh.vertices.push_back(v);
    } else if (keyword == "f") {
      polygon.clear();
      while (!tokens.AtEnd()) {
        const std::string_view corner = tokens.Next();
        // "v", "v/vt", "v//vn" or "v/vt/vn": only the position index matters here.
        const std::string_view position = corner.substr(0, corner.find('/'));
        long index = 0;
        if (!ParseNumber(position, index) || index == 0) {
          Fail(path, where + ": malformed face corner " + Quote(corner));
        }
        const long n = static_cast<long>(mesh.vertices.size());
        const long resolved = index > 0 ? index - 1 : n + index;
        if (resolved < 0 || resolved >= n) {
          Fail(path, where + ": face corner " + Quote(corner) + " refers to vertex " +
                         std::to_string(index) + " but only " + std::to_string(n) +
                         " vertices are defined before it");
        }
        polygon.push_back(static_cast<int>(resolved));
      }
      if (polygon.size() < 3) {
        Fail(path, where + ": a face needs at least 3 corners, has " +
                       std::to_string(polygon.size()) + " (truncated?)");
      }
      for (std::size_t k = 1; k + 1 < polygon.size(); ++k) {
        mesh.triangles.emplace_back(polygon[0], polygon[k], polygon[k + 1]);
      }
    } else if (keyword == "vt" || keyword == "vn" || keyword == "vp" || keyword == "g" ||
               keyword == "o" || keyword == "s" || keyword == "usemtl" || keyword == "mtllib" ||
               keyword == "l" || keyword == "p") {
      // Texture, normals, grouping and materials do not change the geometry.
    } else {
      Fail(path, where + ": unknown statement " + Quote(keyword));
    }
  }
  return mesh;
}

// ---- writers ---------------------------------------------------------------------------------

std::string FloatText(float value) {
  char buffer[32];
  const auto [end, ec] = std::to_chars(buffer, buffer + sizeof(buffer), value);
  return std::string(buffer, end);
}

std::ofstream OpenForWriting(const std::filesystem::path& path) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) {
    throw std::runtime_error("mesh file '" + path.string() + "': cannot open for writing (" +
                             std::strerror(errno) + ")");
  }
  return out;
}

void Finish(std::ofstream& out, const std::filesystem::path& path) {
  out.close();
  if (!out) throw std::runtime_error("mesh file '" + path.string() + "': write error");
}

Eigen::Vector3f FaceNormal(const TriangleMesh& mesh, const Eigen::Vector3i& t) {
  const Eigen::Vector3f n =
      (mesh.vertices[t[1]] - mesh.vertices[t[0]]).cross(mesh.vertices[t[2]] - mesh.vertices[t[0]]);
  const float norm = n.norm();
  return norm > 0.0f ? Eigen::Vector3f(n / norm) : Eigen::Vector3f::Zero();
}

template <typename T>
void WriteLittle(std::ostream& out, T value) {
  if constexpr (std::endian::native == std::endian::big) {
    auto bytes = std::bit_cast<std::array<char, sizeof(T)>>(value);
    std::reverse(bytes.begin(), bytes.end());
    out.write(bytes.data(), sizeof(T));
  } else {
    out.write(reinterpret_cast<const char*>(&value), sizeof(T));
  }
}

}  // namespace

void TriangleMesh::Validate() const {
  const int n = static_cast<int>(vertices.size());
  for (std::size_t i = 0; i < vertices.size(); ++i) {
    if (!vertices[i].allFinite()) {
      throw std::invalid_argument("TriangleMesh: vertex " + std::to_string(i) + " is not finite");
    }
  }
  for (std::size_t t = 0; t < triangles.size(); ++t) {
    for (int c = 0; c < 3; ++c) {
      if (triangles[t][c] < 0 || triangles[t][c] >= n) {
        throw std::invalid_argument("TriangleMesh: triangle " + std::to_string(t) +
                                    " refers to vertex " + std::to_string(triangles[t][c]) +
                                    ", the mesh has " + std::to_string(n));
      }
    }
  }
}

TriangleMesh LoadMesh(const std::filesystem::path& path) {
  const std::string extension = Lower(path.extension().string());
  TriangleMesh mesh;
  if (extension == ".stl") {
    mesh = ReadStl(path);
  } else if (extension == ".ply") {
    mesh = ReadPly(path);
  } else if (extension == ".obj") {
    mesh = ReadObj(path);
  } else {
    Fail(path, "unknown mesh format '" + extension + "' (expected .stl, .ply or .obj)");
  }
  if (mesh.triangles.empty()) Fail(path, "the mesh has no triangles");
  try {
    mesh.Validate();
  } catch (const std::invalid_argument& e) {
    Fail(path, e.what());
  }
  return mesh;
}

void WriteStlAscii(const TriangleMesh& mesh, const std::filesystem::path& path) {
  std::ofstream out = OpenForWriting(path);
  out << "solid cellsrv\n";
  for (const Eigen::Vector3i& t : mesh.triangles) {
    const Eigen::Vector3f n = FaceNormal(mesh, t);
    out << "  facet normal " << FloatText(n.x()) << ' ' << FloatText(n.y()) << ' '
        << FloatText(n.z()) << "\n    outer loop\n";
    for (int c = 0; c < 3; ++c) {
      const Eigen::Vector3f& v = mesh.vertices[t[c]];
      out << "      vertex " << FloatText(v.x()) << ' ' << FloatText(v.y()) << ' '
          << FloatText(v.z()) << '\n';
    }
    out << "    endloop\n  endfacet\n";
  }
  out << "endsolid cellsrv\n";
  Finish(out, path);
}

void WriteStlBinary(const TriangleMesh& mesh, const std::filesystem::path& path) {
  std::ofstream out = OpenForWriting(path);
  // The header must not start with "solid", or readers would take the file for ASCII.
  char header[80] = {};
  std::snprintf(header, sizeof(header), "binary STL written by cellsrv");
  out.write(header, sizeof(header));
  WriteLittle<std::uint32_t>(out, static_cast<std::uint32_t>(mesh.triangles.size()));
  for (const Eigen::Vector3i& t : mesh.triangles) {
    const Eigen::Vector3f n = FaceNormal(mesh, t);
    for (int i = 0; i < 3; ++i) WriteLittle<float>(out, n[i]);
    for (int c = 0; c < 3; ++c) {
      for (int i = 0; i < 3; ++i) WriteLittle<float>(out, mesh.vertices[t[c]][i]);
    }
    WriteLittle<std::uint16_t>(out, 0);
  }
  Finish(out, path);
}

namespace {
void WritePlyHeader(std::ostream& out, const TriangleMesh& mesh, const char* format) {
  out << "ply\nformat " << format << " 1.0\ncomment written by cellsrv\nelement vertex "
      << mesh.vertices.size() << "\nproperty float x\nproperty float y\nproperty float z\n"
      << "element face " << mesh.triangles.size()
      << "\nproperty list uchar int vertex_indices\nend_header\n";
}
}  // namespace

void WritePlyAscii(const TriangleMesh& mesh, const std::filesystem::path& path) {
  std::ofstream out = OpenForWriting(path);
  WritePlyHeader(out, mesh, "ascii");
  for (const Eigen::Vector3f& v : mesh.vertices) {
    out << FloatText(v.x()) << ' ' << FloatText(v.y()) << ' ' << FloatText(v.z()) << '\n';
  }
  for (const Eigen::Vector3i& t : mesh.triangles) {
    out << "3 " << t[0] << ' ' << t[1] << ' ' << t[2] << '\n';
  }
  Finish(out, path);
}

void WritePlyBinary(const TriangleMesh& mesh, const std::filesystem::path& path) {
  std::ofstream out = OpenForWriting(path);
  WritePlyHeader(out, mesh, "binary_little_endian");
  for (const Eigen::Vector3f& v : mesh.vertices) {
    for (int i = 0; i < 3; ++i) WriteLittle<float>(out, v[i]);
  }
  for (const Eigen::Vector3i& t : mesh.triangles) {
    WriteLittle<std::uint8_t>(out, 3);
    for (int c = 0; c < 3; ++c) WriteLittle<std::int32_t>(out, t[c]);
  }
  Finish(out, path);
}

void WriteObj(const TriangleMesh& mesh, const std::filesystem::path& path) {
  std::ofstream out = OpenForWriting(path);
  out << "# written by cellsrv\n";
  for (const Eigen::Vector3f& v : mesh.vertices) {
    out << "v " << FloatText(v.x()) << ' ' << FloatText(v.y()) << ' ' << FloatText(v.z()) << '\n';
  }
  for (const Eigen::Vector3i& t : mesh.triangles) {
    out << "f " << t[0] + 1 << ' ' << t[1] + 1 << ' ' << t[2] + 1 << '\n';
  }
  Finish(out, path);
}

}  // namespace cellsrv::sim
