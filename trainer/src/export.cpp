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
    std::vector<NpyArray> a{view("observation.state", "<f4", {T, 7}, ds.state() + s * 7),
                            view("action", "<f4", {T, kActionDim}, action0.data()),
                            view("action_chunk", "<f4", {T, L, kActionDim}, ds.action() + s * L * kActionDim),
                            view("timestamp", "<f4", {T}, timestamp.data()),
                            view("frame_index", "<i8", {T}, frame_index.data()),
                            view("episode_index", "<i8", {T}, episode_index.data()), view("index", "<i8", {T}, index.data()),
                            view("task_index", "<i8", {T}, task_col.data()), view("next.done", "|b1", {T}, done.data()),
                            view("utime", "<i8", {T}, ds.utime() + s), view("rho", "<f4", {T}, ds.rho() + s),
                            view("cpd", "|u1", {T}, ds.cpd() + s), view("expert_phase", "<i4", {T}, ds.expert_phase() + s)};
    if (ds.ee_quat() != nullptr) a.push_back(view("observation.ee_quat", "<f4", {T, 4}, ds.ee_quat() + s * 4));
    for (size_t c = 0; c < ds.cameras().size(); ++c) {
      const auto& cam = ds.cameras()[c];
      const std::string key = "observation.images." + cam.name;
      if (o.videos) {
        const fs::path dir = out / "videos" / chunk / key;
        fs::create_directories(dir);
        write_video(ds, c, ep, dir / episode_name(e, ".mp4"), r.fps);
        ++r.files;
        r.bytes += fs::file_size(dir / episode_name(e, ".mp4"));
      } else {
        const int64_t px = int64_t{cam.height} * cam.width * 3;
        a.push_back(view(key, "|u1", {T, cam.height, cam.width, 3}, ds.images(c) + s * px));
      }
    }
    fs::create_directories(out / "data" / chunk);
    r.bytes += write_npz((out / "data" / chunk / episode_name(e, ".npz")).string(), a);
    ++r.files;
    json row = {{"episode_index", e}, {"tasks", {ep.task}}, {"length", T}, {"gap", episode_row(ep)}};
    episodes_jsonl += row.dump() + "\n";
  }
  json features = {
      {"observation.state", feature("float32", {7}, {"x", "y", "z", "theta_x", "theta_y", "theta_z", "gripper"})},
      {"action", feature("float32", {kActionDim}, {"x", "y", "z", "qw", "qx", "qy", "qz", "gripper"})},
      {"action_chunk", feature("float32", {L, kActionDim})},
      {"timestamp", feature("float32", {1})}, {"frame_index", feature("int64", {1})},
      {"episode_index", feature("int64", {1})}, {"index", feature("int64", {1})}, {"task_index", feature("int64", {1})},
      {"next.done", feature("bool", {1})}, {"utime", feature("int64", {1})}, {"rho", feature("float32", {1})},
      {"cpd", feature("uint8", {1})}, {"expert_phase", feature("int32", {1})}};
  if (ds.ee_quat() != nullptr) features["observation.ee_quat"] = feature("float32", {4}, {"qw", "qx", "qy", "qz"});
  for (const auto& cam : ds.cameras()) {
    json f = feature(o.videos ? "video" : "uint8", {cam.height, cam.width, 3}, {"height", "width", "channels"});
    if (o.videos)
      f["info"] = {{"video.fps", r.fps}, {"video.height", cam.height}, {"video.width", cam.width}, {"video.channels", 3},
                   {"video.codec", "mp4v"}, {"video.pix_fmt", "yuv420p"}, {"video.is_depth_map", false}, {"has_audio", false}};
    features["observation.images." + cam.name] = f;
  }
  const size_t chunks = n_ep == 0 ? 0 : (n_ep - 1) / static_cast<size_t>(o.chunk_size) + 1;
  const json info = {{"codebase_version", "v2.0"}, {"gap_export", "lerobot-style: data files are .npz, not parquet (docs/python.md)"},
                     {"robot_type", "gap6"}, {"total_episodes", n_ep}, {"total_frames", ds.num_samples()},
                     {"total_tasks", task_index.size()}, {"total_videos", o.videos ? n_ep * ds.cameras().size() : 0},
                     {"total_chunks", chunks}, {"chunks_size", o.chunk_size}, {"fps", r.fps},
                     {"splits", {{"train", "0:" + std::to_string(n_ep)}}},
                     {"data_path", "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.npz"},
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
                                    std::to_string(c.height) + ", mp4 needs even sizes: export with --no-videos");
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
