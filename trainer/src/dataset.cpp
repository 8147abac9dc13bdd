// The gap dataset format: raw arrays + manifest.json (see dataset.hpp, docs/dataset-format.md).
#include "gap/trainer/dataset.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace gap::trainer {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr const char* kFormat = "gap-dataset";

std::string camera_file(const std::string& name) { return "camera_" + name + ".u8"; }

// Buffered append-only file that throws on any I/O error.
class OutFile {
 public:
  explicit OutFile(const fs::path& p) : path_(p.string()) {
    f_ = std::fopen(path_.c_str(), "wb");
    if (f_ == nullptr) throw std::runtime_error("cannot create " + path_ + ": " + std::strerror(errno));
    std::setvbuf(f_, nullptr, _IOFBF, 1 << 20);
  }
  ~OutFile() {
    if (f_ != nullptr) std::fclose(f_);
  }
  OutFile(const OutFile&) = delete;
  OutFile& operator=(const OutFile&) = delete;
  void write(const void* data, size_t bytes) {
    if (bytes > 0 && std::fwrite(data, 1, bytes, f_) != bytes)
      throw std::runtime_error("write failed: " + path_ + ": " + std::strerror(errno));
  }
  void close() {
    if (f_ != nullptr && std::fclose(f_) != 0) {
      f_ = nullptr;
      throw std::runtime_error("close failed: " + path_);
    }
    f_ = nullptr;
  }

 private:
  std::string path_;
  std::FILE* f_ = nullptr;
};

void write_text_atomic(const fs::path& p, const std::string& text) {
  const fs::path tmp = p.string() + ".tmp";
  {
    OutFile f(tmp);
    f.write(text.data(), text.size());
    f.close();
  }
  fs::rename(tmp, p);
}

// Running sums per dimension (double: millions of float samples).
struct Moments {
  std::vector<double> s, s2;
  double n = 0;
  explicit Moments(size_t d = 0) : s(d, 0.0), s2(d, 0.0) {}
  void add(const float* x) {
    for (size_t i = 0; i < s.size(); ++i) {
      s[i] += x[i];
      s2[i] += static_cast<double>(x[i]) * x[i];
    }
    n += 1;
  }
  void merge(const Moments& o) {
    for (size_t i = 0; i < s.size(); ++i) {
      s[i] += o.s[i];
      s2[i] += o.s2[i];
    }
    n += o.n;
  }
  NormStats stats() const {
    NormStats r;
    for (size_t i = 0; i < s.size(); ++i) {
      const double m = n > 0 ? s[i] / n : 0.0;
      const double v = n > 0 ? std::max(0.0, s2[i] / n - m * m) : 1.0;
      r.mean.push_back(static_cast<float>(m));
      r.std.push_back(static_cast<float>(std::max(std::sqrt(v), 1e-6)));
    }
    return r;
  }
};

uint64_t mix64(uint64_t x) {  // splitmix64 finaliser
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

uint64_t fnv1a(const std::string& s) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
  return h;
}

json stats_json(const NormStats& s) { return json{{"mean", s.mean}, {"std", s.std}}; }
NormStats stats_from(const json& j) {
  NormStats s;
  s.mean = j.at("mean").get<std::vector<float>>();
  s.std = j.at("std").get<std::vector<float>>();
  return s;
}

}  // namespace

// ---------------------------------------------------------------- writer

struct DatasetWriter::Impl {
  fs::path dir;
  std::vector<CameraSpec> cameras;
  int horizon = 0;
  double val_fraction = 0.1;
  uint64_t split_seed = 0;
  OutFile utime, state, action, phase, rho, cpd;
  std::unique_ptr<OutFile> ee_quat;  // opened by the first episode that has it
  bool have_quat = false, decided_quat = false;
  std::vector<std::unique_ptr<OutFile>> images;
  std::vector<Moments> m_state, m_delta, m_action;  // per episode

  Impl(const fs::path& d)
      : dir(d),
        utime(d / "utime.i64"),
        state(d / "state.f32"),
        action(d / "action.f32"),
        phase(d / "expert_phase.i32"),
        rho(d / "rho.f32"),
        cpd(d / "cpd.u8") {}
};

static fs::path prepare_dir(const std::string& dir) {
  fs::create_directories(dir);
  fs::remove(fs::path(dir) / "manifest.json");  // unfinished until finish() writes it again
  return fs::path(dir);
}

DatasetWriter::DatasetWriter(const std::string& dir, std::vector<CameraSpec> cameras, int horizon,
                             double val_fraction, uint64_t split_seed) {
  if (horizon < 1) throw std::runtime_error("dataset: horizon must be >= 1");
  for (const auto& c : cameras)
    if (c.width < 1 || c.height < 1 || c.name.empty())
      throw std::runtime_error("dataset: bad camera spec '" + c.name + "'");
  impl_ = std::make_unique<Impl>(prepare_dir(dir));
  impl_->cameras = std::move(cameras);
  impl_->horizon = horizon;
  impl_->val_fraction = val_fraction;
  impl_->split_seed = split_seed;
  for (const auto& c : impl_->cameras)
    impl_->images.push_back(std::make_unique<OutFile>(impl_->dir / camera_file(c.name)));
}

DatasetWriter::~DatasetWriter() = default;

void DatasetWriter::add_episode(const EpisodeData& e) {
  const size_t t = e.utime.size();
  const size_t l = static_cast<size_t>(impl_->horizon);
  if (t == 0 || e.state.size() != t || e.expert_phase.size() != t || e.action.size() != t * l * kActionDim ||
      e.images.size() != impl_->cameras.size() || (!e.ee_quat.empty() && e.ee_quat.size() != t))
    throw std::invalid_argument("dataset: episode arrays disagree in length");
  if (!impl_->decided_quat) {
    impl_->decided_quat = true;
    impl_->have_quat = !e.ee_quat.empty();
    if (impl_->have_quat) impl_->ee_quat = std::make_unique<OutFile>(impl_->dir / "ee_quat.f32");
  } else if (impl_->have_quat != !e.ee_quat.empty()) {
    throw std::invalid_argument("dataset: every episode must have ee_quat, or none");
  }
  for (size_t c = 0; c < impl_->cameras.size(); ++c) {
    const auto& spec = impl_->cameras[c];
    if (e.images[c].size() != t * static_cast<size_t>(spec.width) * static_cast<size_t>(spec.height) * 3)
      throw std::invalid_argument("dataset: camera '" + spec.name + "' has the wrong image size");
  }
  impl_->utime.write(e.utime.data(), t * sizeof(int64_t));
  impl_->state.write(e.state.data(), t * sizeof(State7));
  if (impl_->have_quat) impl_->ee_quat->write(e.ee_quat.data(), t * sizeof(e.ee_quat[0]));
  impl_->action.write(e.action.data(), e.action.size() * sizeof(float));
  impl_->phase.write(e.expert_phase.data(), t * sizeof(int32_t));
  const std::vector<float> zeros(t, 0.0f);
  const std::vector<uint8_t> none(t, 0);
  impl_->rho.write(zeros.data(), t * sizeof(float));
  impl_->cpd.write(none.data(), t);
  for (size_t c = 0; c < impl_->cameras.size(); ++c) impl_->images[c]->write(e.images[c].data(), e.images[c].size());

  Moments ms(kStateDim), md(kStateDim), ma(kActionDim);
  for (size_t i = 0; i < t; ++i) {
    ms.add(e.state[i].data());
    if (i > 0) {
      float d[kStateDim];
      for (int k = 0; k < kStateDim; ++k) d[k] = e.state[i][static_cast<size_t>(k)] - e.state[i - 1][static_cast<size_t>(k)];
      md.add(d);
    }
    for (size_t j = 0; j < l; ++j) ma.add(&e.action[(i * l + j) * kActionDim]);
  }
  impl_->m_state.push_back(ms);
  impl_->m_delta.push_back(md);
  impl_->m_action.push_back(ma);

  EpisodeInfo info = e.info;
  info.start = samples_;
  info.length = static_cast<int64_t>(t);
  episodes_.push_back(info);
  samples_ += static_cast<int64_t>(t);
}

void DatasetWriter::finish(const std::string& report_json) {
  impl_->utime.close();
  impl_->state.close();
  if (impl_->ee_quat) impl_->ee_quat->close();
  impl_->action.close();
  impl_->phase.close();
  impl_->rho.close();
  impl_->cpd.close();
  for (auto& f : impl_->images) f->close();

  // Split by episode, from a hash of what identifies it: independent of the order of the logs.
  std::vector<double> u(episodes_.size());
  size_t n_val = 0;
  for (size_t i = 0; i < episodes_.size(); ++i) {
    const auto& e = episodes_[i];
    const uint64_t h = mix64(impl_->split_seed ^ mix64(fnv1a(e.task) ^ mix64(static_cast<uint64_t>(e.seed)) ^
                                                       mix64(static_cast<uint64_t>(e.episode) + 0x51ull)));
    u[i] = static_cast<double>(h >> 11) / 9007199254740992.0;
    episodes_[i].split = u[i] < impl_->val_fraction ? "val" : "train";
    n_val += episodes_[i].split == "val" ? 1 : 0;
  }
  if (n_val == 0 && episodes_.size() >= 2 && impl_->val_fraction > 0)
    episodes_[static_cast<size_t>(std::min_element(u.begin(), u.end()) - u.begin())].split = "val";
  if (n_val == episodes_.size() && !episodes_.empty())  // never leave no training data
    episodes_[static_cast<size_t>(std::max_element(u.begin(), u.end()) - u.begin())].split = "train";

  Moments ms(kStateDim), md(kStateDim), ma(kActionDim);
  for (size_t i = 0; i < episodes_.size(); ++i) {
    if (episodes_[i].split != "train") continue;
    ms.merge(impl_->m_state[i]);
    md.merge(impl_->m_delta[i]);
    ma.merge(impl_->m_action[i]);
  }
  json cams = json::array();
  for (const auto& c : impl_->cameras)
    cams.push_back({{"name", c.name}, {"channel", c.channel}, {"width", c.width}, {"height", c.height},
                    {"file", camera_file(c.name)}, {"shape", {samples_, c.height, c.width, 3}}, {"dtype", "u8"}});
  json eps = json::array();
  for (const auto& e : episodes_)
    eps.push_back({{"start", e.start}, {"length", e.length}, {"task", e.task}, {"seed", e.seed},
                   {"episode", e.episode}, {"success", e.success}, {"placement", e.placement},
                   {"perturbation", e.perturbation}, {"source", e.source}, {"split", e.split},
                   {"phase_names", e.phase_names}});
  const int64_t l = impl_->horizon;
  json m = {
      {"format", kFormat},
      {"version", kDatasetVersion},
      {"num_samples", samples_},
      {"state_dim", kStateDim},
      {"action_dim", kActionDim},
      {"horizon", l},
      {"byte_order", "little"},
      {"arrays",
       {{"utime", {{"file", "utime.i64"}, {"dtype", "i64"}, {"shape", {samples_}}}},
        {"state", {{"file", "state.f32"}, {"dtype", "f32"}, {"shape", {samples_, kStateDim}}}},
        {"action", {{"file", "action.f32"}, {"dtype", "f32"}, {"shape", {samples_, l, kActionDim}}}},
        {"expert_phase", {{"file", "expert_phase.i32"}, {"dtype", "i32"}, {"shape", {samples_}}}},
        {"rho", {{"file", "rho.f32"}, {"dtype", "f32"}, {"shape", {samples_}}}},
        {"cpd", {{"file", "cpd.u8"}, {"dtype", "u8"}, {"shape", {samples_}}}}}},
      {"cameras", cams},
      {"episodes", eps},
      {"stats", {{"state", stats_json(ms.stats())}, {"delta_state", stats_json(md.stats())},
                 {"action", stats_json(ma.stats())}, {"over", "train split"}}},
      {"build", report_json.empty() ? json::object() : json::parse(report_json)},
      {"phases", nullptr}};
  if (impl_->have_quat)
    m["arrays"]["ee_quat"] = {{"file", "ee_quat.f32"}, {"dtype", "f32"}, {"shape", {samples_, 4}}};
  else
    fs::remove(impl_->dir / "ee_quat.f32");  // a stale one from an earlier build in this directory
  write_text_atomic(impl_->dir / "manifest.json", m.dump(1));
}

// ---------------------------------------------------------------- reader

namespace {

struct Mapped {
  const uint8_t* p = nullptr;
  size_t size = 0;
  Mapped() = default;
  Mapped(const Mapped&) = delete;
  Mapped& operator=(const Mapped&) = delete;
  ~Mapped() {
    if (p != nullptr) ::munmap(const_cast<uint8_t*>(p), size);
  }
  void map(const fs::path& path, size_t expected) {
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) throw std::runtime_error("dataset: cannot open " + path.string());
    struct stat st {};
    ::fstat(fd, &st);
    if (static_cast<size_t>(st.st_size) != expected) {
      ::close(fd);
      throw std::runtime_error("dataset: " + path.string() + " has " + std::to_string(st.st_size) +
                               " bytes, the manifest says " + std::to_string(expected));
    }
    size = expected;
    if (size > 0) {
      void* m = ::mmap(nullptr, size, PROT_READ, MAP_SHARED, fd, 0);
      if (m == MAP_FAILED) {
        ::close(fd);
        throw std::runtime_error("dataset: cannot map " + path.string());
      }
      p = static_cast<const uint8_t*>(m);
    }
    ::close(fd);
  }
};

}  // namespace

struct Dataset::Impl {
  std::string dir, manifest;
  int64_t n = 0;
  int horizon = 0;
  std::vector<CameraSpec> cameras;
  std::vector<EpisodeInfo> episodes;
  NormStats s_state, s_delta, s_action;
  Mapped utime, state, action, phase, rho, cpd, ee_quat;
  bool have_quat = false;
  std::vector<std::unique_ptr<Mapped>> images;
};

Dataset::Dataset() : impl_(std::make_unique<Impl>()) {}
Dataset::Dataset(Dataset&&) noexcept = default;
Dataset& Dataset::operator=(Dataset&&) noexcept = default;
Dataset::~Dataset() = default;

Dataset Dataset::open(const std::string& dir) {
  Dataset d;
  Impl& x = *d.impl_;
  x.dir = dir;
  const fs::path root(dir);
  std::ifstream in(root / "manifest.json");
  if (!in) throw std::runtime_error("dataset: no manifest.json in " + dir + " (not a dataset, or unfinished)");
  std::stringstream ss;
  ss << in.rdbuf();
  x.manifest = ss.str();
  try {
    const json m = json::parse(x.manifest);
    if (m.at("format") != kFormat) throw std::runtime_error("dataset: not a gap dataset: " + dir);
    if (m.at("version").get<int>() != kDatasetVersion)
      throw std::runtime_error("dataset: unsupported version " + m.at("version").dump());
    x.n = m.at("num_samples").get<int64_t>();
    x.horizon = m.at("horizon").get<int>();
    if (x.n < 0 || x.horizon < 1 || m.at("state_dim") != kStateDim || m.at("action_dim") != kActionDim)
      throw std::runtime_error("dataset: bad shapes in manifest");
    for (const auto& c : m.at("cameras"))
      x.cameras.push_back({c.at("name").get<std::string>(), c.at("channel").get<std::string>(),
                           c.at("width").get<int>(), c.at("height").get<int>()});
    int64_t next = 0;
    for (const auto& e : m.at("episodes")) {
      EpisodeInfo i;
      i.start = e.at("start").get<int64_t>();
      i.length = e.at("length").get<int64_t>();
      if (i.start != next || i.length < 1) throw std::runtime_error("dataset: episode table is not contiguous");
      next += i.length;
      i.task = e.at("task").get<std::string>();
      i.seed = e.at("seed").get<int64_t>();
      i.episode = e.at("episode").get<int64_t>();
      i.success = e.at("success").get<bool>();
      i.placement = e.at("placement").get<std::string>();
      i.perturbation = e.at("perturbation").get<std::string>();
      i.source = e.at("source").get<std::string>();
      i.split = e.at("split").get<std::string>();
      i.phase_names = e.at("phase_names").get<std::vector<std::string>>();
      x.episodes.push_back(std::move(i));
    }
    if (next != x.n) throw std::runtime_error("dataset: episodes do not cover num_samples");
    const auto& st = m.at("stats");
    x.s_state = stats_from(st.at("state"));
    x.s_delta = stats_from(st.at("delta_state"));
    x.s_action = stats_from(st.at("action"));
    x.have_quat = m.contains("arrays") && m.at("arrays").contains("ee_quat");
  } catch (const json::exception& e) {
    throw std::runtime_error(std::string("dataset: bad manifest: ") + e.what());
  }
  const auto n = static_cast<size_t>(x.n);
  x.utime.map(root / "utime.i64", n * 8);
  x.state.map(root / "state.f32", n * kStateDim * 4);
  if (x.have_quat) x.ee_quat.map(root / "ee_quat.f32", n * 4 * 4);
  x.action.map(root / "action.f32", n * static_cast<size_t>(x.horizon) * kActionDim * 4);
  x.phase.map(root / "expert_phase.i32", n * 4);
  x.rho.map(root / "rho.f32", n * 4);
  x.cpd.map(root / "cpd.u8", n);
  for (const auto& c : x.cameras) {
    x.images.push_back(std::make_unique<Mapped>());
    x.images.back()->map(root / camera_file(c.name),
                         n * static_cast<size_t>(c.width) * static_cast<size_t>(c.height) * 3);
  }
  return d;
}

int64_t Dataset::num_samples() const noexcept { return impl_->n; }
int Dataset::horizon() const noexcept { return impl_->horizon; }
const std::vector<CameraSpec>& Dataset::cameras() const noexcept { return impl_->cameras; }
const std::vector<EpisodeInfo>& Dataset::episodes() const noexcept { return impl_->episodes; }
const NormStats& Dataset::state_stats() const noexcept { return impl_->s_state; }
const NormStats& Dataset::delta_stats() const noexcept { return impl_->s_delta; }
const NormStats& Dataset::action_stats() const noexcept { return impl_->s_action; }
const int64_t* Dataset::utime() const noexcept { return reinterpret_cast<const int64_t*>(impl_->utime.p); }
const float* Dataset::state() const noexcept { return reinterpret_cast<const float*>(impl_->state.p); }
const float* Dataset::ee_quat() const noexcept {
  return impl_->have_quat ? reinterpret_cast<const float*>(impl_->ee_quat.p) : nullptr;
}
const float* Dataset::action() const noexcept { return reinterpret_cast<const float*>(impl_->action.p); }
const int32_t* Dataset::expert_phase() const noexcept { return reinterpret_cast<const int32_t*>(impl_->phase.p); }
const float* Dataset::rho() const noexcept { return reinterpret_cast<const float*>(impl_->rho.p); }
const uint8_t* Dataset::cpd() const noexcept { return impl_->cpd.p; }
const uint8_t* Dataset::images(size_t c) const noexcept { return impl_->images.at(c)->p; }
const std::string& Dataset::manifest_text() const noexcept { return impl_->manifest; }
const std::string& Dataset::dir() const noexcept { return impl_->dir; }

std::vector<State7> Dataset::episode_states(size_t e) const {
  const auto& ep = impl_->episodes.at(e);
  std::vector<State7> s(static_cast<size_t>(ep.length));
  std::memcpy(s.data(), state() + ep.start * kStateDim, s.size() * sizeof(State7));
  return s;
}

void write_phase_labels(const std::string& dir, const std::vector<float>& rho,
                        const std::vector<uint8_t>& cpd, const std::string& phases_json) {
  const fs::path root(dir);
  std::ifstream in(root / "manifest.json");
  if (!in) throw std::runtime_error("dataset: no manifest.json in " + dir);
  std::stringstream ss;
  ss << in.rdbuf();
  json m = json::parse(ss.str(), nullptr, false);
  if (m.is_discarded()) throw std::runtime_error("dataset: bad manifest in " + dir);
  const auto n = m.value("num_samples", int64_t{-1});
  if (n != static_cast<int64_t>(rho.size()) || n != static_cast<int64_t>(cpd.size()))
    throw std::runtime_error("dataset: rho/cpd length does not match num_samples");
  for (const auto& [name, data, bytes] :
       {std::tuple<const char*, const void*, size_t>{"rho.f32", rho.data(), rho.size() * 4},
        std::tuple<const char*, const void*, size_t>{"cpd.u8", cpd.data(), cpd.size()}}) {
    const fs::path tmp = root / (std::string(name) + ".tmp");
    {
      OutFile f(tmp);
      f.write(data, bytes);
      f.close();
    }
    fs::rename(tmp, root / name);
  }
  m["phases"] = phases_json.empty() ? json::object() : json::parse(phases_json);
  write_text_atomic(root / "manifest.json", m.dump(1));
}

}  // namespace gap::trainer
