// The Python log reader (python/gap_stack/log.py) against the C++ one (gap::trainer::LogReader
// + the hardened generated decode()): the same events, the same damage statistics and the same
// messages decoded per channel, on a synthetic log with undecodable messages, on damaged
// copies of it, and on a real gap-record recording of it replayed over udpm.
#include <catch2/catch.hpp>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gap/estop_t.hpp>
#include <lcm/lcm-cpp.hpp>
#include <nlohmann/json.hpp>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "all_lcm_types.hpp"  // generated from lcmtypes/*.lcm: every type, GAP_FOR_EACH_LCM_TYPE
#include "child_process.hpp"
#include "gap/trainer/lcm_log.hpp"
#include "gap/trainer/synthetic_log.hpp"
#include "run_process.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

struct Counts {
  uint64_t events = 0, decoded = 0, decode_failures = 0, unknown_type = 0;
};

/// What the C++ side reads: as gap_stack.log.channel_counts() prints it.
json cpp_counts(const std::string& path) {
  gap::trainer::LogReader r(path);
  std::map<std::string, Counts> per;
  gap::trainer::LogEvent ev;
  while (r.next(&ev)) {
    Counts& c = per[std::string(ev.channel)];
    ++c.events;
    int64_t hash = 0;
    if (ev.size >= 8) {
      uint64_t h = 0;
      for (int i = 0; i < 8; ++i) h = (h << 8) | ev.data[i];
      std::memcpy(&hash, &h, 8);
    }
    bool known = false, ok = false;
    const int len = static_cast<int>(ev.size);
#define GAP_TRY_TYPE(T)                                 \
  if (!known && ev.size >= 8 && hash == T::getHash()) { \
    known = true;                                       \
    T msg;                                              \
    ok = msg.decode(ev.data, 0, len) == len;            \
  }
    GAP_FOR_EACH_LCM_TYPE(GAP_TRY_TYPE)
#undef GAP_TRY_TYPE
    if (!known)
      ++c.unknown_type;
    else if (ok)
      ++c.decoded;
    else
      ++c.decode_failures;
  }
  json out = {{"events", r.stats().events}, {"corrupt_regions", r.stats().corrupt_regions},
              {"bytes_skipped", r.stats().bytes_skipped}, {"truncated_tail", r.stats().truncated_tail},
              {"channels", json::object()}};
  for (const auto& [ch, c] : per)
    out["channels"][ch] = {{"events", c.events}, {"decoded", c.decoded}, {"decode_failures", c.decode_failures},
                           {"unknown_type", c.unknown_type}};
  return out;
}

json python_counts(const std::string& path, const fs::path& scratch) {
  const std::string cmd = "PYTHONPATH=" GAP_SOURCE_DIR "/python:" GAP_BINARY_DIR "/python " GAP_PYTHON
                          " -m gap_stack.log --json '" + path + "'";
  const auto r = gap::testing::run_process_split(cmd, (scratch / "py").string());
  INFO(cmd << "\n" << r.err);
  REQUIRE(r.code == 0);
  json j = json::parse(r.out);
  j.erase("file");
  return j;
}

void check_same(const std::string& path, const fs::path& scratch) {
  const json c = cpp_counts(path), p = python_counts(path, scratch);
  INFO(path << "\nC++:    " << c.dump() << "\nPython: " << p.dump());
  CHECK(p == c);
}

std::string read_all(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

void write_all(const fs::path& p, const std::string& s) {
  std::ofstream f(p, std::ios::binary | std::ios::trunc);
  f << s;
}

struct Scratch {
  fs::path dir;
  explicit Scratch(const std::string& name) : dir(fs::temp_directory_path() / (name + "_" + std::to_string(getpid()))) {
    fs::remove_all(dir);
    fs::create_directories(dir);
  }
  ~Scratch() { fs::remove_all(dir); }
};

std::string synthetic_log(const fs::path& dir) {
  gap::trainer::SyntheticLogSpec spec;
  spec.episodes = 3;
  spec.garbage = {1};  // an undecodable ARM_STATE and a bad image
  const std::string path = (dir / "synthetic.lcmlog").string();
  gap::trainer::write_synthetic_log(path, spec);
  return path;
}

}  // namespace

TEST_CASE("python log reader counts what the C++ reader counts", "[python]") {
  Scratch s("gap_python_log");
  const std::string path = synthetic_log(s.dir);
  const json c = cpp_counts(path);
  // The log has what we compare: a random ARM_STATE payload, a half image.
  REQUIRE(c["channels"]["ARM_STATE"]["unknown_type"] == 1);
  REQUIRE(c["channels"]["CAMERA_WRIST"]["decode_failures"] == 1);
  check_same(path, s.dir);
}

TEST_CASE("python log reader survives damage as the C++ reader does", "[python]") {
  Scratch s("gap_python_log_damage");
  const std::string clean = read_all(synthetic_log(s.dir));
  REQUIRE(clean.size() > 100000);
  // The file ends inside an event (a killed logger).
  write_all(s.dir / "truncated.lcmlog", clean.substr(0, clean.size() - 37));
  check_same((s.dir / "truncated.lcmlog").string(), s.dir);
  // Garbage over event headers in the middle, with sync-word bytes in it.
  std::string g = clean;
  const size_t mid = g.find("\xED\xA1\xDA\x01", g.size() / 2);
  REQUIRE(mid != std::string::npos);
  for (size_t i = 0; i < 3000; ++i) g[mid - 10 + i] = static_cast<char>(i % 3 == 0 ? 0xED : (i * 37) & 0xFF);
  write_all(s.dir / "garbage.lcmlog", g);
  check_same((s.dir / "garbage.lcmlog").string(), s.dir);
  // A corrupted data length in an event's header (one past the first third of the file).
  std::string l = clean;
  const size_t sync = l.find("\xED\xA1\xDA\x01", l.size() / 3);
  REQUIRE(sync != std::string::npos);
  l[sync + 24] = '\x00';
  l[sync + 25] = '\x40';
  write_all(s.dir / "length.lcmlog", l);
  check_same((s.dir / "length.lcmlog").string(), s.dir);
  // Not a log at all, and an empty file.
  write_all(s.dir / "text.lcmlog", std::string(5000, 'x'));
  check_same((s.dir / "text.lcmlog").string(), s.dir);
  write_all(s.dir / "empty.lcmlog", "");
  check_same((s.dir / "empty.lcmlog").string(), s.dir);
  const json t = cpp_counts((s.dir / "truncated.lcmlog").string());
  CHECK(t["truncated_tail"] == true);
  CHECK(cpp_counts((s.dir / "garbage.lcmlog").string())["corrupt_regions"].get<int>() >= 1);
}

TEST_CASE("python log reader decodes a gap-record recording as the C++ reader does", "[python][process]") {
  Scratch s("gap_python_log_record");
  const std::string source = synthetic_log(s.dir);
  const std::string url = gap::tools::testing::unique_udpm_url(19) + "&recv_buf_size=8388608";
  gap::tools::testing::ChildProcess rec({GAP_BINARY_DIR "/bin/gap-record", "--dir", (s.dir / "rec").string(), "--name", "r",
                                         "--lcm-url", url, "--report-s", "0.5"});
  REQUIRE(rec.wait_for("recording all channels", 60));
  // The synthetic log's 20 s at 10x; what udpm drops does not matter (both read one file).
  const auto play = gap::testing::run_process("lcm-logplayer --speed=10 --lcm-url='" + url + "' " + source);
  INFO(play.output);
  REQUIRE(play.code == 0);
  // A marker after the replay, until the recorder has counted it: what it received before is
  // in the file when it stops.
  lcm::LCM lcm(url);
  REQUIRE(lcm.good());
  gap::estop_t marker{};
  marker.source = "test_python_log";
  bool seen = false;
  for (int i = 0; i < 600 && !seen; ++i) {
    lcm.publish("PY_TEST_END", &marker);
    seen = rec.wait_for("PY_TEST_END", 0.1);
  }
  REQUIRE(seen);
  rec.signal(SIGINT);
  const int status = rec.wait_exit(60);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(s.dir / "rec")) files.push_back(e.path());
  REQUIRE(files.size() == 1);
  const json c = cpp_counts(files[0].string());
  INFO(c.dump());
  REQUIRE(c["channels"].contains("ARM_STATE"));
  CHECK(c["channels"]["ARM_STATE"]["decoded"].get<int>() > 0);
  CHECK(c["channels"]["PY_TEST_END"]["decoded"].get<int>() > 0);
  check_same(files[0].string(), s.dir);
}
