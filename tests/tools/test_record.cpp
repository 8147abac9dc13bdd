// gap-record: file naming, the lcm-logger command line, and a real recording readable by
// lcm::LogFile.
#include <catch2/catch.hpp>

#include <gap/estop_t.hpp>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <lcm/lcm-cpp.hpp>

#include "child_process.hpp"
#include "gap/tools/recorder.hpp"

namespace fs = std::filesystem;

TEST_CASE("record file names and logger command line", "[record]") {
  tm t{};
  t.tm_year = 126;
  t.tm_mon = 11;
  t.tm_mday = 13;
  t.tm_hour = 9;
  t.tm_min = 5;
  t.tm_sec = 7;
  t.tm_isdst = -1;
  CHECK(gap::tools::record_file_name("logs", "demo", mktime(&t)) == "logs/demo-2026-12-13-09-05-07.lcmlog");
  gap::tools::RecordOptions o;
  o.lcm_url = "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=8388608";
  o.channels = "CAMERA_.*";
  o.split_mb = 100;
  const auto cmd = gap::tools::logger_command(o, "f.lcmlog");
  CHECK(cmd.front() == "lcm-logger");
  CHECK(cmd.at(1) == "--lcm-url=" + o.lcm_url);  // lcm-logger rejects -l URL
  CHECK(std::find(cmd.begin(), cmd.end(), "--channel=CAMERA_.*") != cmd.end());
  CHECK(std::find(cmd.begin(), cmd.end(), "-i") != cmd.end());
  CHECK(cmd.back() == "f.lcmlog");
}

TEST_CASE("gap-record records what is published into a standard LCM log", "[record][process]") {
  const fs::path dir = fs::temp_directory_path() / ("gap_record_test_" + std::to_string(getpid()));
  fs::remove_all(dir);
  const std::string url = gap::tools::testing::unique_udpm_url(2);
  gap::tools::testing::ChildProcess rec({std::string(GAP_BINARY_DIR) + "/bin/gap-record", "--dir", dir.string(), "--name", "t",
                               "--lcm-url", url, "--report-s", "0.5"});
  REQUIRE(rec.wait_for("recording all channels", 30));
  // Publish until the recorder has counted some, then a known batch.
  lcm::LCM lcm(url);
  REQUIRE(lcm.good());
  gap::estop_t msg{};
  msg.source = "test";
  for (int i = 0; i < 400 && !rec.wait_for("TEST_CHANNEL", 0.01); ++i) lcm.publish("TEST_CHANNEL", &msg);
  for (int i = 0; i < 50; ++i) lcm.publish("OTHER_CHANNEL", &msg);
  REQUIRE(rec.wait_for("OTHER_CHANNEL", 30));
  rec.signal(SIGINT);
  const int status = rec.wait_exit(30);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);

  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir)) files.push_back(e.path());
  REQUIRE(files.size() == 1);
  CHECK(files[0].filename().string().rfind("t-", 0) == 0);
  CHECK(files[0].extension() == ".lcmlog");
  lcm::LogFile log(files[0].string(), "r");
  REQUIRE(log.good());
  int test_events = 0, other_events = 0;
  while (const lcm::LogEvent* ev = log.readNextEvent()) {
    // liblcm's udpm provider publishes "lcm self test" on LCM_SELF_TEST when an LCM (this
    // test's publisher) joins the group; the logger records it whenever it is already up.
    if (ev->channel == "LCM_SELF_TEST") continue;
    gap::estop_t decoded{};
    INFO("event on " << ev->channel << ", " << ev->datalen << " bytes");
    REQUIRE(decoded.decode(ev->data, 0, ev->datalen) == ev->datalen);
    if (ev->channel == "TEST_CHANNEL") ++test_events;
    if (ev->channel == "OTHER_CHANNEL") ++other_events;
  }
  CHECK(test_events > 0);
  CHECK(other_events > 0);
  fs::remove_all(dir);
}

namespace {

// "  CHANNEL   12.3 Hz   45 msgs ..." of the last table in `out`: rate and count.
bool last_table_row(const std::string& out, const std::string& channel, double* hz, long* msgs) {
  const size_t pos = out.rfind("  " + channel + " ");
  if (pos == std::string::npos) return false;
  return std::sscanf(out.c_str() + pos + 2 + channel.size(), " %lf Hz %ld msgs", hz, msgs) == 2;
}

}  // namespace

TEST_CASE("gap-record's final table gives every channel its mean rate over the recording", "[record][process]") {
  const fs::path dir = fs::temp_directory_path() / ("gap_record_rates_" + std::to_string(getpid()));
  fs::remove_all(dir);
  const std::string url = gap::tools::testing::unique_udpm_url(3);
  gap::tools::testing::ChildProcess rec({std::string(GAP_BINARY_DIR) + "/bin/gap-record", "--dir", dir.string(), "--name", "t",
                                         "--lcm-url", url, "--report-s", "0.2"});
  REQUIRE(rec.wait_for("recording all channels", 30));
  lcm::LCM lcm(url);
  REQUIRE(lcm.good());
  gap::estop_t msg{};
  msg.source = "test";
  for (int i = 0; i < 400 && !rec.wait_for("SLOW_CHANNEL", 0.01); ++i) {
    lcm.publish("FAST_CHANNEL", &msg);
    lcm.publish("SLOW_CHANNEL", &msg);
  }
  REQUIRE(rec.wait_for("SLOW_CHANNEL", 30));
  // Stop just after a periodic report, when its window is a few ms long: the final table used
  // that window and read one message in it as kHz, every silent channel as 0.0.
  const int reports = rec.occurrences("rates over the last");
  REQUIRE(rec.wait_for("rates over the last", 30, reports + 2));
  rec.signal(SIGINT);
  const int status = rec.wait_exit(30);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
  const std::string out = rec.output();
  const std::string final_table = out.substr(out.rfind("gap-record: "));
  INFO(final_table);
  REQUIRE(final_table.find("total, rates over") != std::string::npos);
  double seconds = 0;
  REQUIRE(std::sscanf(final_table.c_str() + final_table.find("rates over") + 10, " %lf s", &seconds) == 1);
  for (const char* ch : {"FAST_CHANNEL", "SLOW_CHANNEL"}) {
    double hz = -1;
    long n = 0;
    REQUIRE(last_table_row(final_table, ch, &hz, &n));
    CHECK(n > 0);
    // The recording lasted at least 0.4 s (two reports); hz * seconds ~ n up to the printed digits.
    CHECK(seconds >= 0.4);
    CHECK(hz > 0.0);
    CHECK(std::abs(hz * seconds - static_cast<double>(n)) <= 0.05 * static_cast<double>(n) + 1);
  }
  fs::remove_all(dir);
}

TEST_CASE("gap-record with a directory it cannot create says so in one line and exits 2", "[record][process]") {
  gap::tools::testing::ChildProcess rec({std::string(GAP_BINARY_DIR) + "/bin/gap-record", "--dir", "/proc/nope",
                                         "--lcm-url", gap::tools::testing::unique_udpm_url(4)});
  const int status = rec.wait_exit(30);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 2);
  const std::string out = rec.output();
  INFO(out);
  CHECK(out == "gap-record: cannot write to the log directory '/proc/nope': No such file or directory\n");
}

TEST_CASE("gap-record on a full disk stops with a clear error and a log readable to its last event", "[record][process]") {
  const fs::path dir = fs::temp_directory_path() / ("gap_record_full_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  // A 2 MB tmpfs; needs root (CAP_SYS_ADMIN). Elsewhere the test says why and passes.
  if (std::system(("mount -t tmpfs -o size=2m gap-record-test " + dir.string() + " 2>/dev/null").c_str()) != 0) {
    WARN("skipped: mount -t tmpfs is not permitted here");
    fs::remove_all(dir);
    return;
  }
  struct Unmount {
    fs::path d;
    ~Unmount() {
      if (std::system(("umount " + d.string()).c_str()) != 0) std::fprintf(stderr, "umount %s failed\n", d.c_str());
      fs::remove_all(d);
    }
  } unmount{dir};
  const std::string url = gap::tools::testing::unique_udpm_url(5);
  gap::tools::testing::ChildProcess rec({std::string(GAP_BINARY_DIR) + "/bin/gap-record", "--dir", dir.string(), "--name", "t",
                                         "--lcm-url", url, "--report-s", "0"});
  REQUIRE(rec.wait_for("recording all channels", 30));
  lcm::LCM lcm(url);
  REQUIRE(lcm.good());
  gap::estop_t msg{};
  msg.source = "test";
  msg.reason = std::string(3000, 'x');  // ~700 events fill 2 MB
  for (int i = 0; i < 200000 && rec.running(); ++i) {
    msg.seq = i;
    lcm.publish("FILL_CHANNEL", &msg);
    if (i % 50 == 49) usleep(2000);  // let the logger keep up: the disk, not the socket, must overflow
  }
  const int status = rec.wait_exit(30);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 1);
  const std::string out = rec.output();
  INFO(out);
  CHECK(out.find("the disk is full") != std::string::npos);
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir)) files.push_back(e.path());
  REQUIRE(files.size() == 1);
  // Every byte of the file is complete events, and a stock reader reads them all.
  const gap::tools::LogTail tail = gap::tools::check_log_tail(files[0].string(), false);
  CHECK(tail.opened);
  CHECK(tail.tail_bytes == 0);
  CHECK_FALSE(tail.damaged);
  CHECK(tail.complete_bytes == fs::file_size(files[0]));
  CHECK(tail.events > 100);
  lcm::LogFile log(files[0].string(), "r");
  REQUIRE(log.good());
  uint64_t events = 0;
  int64_t last_seq = -1;
  while (const lcm::LogEvent* ev = log.readNextEvent()) {
    ++events;
    if (ev->channel != "FILL_CHANNEL") continue;
    gap::estop_t decoded{};
    REQUIRE(decoded.decode(ev->data, 0, ev->datalen) == ev->datalen);
    last_seq = decoded.seq;
  }
  CHECK(events == tail.events);
  CHECK(last_seq > 100);
}

TEST_CASE("gap-record records a burst without losing a message", "[record][process]") {
  // lcm-logger's queue of 30 messages lost such bursts (a thawed publisher's backlog).
  const fs::path dir = fs::temp_directory_path() / ("gap_record_burst_" + std::to_string(getpid()));
  fs::remove_all(dir);
  const std::string url = gap::tools::testing::unique_udpm_url(6) + "&recv_buf_size=8388608";
  gap::tools::testing::ChildProcess rec({std::string(GAP_BINARY_DIR) + "/bin/gap-record", "--dir", dir.string(), "--name", "t",
                                         "--lcm-url", url, "--report-s", "0.2"});
  REQUIRE(rec.wait_for("recording all channels", 30));
  lcm::LCM lcm(url);
  REQUIRE(lcm.good());
  gap::estop_t msg{};
  msg.source = "burst";
  constexpr int kBurst = 20000;
  for (int i = 0; i < kBurst; ++i) {
    msg.seq = i;
    lcm.publish("BURST_CHANNEL", &msg);
  }
  REQUIRE(rec.wait_for(std::to_string(kBurst) + " msgs", 60));
  rec.signal(SIGINT);
  const int status = rec.wait_exit(30);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir)) files.push_back(e.path());
  REQUIRE(files.size() == 1);
  lcm::LogFile log(files[0].string(), "r");
  REQUIRE(log.good());
  std::vector<bool> seen(kBurst, false);
  while (const lcm::LogEvent* ev = log.readNextEvent()) {
    if (ev->channel != "BURST_CHANNEL") continue;
    gap::estop_t decoded{};
    REQUIRE(decoded.decode(ev->data, 0, ev->datalen) == ev->datalen);
    if (decoded.seq >= 0 && decoded.seq < kBurst) seen[static_cast<size_t>(decoded.seq)] = true;
  }
  CHECK(std::count(seen.begin(), seen.end(), true) == kBurst);
  fs::remove_all(dir);
}

TEST_CASE("gap-record's log after a SIGKILL is readable to its last complete event", "[record][process]") {
  const fs::path dir = fs::temp_directory_path() / ("gap_record_kill_" + std::to_string(getpid()));
  fs::remove_all(dir);
  const std::string url = gap::tools::testing::unique_udpm_url(7);
  gap::tools::testing::ChildProcess rec({std::string(GAP_BINARY_DIR) + "/bin/gap-record", "--dir", dir.string(), "--name", "t",
                                         "--lcm-url", url, "--report-s", "0.2"});
  REQUIRE(rec.wait_for("recording all channels", 30));
  lcm::LCM lcm(url);
  gap::estop_t msg{};
  msg.source = "kill";
  msg.reason = std::string(700, 'k');  // events straddle stdio's buffer boundaries
  for (int i = 0; i < 3000 && !rec.wait_for("KILL_CHANNEL", 0.001); ++i) {
    msg.seq = i;
    lcm.publish("KILL_CHANNEL", &msg);
  }
  REQUIRE(rec.wait_for("KILL_CHANNEL", 30));
  for (int i = 3000; i < 6000; ++i) {
    msg.seq = i;
    lcm.publish("KILL_CHANNEL", &msg);
  }
  rec.signal(SIGKILL);
  REQUIRE(rec.wait_exit(30) != -1);
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir)) files.push_back(e.path());
  REQUIRE(files.size() == 1);
  const gap::tools::LogTail tail = gap::tools::check_log_tail(files[0].string(), false);
  CHECK_FALSE(tail.damaged);
  CHECK(tail.events > 0);
  lcm::LogFile log(files[0].string(), "r");
  REQUIRE(log.good());
  uint64_t events = 0;
  while (const lcm::LogEvent* ev = log.readNextEvent()) {
    ++events;
    if (ev->channel != "KILL_CHANNEL") continue;
    gap::estop_t decoded{};
    REQUIRE(decoded.decode(ev->data, 0, ev->datalen) == ev->datalen);
  }
  CHECK(events == tail.events);
  fs::remove_all(dir);
}
