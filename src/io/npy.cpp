// NPY reader / writer (format versions 1.0-3.0): magic, header dict, raw little/big-endian data.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <type_traits>

#include "file_bytes.hpp"
#include "sedloss/io/formats.hpp"

namespace sedloss::io {
namespace {

struct dtype_info {
  npy_dtype type;
  std::size_t size;
};

dtype_info parse_descr(const std::string& path, const std::string& d, bool& big_endian) {
  if (d.size() < 3) detail::fail(path, "NPY header: unsupported dtype '" + d + "'");
  const char order = d[0];
  if (order != '<' && order != '>' && order != '|' && order != '=')
    detail::fail(path, "NPY header: unsupported dtype '" + d + "'");
  big_endian = order == '>' || (order == '=' && !detail::host_is_little_endian());
  const std::string t = d.substr(1);
  static const struct {
    const char* name;
    npy_dtype type;
    std::size_t size;
  } table[] = {
      {"f2", npy_dtype::float16, 2}, {"f4", npy_dtype::float32, 4}, {"f8", npy_dtype::float64, 8},
      {"u1", npy_dtype::uint8, 1},   {"i1", npy_dtype::int8, 1},    {"u2", npy_dtype::uint16, 2},
      {"i2", npy_dtype::int16, 2},   {"u4", npy_dtype::uint32, 4},  {"i4", npy_dtype::int32, 4},
      {"u8", npy_dtype::uint64, 8},  {"i8", npy_dtype::int64, 8},   {"b1", npy_dtype::boolean, 1}};
  for (const auto& e : table)
    if (t == e.name) return {e.type, e.size};
  const char* why = t.rfind('c', 0) == 0   ? "complex numbers are not a disparity"
                    : t.rfind('f', 0) == 0 ? "floats must be f2, f4 or f8"
                    : t.rfind('U', 0) == 0 || t.rfind('S', 0) == 0 || t.rfind('O', 0) == 0
                        ? "strings and Python objects are not numbers"
                        : "need f2, f4, f8, i1..i8, u1..u8 or b1";
  detail::fail(path, "NPY header: unsupported dtype '" + d + "' (" + why + ")");
}

/// Value of `key` in the header dict text, up to the next top-level ',' or '}'.
std::string dict_value(const std::string& path, const std::string& h, const std::string& key) {
  std::size_t k = h.find("'" + key + "'");
  if (k == std::string::npos) k = h.find("\"" + key + "\"");
  if (k == std::string::npos) detail::fail(path, "NPY header: missing '" + key + "'");
  std::size_t at = h.find(':', k);
  if (at == std::string::npos) detail::fail(path, "NPY header: malformed entry '" + key + "'");
  ++at;
  while (at < h.size() && h[at] == ' ') ++at;
  std::size_t end = at;
  int depth = 0;
  while (end < h.size()) {
    const char c = h[end];
    if (c == '(') ++depth;
    if (c == ')') --depth;
    if (depth == 0 && (c == ',' || c == '}')) break;
    if (depth < 0) break;
    ++end;
  }
  if (depth > 0 || end >= h.size()) detail::fail(path, "NPY header: malformed entry '" + key + "'");
  std::string v = h.substr(at, end - at);
  while (!v.empty() && v.back() == ' ') v.pop_back();
  return v;
}

std::vector<std::size_t> parse_shape(const std::string& path, const std::string& v) {
  if (v.size() < 2 || v.front() != '(' || v.back() != ')')
    detail::fail(path, "NPY header: shape '" + v + "' is not a tuple");
  std::vector<std::size_t> shape;
  std::string num;
  const auto flush = [&] {
    if (num.empty()) return;
    if (num.size() > 12) detail::fail(path, "NPY header: absurd dimension " + num);
    shape.push_back(static_cast<std::size_t>(std::stoull(num)));
    num.clear();
  };
  for (std::size_t i = 1; i + 1 < v.size(); ++i) {
    const char c = v[i];
    if (c >= '0' && c <= '9')
      num.push_back(c);
    else if (c == ',' || c == ' ' || c == 'L')
      flush();
    else
      detail::fail(path, "NPY header: shape '" + v + "' is not a tuple of integers");
  }
  flush();
  if (shape.size() > 8) detail::fail(path, "NPY header: more than 8 dimensions");
  return shape;
}

template <class T>
T load(const std::uint8_t* p, bool swap) {
  std::uint8_t b[sizeof(T)];
  std::memcpy(b, p, sizeof(T));
  if (swap) std::reverse(b, b + sizeof(T));
  T v;
  std::memcpy(&v, b, sizeof(T));
  return v;
}

/// IEEE 754 binary16 → double (subnormals, infinities and NaN included).
double half_to_double(std::uint16_t h) {
  const int sign = h >> 15, exponent = (h >> 10) & 0x1f, mantissa = h & 0x3ff;
  double v;
  if (exponent == 0)
    v = std::ldexp(static_cast<double>(mantissa), -24);  // subnormal: m · 2^-24
  else if (exponent == 31)
    v = mantissa ? std::numeric_limits<double>::quiet_NaN()
                 : std::numeric_limits<double>::infinity();
  else
    v = std::ldexp(static_cast<double>(mantissa + 1024), exponent - 25);  // (1 + m/1024) 2^(e−15)
  return sign ? -v : v;
}

double element(const std::uint8_t* p, npy_dtype t, bool swap) {
  switch (t) {
    case npy_dtype::float16:
      return half_to_double(load<std::uint16_t>(p, swap));
    case npy_dtype::float32:
      return static_cast<double>(load<float>(p, swap));
    case npy_dtype::float64:
      return load<double>(p, swap);
    case npy_dtype::uint8:
      return static_cast<double>(*p);
    case npy_dtype::int8:
      return static_cast<double>(static_cast<std::int8_t>(*p));
    case npy_dtype::boolean:
      return *p ? 1.0 : 0.0;
    case npy_dtype::uint16:
      return static_cast<double>(load<std::uint16_t>(p, swap));
    case npy_dtype::int16:
      return static_cast<double>(load<std::int16_t>(p, swap));
    case npy_dtype::uint32:
      return static_cast<double>(load<std::uint32_t>(p, swap));
    case npy_dtype::int32:
      return static_cast<double>(load<std::int32_t>(p, swap));
    case npy_dtype::uint64:
      return static_cast<double>(load<std::uint64_t>(p, swap));
    case npy_dtype::int64:
      return static_cast<double>(load<std::int64_t>(p, swap));
  }
  return 0.0;
}

/// What the header of an NPY file says, checked against the limits (against the file size:
/// require_data).
struct npy_layout {
  std::vector<std::size_t> shape;
  dtype_info info{npy_dtype::float64, 8};
  bool swap = false;     ///< the file's byte order is not the host's
  bool fortran = false;  ///< first index fastest
  std::size_t count = 0;
  const std::uint8_t* data = nullptr;
  std::size_t available = 0;  ///< bytes after the header
};

npy_layout parse_npy(const std::string& path, const std::vector<std::uint8_t>& b) {
  static const std::uint8_t magic[6] = {0x93, 'N', 'U', 'M', 'P', 'Y'};
  if (b.size() < 10 || !std::equal(magic, magic + 6, b.begin()))
    detail::fail(path, "not an NPY file (bad magic)");
  const int major = b[6];
  std::size_t header_len = 0, at = 0;
  if (major == 1) {
    header_len = static_cast<std::size_t>(b[8]) | (static_cast<std::size_t>(b[9]) << 8);
    at = 10;
  } else if (major == 2 || major == 3) {
    if (b.size() < 12) detail::fail(path, "truncated NPY header");
    header_len = static_cast<std::size_t>(b[8]) | (static_cast<std::size_t>(b[9]) << 8) |
                 (static_cast<std::size_t>(b[10]) << 16) | (static_cast<std::size_t>(b[11]) << 24);
    at = 12;
  } else {
    detail::fail(path, "unsupported NPY format version " + std::to_string(major));
  }
  if (header_len > 65536 || b.size() - at < header_len)
    detail::fail(path, "truncated or absurd NPY header (" + std::to_string(header_len) + " bytes)");
  const std::string h(b.begin() + static_cast<std::ptrdiff_t>(at),
                      b.begin() + static_cast<std::ptrdiff_t>(at + header_len));
  at += header_len;
  std::string descr = dict_value(path, h, "descr");
  if (descr.size() < 2 || (descr.front() != '\'' && descr.front() != '"') ||
      descr.back() != descr.front())
    detail::fail(path, "NPY header: descr " + descr + " is not a simple dtype string");
  descr = descr.substr(1, descr.size() - 2);
  bool big_endian = false;
  npy_layout l;
  l.info = parse_descr(path, descr, big_endian);
  const std::string fortran = dict_value(path, h, "fortran_order");
  if (fortran != "False" && fortran != "True")
    detail::fail(path, "NPY header: fortran_order '" + fortran + "' is not True or False");
  l.fortran = fortran == "True";
  l.shape = parse_shape(path, dict_value(path, h, "shape"));
  unsigned long long count = 1;
  for (std::size_t d : l.shape) {
    if (d > static_cast<std::size_t>(max_image_values) || (d != 0 && count > max_image_values / d))
      detail::fail(path,
                   "NPY array too large (limit " + std::to_string(max_image_values) + " values)");
    count *= d;
  }
  if (count > max_image_values)
    detail::fail(path,
                 "NPY array too large (limit " + std::to_string(max_image_values) + " values)");
  l.swap = l.info.size > 1 && big_endian == detail::host_is_little_endian();
  l.count = static_cast<std::size_t>(count);
  l.data = b.data() + at;
  l.available = b.size() - at;
  return l;
}

/// Refuses a file with fewer data bytes than its header declares (before any allocation).
void require_data(const std::string& path, const npy_layout& l) {
  const std::size_t need = l.count * l.info.size;
  if (l.available < need)
    detail::fail(path, "truncated NPY data: " + std::to_string(l.available) + " bytes, expected " +
                           std::to_string(need));
}

/// out[i] = element i in C order, converted through double, for i < l.count.
template <class Out>
void convert(const npy_layout& l, Out* out) {
  const std::uint8_t* src = l.data;
  const dtype_info info = l.info;
  if (!l.fortran || l.shape.size() < 2) {
    // The common case, native float32 into float (a network's output): the same values as the
    // loop below, without a dispatch per element.
    if (std::is_same_v<Out, float> && info.type == npy_dtype::float32 && !l.swap) {
      std::memcpy(out, src, l.count * sizeof(float));
      return;
    }
    for (std::size_t i = 0; i < l.count; ++i)
      out[i] = static_cast<Out>(element(src + i * info.size, info.type, l.swap));
    return;
  }
  // Fortran order: the first index varies fastest. Map each C-order index to its F offset.
  const std::size_t nd = l.shape.size();
  std::vector<std::size_t> index(nd, 0), f_stride(nd, 1);
  for (std::size_t d = 1; d < nd; ++d) f_stride[d] = f_stride[d - 1] * l.shape[d - 1];
  for (std::size_t i = 0; i < l.count; ++i) {
    std::size_t off = 0;
    for (std::size_t d = 0; d < nd; ++d) off += index[d] * f_stride[d];
    out[i] = static_cast<Out>(element(src + off * info.size, info.type, l.swap));
    for (std::size_t d = nd; d-- > 0;) {  // C-order increment
      if (++index[d] < l.shape[d]) break;
      index[d] = 0;
    }
  }
}

}  // namespace

npy_array read_npy(const std::string& path) {
  const std::vector<std::uint8_t> b = detail::read_file(path, max_image_values * 8 + 65536 + 16);
  const npy_layout l = parse_npy(path, b);
  require_data(path, l);
  npy_array a;
  a.shape = l.shape;
  a.dtype = l.info.type;
  a.data.resize(l.count);
  convert(l, a.data.data());
  return a;
}

image<float> read_npy_image(const std::string& path, const expected_size& expected) {
  const std::vector<std::uint8_t> b = detail::read_file(path, max_image_values * 8 + 65536 + 16);
  const npy_layout l = parse_npy(path, b);
  std::vector<std::size_t> s = l.shape;
  while (s.size() > 2 && s.front() == 1) s.erase(s.begin());
  if (s.size() != 2 && s.size() != 3) {
    std::string text;
    for (std::size_t d : l.shape) text += (text.empty() ? "" : ", ") + std::to_string(d);
    detail::fail(path,
                 "NPY array of shape (" + text + ") is not an image (need (H, W) or (H, W, C))");
  }
  const long long channels = s.size() == 3 ? static_cast<long long>(s[2]) : 1;
  detail::checked_value_count(path, static_cast<long long>(s[1]), static_cast<long long>(s[0]),
                              channels);
  detail::check_expected_size(path, static_cast<long long>(s[1]), static_cast<long long>(s[0]),
                              expected);
  require_data(path, l);
  image<float> img;
  img.height = static_cast<int>(s[0]);
  img.width = static_cast<int>(s[1]);
  img.channels = static_cast<int>(channels);
  img.data.resize(l.count);
  convert(l, img.data.data());
  return img;
}

void write_npy(const std::string& path, const image<float>& img) {
  const std::size_t values = detail::checked_value_count(path, img.width, img.height, img.channels);
  if (img.data.size() != values)
    detail::fail(path, "image data has " + std::to_string(img.data.size()) + " values, expected " +
                           std::to_string(values));
  std::string dict =
      "{'descr': '<f4', 'fortran_order': False, 'shape': (" + std::to_string(img.height) + ", " +
      std::to_string(img.width) +
      (img.channels == 1 ? std::string(")") : ", " + std::to_string(img.channels) + ")") + ", }";
  // magic (6) + version (2) + length (2) + dict + padding + '\n' is a multiple of 64
  const std::size_t unpadded = 10 + dict.size() + 1;
  dict.append((64 - unpadded % 64) % 64, ' ');
  dict.push_back('\n');
  std::string header("\x93NUMPY\x01\x00", 8);
  header.push_back(static_cast<char>(dict.size() & 0xff));
  header.push_back(static_cast<char>(dict.size() >> 8));
  header += dict;
  std::vector<std::uint8_t> out(header.begin(), header.end());
  const bool swap = !detail::host_is_little_endian();
  out.reserve(out.size() + values * 4);
  for (float v : img.data) {
    std::uint8_t bytes[4];
    std::memcpy(bytes, &v, 4);
    if (swap) std::reverse(bytes, bytes + 4);
    out.insert(out.end(), bytes, bytes + 4);
  }
  detail::write_file(path, out);
}

}  // namespace sedloss::io
