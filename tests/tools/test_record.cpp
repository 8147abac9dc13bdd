// gap-record: file naming, the lcm-logger command line, and a real recording readable by
// lcm::LogFile.
#include <catch2/catch.hpp>

#include <gap/estop_t.hpp>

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
