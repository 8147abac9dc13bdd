#include "gap/trainer/export.hpp"

#include <unistd.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <stdexcept>

#include "gap/trainer/dataset.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace gap::trainer {
namespace {

// ---- .npz: a ZIP (stored, no compression) of .npy v1.0 files ------------------------------

uint32_t crc32(uint32_t crc, const uint8_t* p, uint64_t n) {
  static const std::array<uint32_t, 256> table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1u) != 0 ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  crc = ~crc;
  for (uint64_t i = 0; i < n; ++i) crc = table[(crc ^ p[i]) & 0xFFu] ^ (crc >> 8);
  return ~crc;
}

std::string npy_header(const NpyArray& a) {
  std::string shape = "(";
  for (size_t i = 0; i < a.shape.size(); ++i) shape += std::to_string(a.shape[i]) + (a.shape.size() == 1 ? "," : i + 1 < a.shape.size() ? ", " : "");
  shape += ")";
  std::string dict = "{'descr': '" + a.descr + "', 'fortran_order': False, 'shape': " + shape + ", }";
  // magic (6) + version (2) + length (2) + dict + padding + '\n', a multiple of 64
  const size_t total = (10 + dict.size() + 1 + 63) / 64 * 64;
  dict.append(total - 10 - dict.size() - 1, ' ');
  dict += '\n';
  std::string h("\x93NUMPY\x01\x00", 8);
  h += static_cast<char>(dict.size() & 0xFF);
  h += static_cast<char>((dict.size() >> 8) & 0xFF);
  return h + dict;
}

class ZipWriter {
 public:
  explicit ZipWriter(const std::string& path) : path_(path), out_(path, std::ios::binary | std::ios::trunc) {
    if (!out_) throw std::runtime_error("export: cannot create " + path + ": " + std::strerror(errno));
  }
  void add(const std::string& name, const std::string& head, const void* data, uint64_t bytes) {
    const uint64_t size = head.size() + bytes;
    if (size > 0xFFFFFFFFull || offset_ + size + 30 + name.size() > 0xFFFFFFFFull)
      throw std::runtime_error("export: " + name + " in " + path_ + " would exceed 4 GiB (no ZIP64): export fewer frames per file");
    uint32_t crc = crc32(0, reinterpret_cast<const uint8_t*>(head.data()), head.size());
    crc = crc32(crc, static_cast<const uint8_t*>(data), bytes);
    Entry e{name, crc, static_cast<uint32_t>(size), static_cast<uint32_t>(offset_)};
    std::string h;
    u32(h, 0x04034b50u);
    u16(h, 20);  // version needed
    u16(h, 0);   // flags
    u16(h, 0);   // stored
    u16(h, 0);   // time: 00:00
    u16(h, 0x21);  // date: 1980-01-01 (fixed, so that exports are reproducible)
    u32(h, e.crc);
    u32(h, e.size);
    u32(h, e.size);
    u16(h, static_cast<uint16_t>(name.size()));
    u16(h, 0);
    h += name;
    write(h.data(), h.size());
    write(head.data(), head.size());
    write(data, bytes);
    entries_.push_back(e);
  }
  uint64_t finish() {
    const uint64_t dir_start = offset_;
    for (const auto& e : entries_) {
      std::string h;
      u32(h, 0x02014b50u);
      u16(h, 20);
      u16(h, 20);
      u16(h, 0);
      u16(h, 0);
      u16(h, 0);
      u16(h, 0x21);
      u32(h, e.crc);
      u32(h, e.size);
      u32(h, e.size);
      u16(h, static_cast<uint16_t>(e.name.size()));
      u16(h, 0);  // extra
      u16(h, 0);  // comment
      u16(h, 0);  // disk
      u16(h, 0);  // internal attributes
      u32(h, 0);  // external attributes
      u32(h, e.offset);
      h += e.name;
      write(h.data(), h.size());
    }
    std::string end;
    u32(end, 0x06054b50u);
    u16(end, 0);
    u16(end, 0);
    u16(end, static_cast<uint16_t>(entries_.size()));
    u16(end, static_cast<uint16_t>(entries_.size()));
    u32(end, static_cast<uint32_t>(offset_ - dir_start));
    u32(end, static_cast<uint32_t>(dir_start));
    u16(end, 0);
    write(end.data(), end.size());
    out_.close();
    if (!out_) throw std::runtime_error("export: cannot write " + path_);
    return offset_;
  }

 private:
  struct Entry {
    std::string name;
    uint32_t crc, size, offset;
  };
  static void u16(std::string& s, uint16_t v) {
    s += static_cast<char>(v & 0xFF);
    s += static_cast<char>(v >> 8);
  }
  static void u32(std::string& s, uint32_t v) {
    u16(s, static_cast<uint16_t>(v & 0xFFFF));
    u16(s, static_cast<uint16_t>(v >> 16));
  }
  void write(const void* p, uint64_t n) {
    out_.write(static_cast<const char*>(p), static_cast<std::streamsize>(n));
    if (!out_) throw std::runtime_error("export: cannot write " + path_ + ": " + std::strerror(errno));
    offset_ += n;
  }
  std::string path_;
  std::ofstream out_;
  std::vector<Entry> entries_;
  uint64_t offset_ = 0;
};

// ---- the dataset, per episode ---------------------------------------------------------------

template <typename T>
NpyArray view(const std::string& name, const char* descr, std::vector<int64_t> shape, const T* data) {
  uint64_t n = 1;
  for (const int64_t d : shape) n *= static_cast<uint64_t>(d);
  return {name, descr, std::move(shape), data, n * sizeof(T)};
}

double dataset_fps(const Dataset& ds) {
  std::vector<int64_t> dt;
  for (const auto& ep : ds.episodes())
    for (int64_t i = ep.start + 1; i < ep.start + ep.length; ++i) dt.push_back(ds.utime()[i] - ds.utime()[i - 1]);
  if (dt.empty()) return 10.0;  // the policy rate
  std::nth_element(dt.begin(), dt.begin() + static_cast<std::ptrdiff_t>(dt.size() / 2), dt.end());
  const int64_t med = dt[dt.size() / 2];
  return med > 0 ? std::round(1e7 / static_cast<double>(med)) / 10.0 : 10.0;
}

void write_text(const fs::path& p, const std::string& text, ExportReport& r) {
  std::ofstream f(p, std::ios::binary | std::ios::trunc);
  f << text;
  f.close();
  if (!f) throw std::runtime_error("export: cannot write " + p.string());
  ++r.files;
  r.bytes += text.size();
}

std::string episode_name(size_t e, const char* ext) {
  char b[40];
  std::snprintf(b, sizeof b, "episode_%06zu%s", e, ext);
  return b;
}

std::string chunk_name(size_t c) {
  char b[32];
  std::snprintf(b, sizeof b, "chunk-%03zu", c);
  return b;
}

json episode_row(const EpisodeInfo& ep) {
  return {{"start", ep.start}, {"length", ep.length}, {"task", ep.task}, {"seed", ep.seed}, {"episode", ep.episode},
          {"success", ep.success}, {"placement", ep.placement}, {"perturbation", ep.perturbation},
          {"source", ep.source}, {"split", ep.split}, {"phase_names", ep.phase_names}};
}

void export_npz(const Dataset& ds, const fs::path& out, ExportReport& r) {
  const int64_t L = ds.horizon();
  json files = json::array();
  for (size_t e = 0; e < ds.episodes().size(); ++e) {
    const auto& ep = ds.episodes()[e];
    const int64_t s = ep.start, T = ep.length;
    std::vector<NpyArray> a{view("utime", "<i8", {T}, ds.utime() + s), view("state", "<f4", {T, 7}, ds.state() + s * 7),
                            view("action", "<f4", {T, L, kActionDim}, ds.action() + s * L * kActionDim),
                            view("expert_phase", "<i4", {T}, ds.expert_phase() + s), view("rho", "<f4", {T}, ds.rho() + s),
                            view("cpd", "|u1", {T}, ds.cpd() + s)};
    if (ds.ee_quat() != nullptr) a.push_back(view("ee_quat", "<f4", {T, 4}, ds.ee_quat() + s * 4));
    for (size_t c = 0; c < ds.cameras().size(); ++c) {
      const auto& cam = ds.cameras()[c];
      const int64_t px = int64_t{cam.height} * cam.width * 3;
      a.push_back(view("camera_" + cam.name, "|u1", {T, cam.height, cam.width, 3}, ds.images(c) + s * px));
    }
    const std::string name = episode_name(e, ".npz");
    r.bytes += write_npz((out / name).string(), a);
    ++r.files;
    json row = episode_row(ep);
    row["file"] = name;
    files.push_back(row);
  }
  json cams = json::array();
  for (const auto& c : ds.cameras()) cams.push_back({{"name", c.name}, {"channel", c.channel}, {"width", c.width}, {"height", c.height}});
  const json manifest = json::parse(ds.manifest_text());
  const json index = {{"format", "gap-export-npz"}, {"version", 1}, {"dataset", ds.dir()},
                      {"num_samples", ds.num_samples()}, {"horizon", L}, {"state_dim", 7}, {"action_dim", kActionDim},
                      {"fps", r.fps}, {"cameras", cams}, {"stats", manifest.at("stats")}, {"episodes", files}};
  write_text(out / "index.json", index.dump(1) + "\n", r);
}

// ---- .parquet: the subset LeRobot's data files need -------------------------------------
// One row group, one uncompressed PLAIN data page (v1) per column, REQUIRED scalars and
// REQUIRED lists of a fixed length (the standard three-level LIST: repetition levels 0 at a
// row's first element and 1 after, definition level 1 everywhere, both RLE). The footer is
// FileMetaData in Thrift's compact protocol (parquet-format's parquet.thrift).

enum PqType : int32_t { kPqBoolean = 0, kPqInt32 = 1, kPqInt64 = 2, kPqFloat = 4 };

/// One column: `dim` 0 is a scalar per row, > 0 a list of `dim` values per row.
struct PqColumn {
  std::string name;
  PqType type;
  int64_t dim = 0;
  const void* data = nullptr;  ///< rows * max(dim, 1) values (bool: one byte 0 / 1 each)
};

class ThriftCompact {
 public:
  enum : uint8_t { kTrue = 1, kFalse = 2, kI32 = 5, kI64 = 6, kBinary = 8, kList = 9, kStruct = 12 };
  ThriftCompact() { last_.push_back(0); }
  void i32(int16_t id, int32_t v) {
    field(id, kI32);
    varint(zigzag(v));
  }
  void i64(int16_t id, int64_t v) {
    field(id, kI64);
    varint(zigzag(v));
  }
  void str(int16_t id, const std::string& s) {
    field(id, kBinary);
    raw_str(s);
  }
  void begin_struct(int16_t id) {
    field(id, kStruct);
    last_.push_back(0);
  }
  void end_struct() {
    out_ += '\0';
    last_.pop_back();
  }
  void begin_list(int16_t id, uint8_t elem, size_t n) {
    field(id, kList);
    if (n < 15) {
      out_ += static_cast<char>((n << 4) | elem);
    } else {
      out_ += static_cast<char>(0xF0 | elem);
      varint(n);
    }
  }
  void list_i32(int32_t v) { varint(zigzag(v)); }
  void raw_str(const std::string& s) {
    varint(s.size());
    out_ += s;
  }
  void begin_element() { last_.push_back(0); }  ///< a struct inside a list: no field header
  std::string finish() {
    out_ += '\0';  // the top-level struct's stop
    return std::move(out_);
  }

 private:
  static uint64_t zigzag(int64_t v) { return (static_cast<uint64_t>(v) << 1) ^ static_cast<uint64_t>(v >> 63); }
  void varint(uint64_t v) {
    while (v >= 0x80) {
      out_ += static_cast<char>((v & 0x7F) | 0x80);
      v >>= 7;
    }
    out_ += static_cast<char>(v);
  }
  void field(int16_t id, uint8_t type) {
    const int delta = id - last_.back();
    if (delta > 0 && delta <= 15) {
      out_ += static_cast<char>((delta << 4) | type);
    } else {
      out_ += static_cast<char>(type);
      varint(zigzag(id));
    }
    last_.back() = id;
  }
  std::string out_;
  std::vector<int16_t> last_;
};

// RLE runs (the RLE / bit-packing hybrid with RLE runs only) of bit width 1, length-prefixed.
void rle_levels(std::string& page, const std::vector<std::pair<uint64_t, uint8_t>>& runs) {
  std::string body;
  for (const auto& [count, value] : runs) {
    uint64_t h = count << 1;
    while (h >= 0x80) {
      body += static_cast<char>((h & 0x7F) | 0x80);
      h >>= 7;
    }
    body += static_cast<char>(h);
    body += static_cast<char>(value);
  }
  const auto n = static_cast<uint32_t>(body.size());
  for (int i = 0; i < 4; ++i) page += static_cast<char>((n >> (8 * i)) & 0xFF);
  page += body;
}

size_t pq_size(PqType t) { return t == kPqInt64 ? 8 : t == kPqBoolean ? 1 : 4; }

uint64_t write_parquet(const std::string& path, const std::vector<PqColumn>& cols, int64_t rows) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  if (!f) throw std::runtime_error("export: cannot create " + path + ": " + std::strerror(errno));
  std::string file = "PAR1";
  struct Chunk {
    int64_t offset, size, values;
  };
  std::vector<Chunk> chunks;
  for (const auto& c : cols) {
    const int64_t values = rows * std::max<int64_t>(c.dim, 1);
    std::string page;
    if (c.dim > 0 && rows > 0) {
      std::vector<std::pair<uint64_t, uint8_t>> rep;
      for (int64_t r = 0; r < rows; ++r) {
        rep.emplace_back(1, 0);
        if (c.dim > 1) rep.emplace_back(static_cast<uint64_t>(c.dim - 1), 1);
      }
      rle_levels(page, rep);
      rle_levels(page, {{static_cast<uint64_t>(values), 1}});
    }
    const auto* p = static_cast<const uint8_t*>(c.data);
    if (c.type == kPqBoolean) {  // PLAIN booleans: one bit each, LSB first
      std::string bits(static_cast<size_t>((values + 7) / 8), '\0');
      for (int64_t i = 0; i < values; ++i)
        if (p[i] != 0) bits[static_cast<size_t>(i / 8)] = static_cast<char>(bits[static_cast<size_t>(i / 8)] | (1 << (i % 8)));
      page += bits;
    } else {
      page.append(reinterpret_cast<const char*>(p), static_cast<size_t>(values) * pq_size(c.type));
    }
    if (page.size() > 0x7FFFFFFFu) throw std::runtime_error("export: column " + c.name + " over 2 GiB in " + path);
    ThriftCompact h;
    h.i32(1, 0);  // DATA_PAGE
    h.i32(2, static_cast<int32_t>(page.size()));
    h.i32(3, static_cast<int32_t>(page.size()));
    h.begin_struct(5);
    h.i32(1, static_cast<int32_t>(values));
    h.i32(2, 0);  // PLAIN
    h.i32(3, 3);  // RLE
    h.i32(4, 3);
    h.end_struct();
    const std::string header = h.finish();
    chunks.push_back({static_cast<int64_t>(file.size()), static_cast<int64_t>(header.size() + page.size()), values});
    file += header;
    file += page;
  }
  ThriftCompact m;
  m.i32(1, 1);  // version
  size_t elements = 1;
  for (const auto& c : cols) elements += c.dim > 0 ? 3 : 1;
  m.begin_list(2, ThriftCompact::kStruct, elements);
  m.begin_element();
  m.str(4, "schema");
  m.i32(5, static_cast<int32_t>(cols.size()));
  m.end_struct();
  for (const auto& c : cols) {
    m.begin_element();
    if (c.dim == 0) m.i32(1, c.type);
    m.i32(3, 0);  // REQUIRED
    m.str(4, c.name);
    if (c.dim > 0) {
      m.i32(5, 1);
      m.i32(6, 3);  // ConvertedType LIST
      m.begin_struct(10);  // LogicalType LIST
      m.begin_struct(3);
      m.end_struct();
      m.end_struct();
      m.end_struct();
      m.begin_element();
      m.i32(3, 2);  // REPEATED
      m.str(4, "list");
      m.i32(5, 1);
      m.end_struct();
      m.begin_element();
      m.i32(1, c.type);
      m.i32(3, 0);
      m.str(4, "element");
    }
    m.end_struct();
  }
  m.i64(3, rows);
  m.begin_list(4, ThriftCompact::kStruct, 1);
  m.begin_element();
  m.begin_list(1, ThriftCompact::kStruct, cols.size());
  int64_t total = 0;
  for (size_t i = 0; i < cols.size(); ++i) {
    const auto& c = cols[i];
    const Chunk& k = chunks[i];
    total += k.size;
    m.begin_element();
    m.i64(2, k.offset);  // file_offset (deprecated): the first page, as most writers
    m.begin_struct(3);
    m.i32(1, c.type);
    m.begin_list(2, ThriftCompact::kI32, c.dim > 0 ? 2 : 1);
    m.list_i32(0);  // PLAIN
    if (c.dim > 0) m.list_i32(3);  // RLE (levels)
    m.begin_list(3, ThriftCompact::kBinary, c.dim > 0 ? 3 : 1);
    m.raw_str(c.name);
    if (c.dim > 0) {
      m.raw_str("list");
      m.raw_str("element");
    }
    m.i32(4, 0);  // UNCOMPRESSED
    m.i64(5, k.values);
    m.i64(6, k.size);
    m.i64(7, k.size);
    m.i64(9, k.offset);
    m.end_struct();
    m.end_struct();
  }
  m.i64(2, total);
  m.i64(3, rows);
  m.end_struct();
  m.str(6, "gap-stack gap-train export");
  const std::string meta = m.finish();
  file += meta;
  const auto n = static_cast<uint32_t>(meta.size());
  for (int i = 0; i < 4; ++i) file += static_cast<char>((n >> (8 * i)) & 0xFF);
  file += "PAR1";
  f.write(file.data(), static_cast<std::streamsize>(file.size()));
  f.close();
  if (!f) throw std::runtime_error("export: cannot write " + path);
  return file.size();
}

json feature(const char* dtype, std::vector<int64_t> shape, json names = nullptr) {
  return {{"dtype", dtype}, {"shape", shape}, {"names", std::move(names)}};
}

// mean / std / min / max per dimension over every frame, as LeRobot's meta/stats.json.
json column_stats(const float* p, int64_t rows, int dim, int64_t stride) {
  std::vector<double> sum(static_cast<size_t>(dim)), sq(sum.size()), lo(sum.size(), INFINITY), hi(sum.size(), -INFINITY);
  for (int64_t i = 0; i < rows; ++i)
    for (int d = 0; d < dim; ++d) {
      const double v = p[i * stride + d];
      sum[static_cast<size_t>(d)] += v;
      sq[static_cast<size_t>(d)] += v * v;
      lo[static_cast<size_t>(d)] = std::min(lo[static_cast<size_t>(d)], v);
      hi[static_cast<size_t>(d)] = std::max(hi[static_cast<size_t>(d)], v);
    }
  json mean = json::array(), sd = json::array(), mn = json::array(), mx = json::array();
  const double n = std::max<double>(1.0, static_cast<double>(rows));
  for (size_t d = 0; d < sum.size(); ++d) {
    const double m = sum[d] / n;
    mean.push_back(m);
    sd.push_back(std::sqrt(std::max(0.0, sq[d] / n - m * m)));
    mn.push_back(rows > 0 ? lo[d] : 0.0);
    mx.push_back(rows > 0 ? hi[d] : 0.0);
  }
  return {{"mean", mean}, {"std", sd}, {"min", mn}, {"max", mx}};
}

void write_video(const Dataset& ds, size_t c, const EpisodeInfo& ep, const fs::path& path, double fps) {
  const auto& cam = ds.cameras()[c];
  cv::VideoWriter w(path.string(), cv::VideoWriter::fourcc('m', 'p', '4', 'v'), fps, cv::Size(cam.width, cam.height), true);
  if (!w.isOpened())
    throw std::runtime_error("export: OpenCV cannot write " + path.string() + " (mp4v): export with --no-videos");
  const size_t px = static_cast<size_t>(cam.height) * static_cast<size_t>(cam.width) * 3;
  cv::Mat bgr;
  for (int64_t i = ep.start; i < ep.start + ep.length; ++i) {
    const cv::Mat rgb(cam.height, cam.width, CV_8UC3, const_cast<uint8_t*>(ds.images(c) + static_cast<size_t>(i) * px));
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    w.write(bgr);
  }
  w.release();
  std::error_code ec;
  if (fs::file_size(path, ec) == 0 || ec) throw std::runtime_error("export: OpenCV wrote no video to " + path.string());
}

void export_lerobot(const Dataset& ds, const fs::path& out, const ExportOptions& o, ExportReport& r) {
  const int64_t L = ds.horizon();
  const size_t n_ep = ds.episodes().size();
  std::map<std::string, int64_t> task_index;
  for (const auto& ep : ds.episodes()) task_index.emplace(ep.task, static_cast<int64_t>(task_index.size()));
  fs::create_directories(out / "meta");
  std::string episodes_jsonl, tasks_jsonl;
  for (const auto& [task, i] : task_index) tasks_jsonl += json{{"task_index", i}, {"task", task}}.dump() + "\n";
  // The per-frame columns LeRobot has (index, frame_index, ...) are built per episode.
  std::vector<float> action0, timestamp;
  std::vector<int64_t> frame_index, episode_index, index, task_col;
  std::vector<uint8_t> done;
  for (size_t e = 0; e < n_ep; ++e) {
    const auto& ep = ds.episodes()[e];
    const int64_t s = ep.start, T = ep.length;
    const fs::path chunk = chunk_name(e / static_cast<size_t>(o.chunk_size));
    action0.resize(static_cast<size_t>(T * kActionDim));
    for (int64_t i = 0; i < T; ++i)
      std::memcpy(&action0[static_cast<size_t>(i * kActionDim)], ds.action() + (s + i) * L * kActionDim, kActionDim * sizeof(float));
    timestamp.resize(static_cast<size_t>(T));
    frame_index.resize(timestamp.size());
    episode_index.assign(timestamp.size(), static_cast<int64_t>(e));
    index.resize(timestamp.size());
    task_col.assign(timestamp.size(), task_index.at(ep.task));
    done.assign(timestamp.size(), 0);
    done.back() = 1;
    for (int64_t i = 0; i < T; ++i) {
      timestamp[static_cast<size_t>(i)] = static_cast<float>(static_cast<double>(ds.utime()[s + i] - ds.utime()[s]) * 1e-6);
      frame_index[static_cast<size_t>(i)] = i;
      index[static_cast<size_t>(i)] = s + i;
    }
    std::vector<PqColumn> cols{{"observation.state", kPqFloat, 7, ds.state() + s * 7},
                               {"action", kPqFloat, kActionDim, action0.data()},
                               {"action_chunk", kPqFloat, L * kActionDim, ds.action() + s * L * kActionDim},
                               {"timestamp", kPqFloat, 0, timestamp.data()},
                               {"frame_index", kPqInt64, 0, frame_index.data()},
                               {"episode_index", kPqInt64, 0, episode_index.data()},
                               {"index", kPqInt64, 0, index.data()},
                               {"task_index", kPqInt64, 0, task_col.data()},
                               {"next.done", kPqBoolean, 0, done.data()},
                               {"utime", kPqInt64, 0, ds.utime() + s},
                               {"rho", kPqFloat, 0, ds.rho() + s},
                               {"cpd", kPqBoolean, 0, ds.cpd() + s},
                               {"expert_phase", kPqInt32, 0, ds.expert_phase() + s}};
    if (ds.ee_quat() != nullptr) cols.push_back({"observation.ee_quat", kPqFloat, 4, ds.ee_quat() + s * 4});
    for (size_t c = 0; c < ds.cameras().size() && o.videos; ++c) {
      const fs::path dir = out / "videos" / chunk / ("observation.images." + ds.cameras()[c].name);
      fs::create_directories(dir);
      write_video(ds, c, ep, dir / episode_name(e, ".mp4"), r.fps);
      ++r.files;
      r.bytes += fs::file_size(dir / episode_name(e, ".mp4"));
    }
    fs::create_directories(out / "data" / chunk);
    r.bytes += write_parquet((out / "data" / chunk / episode_name(e, ".parquet")).string(), cols, T);
    ++r.files;
    json row = {{"episode_index", e}, {"tasks", {ep.task}}, {"length", T}, {"gap", episode_row(ep)}};
    episodes_jsonl += row.dump() + "\n";
  }
  json features = {
      {"observation.state", feature("float32", {7}, {"x", "y", "z", "theta_x", "theta_y", "theta_z", "gripper"})},
      {"action", feature("float32", {kActionDim}, {"x", "y", "z", "qw", "qx", "qy", "qz", "gripper"})},
      {"action_chunk", feature("float32", {L * kActionDim})},  // row-major (L, 8)
      {"timestamp", feature("float32", {1})}, {"frame_index", feature("int64", {1})},
      {"episode_index", feature("int64", {1})}, {"index", feature("int64", {1})}, {"task_index", feature("int64", {1})},
      {"next.done", feature("bool", {1})}, {"utime", feature("int64", {1})}, {"rho", feature("float32", {1})},
      {"cpd", feature("bool", {1})}, {"expert_phase", feature("int32", {1})}};
  if (ds.ee_quat() != nullptr) features["observation.ee_quat"] = feature("float32", {4}, {"qw", "qx", "qy", "qz"});
  for (const auto& cam : ds.cameras()) {
    if (!o.videos) break;  // --no-videos: no camera features (--format npz has the frames)
    json f = feature("video", {cam.height, cam.width, 3}, {"height", "width", "channels"});
    f["info"] = {{"video.fps", r.fps}, {"video.height", cam.height}, {"video.width", cam.width}, {"video.channels", 3},
                 {"video.codec", "mp4v"}, {"video.pix_fmt", "yuv420p"}, {"video.is_depth_map", false}, {"has_audio", false}};
    features["observation.images." + cam.name] = f;
  }
  const size_t chunks = n_ep == 0 ? 0 : (n_ep - 1) / static_cast<size_t>(o.chunk_size) + 1;
  const json info = {{"codebase_version", "v2.0"},
                     {"robot_type", "gap6"}, {"total_episodes", n_ep}, {"total_frames", ds.num_samples()},
                     {"total_tasks", task_index.size()}, {"total_videos", o.videos ? n_ep * ds.cameras().size() : 0},
                     {"total_chunks", chunks}, {"chunks_size", o.chunk_size}, {"fps", r.fps},
                     {"splits", {{"train", "0:" + std::to_string(n_ep)}}},
                     {"data_path", "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"},
                     {"video_path", o.videos ? json("videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4") : json(nullptr)},
                     {"features", features}};
  const int64_t N = ds.num_samples();
  std::vector<float> first_step(static_cast<size_t>(N * kActionDim));
  for (int64_t i = 0; i < N; ++i)
    std::memcpy(&first_step[static_cast<size_t>(i * kActionDim)], ds.action() + i * L * kActionDim, kActionDim * sizeof(float));
  const json stats = {{"observation.state", column_stats(ds.state(), N, 7, 7)},
                      {"action", column_stats(first_step.data(), N, kActionDim, kActionDim)}};
  write_text(out / "meta" / "info.json", info.dump(4) + "\n", r);
  write_text(out / "meta" / "episodes.jsonl", episodes_jsonl, r);
  write_text(out / "meta" / "tasks.jsonl", tasks_jsonl, r);
  write_text(out / "meta" / "stats.json", stats.dump(4) + "\n", r);
}

}  // namespace

uint64_t write_npz(const std::string& path, const std::vector<NpyArray>& arrays) {
  ZipWriter z(path);
  for (const auto& a : arrays) z.add(a.name + ".npy", npy_header(a), a.data, a.bytes);
  return z.finish();
}

std::string ExportReport::to_json() const {
  return json{{"format", format}, {"out", out}, {"episodes", episodes}, {"frames", frames},
              {"files", files}, {"bytes", bytes}, {"fps", fps}}.dump();
}

ExportReport export_dataset(const std::string& data_dir, const std::string& out_dir, const ExportOptions& o) {
  if (o.format != "npz" && o.format != "lerobot")
    throw std::invalid_argument("export: unknown format '" + o.format + "' (npz or lerobot)");
  if (o.chunk_size < 1) throw std::invalid_argument("export: chunk size must be >= 1");
  if (out_dir.empty()) throw std::invalid_argument("export: no output directory");
  fs::path out = fs::path(out_dir).lexically_normal();
  if (!out.has_filename()) out = out.parent_path();  // "dir/"
  if (out.empty() || out.filename() == "." || out.filename() == "..")
    throw std::invalid_argument("export: --out must name a new directory, got '" + out_dir + "'");
  std::error_code ec;
  if (fs::exists(out, ec) && !(fs::is_directory(out, ec) && fs::is_empty(out, ec)))
    throw std::invalid_argument("export: " + out.string() + " exists and is not an empty directory: choose another --out");
  const Dataset ds = Dataset::open(data_dir);
  if (o.format == "lerobot" && o.videos)
    for (const auto& c : ds.cameras())
      if (c.width % 2 != 0 || c.height % 2 != 0)  // the encoder would drop the odd row / column
        throw std::invalid_argument("export: camera " + c.name + " is " + std::to_string(c.width) + "x" +
                                    std::to_string(c.height) + ", mp4 needs even sizes: --no-videos (no cameras) or --format npz");
  ExportReport r;
  r.format = o.format;
  r.out = out.string();
  r.episodes = ds.episodes().size();
  r.frames = ds.num_samples();
  r.fps = dataset_fps(ds);
  // Everything goes under a temporary name beside OUT, renamed at the end.
  const fs::path parent = out.has_parent_path() ? out.parent_path() : fs::path(".");
  if (!fs::is_directory(parent, ec)) throw std::runtime_error("export: no directory " + parent.string() + " for --out");
  const fs::path tmp = parent / ("." + out.filename().string() + ".tmp-" + std::to_string(::getpid()));
  fs::remove_all(tmp, ec);
  try {
    if (!fs::create_directory(tmp, ec) || ec) throw std::runtime_error("export: cannot create " + tmp.string() + ": " + ec.message());
    if (o.format == "npz")
      export_npz(ds, tmp, r);
    else
      export_lerobot(ds, tmp, o, r);
    if (fs::exists(out, ec)) fs::remove(out);  // the empty directory checked above
    fs::rename(tmp, out);
  } catch (...) {
    fs::remove_all(tmp, ec);
    throw;
  }
  return r;
}

}  // namespace gap::trainer
