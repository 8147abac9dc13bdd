// tools/lcm-logplayer-gui starts under xvfb-run on Java 17 (Debian's script does not: -Xincgc)
// and replays a log onto the URL it is given.
#include <catch2/catch.hpp>

#include <lcm/lcm-cpp.hpp>

#include <filesystem>

#include "child_process.hpp"

namespace fs = std::filesystem;
using gap::tools::testing::ChildProcess;

namespace {

constexpr int kEvents = 200;

// A log of kEvents small events on one channel, 10 ms apart (2 s of log time).
void write_log(const std::string& path) {
  lcm::LogFile log(path, "w");
  REQUIRE(log.good());
  for (int i = 0; i < kEvents; ++i) {
    uint8_t payload[8] = {0x47, 0x41, 0x50, static_cast<uint8_t>(i), 0, 0, 0, 0};
    lcm::LogEvent e;
    e.eventnum = i;
    e.timestamp = 1'000'000 + int64_t{i} * 10'000;
    e.channel = "GAP_TEST_PLAYER";
    e.datalen = sizeof payload;
    e.data = payload;
    log.writeEvent(&e);
  }
}

struct Counter {
  int received = 0;
  bool well_formed = true;
  void on(const lcm::ReceiveBuffer* rbuf, const std::string&) {
    ++received;
    const auto* d = static_cast<const uint8_t*>(rbuf->data);
    if (rbuf->data_size != 8 || d[0] != 0x47) well_formed = false;
  }
};

}  // namespace

TEST_CASE("tools/lcm-logplayer-gui --help explains it without starting Java", "[logplayer]") {
  ChildProcess help({std::string(GAP_SOURCE_DIR) + "/tools/lcm-logplayer-gui", "--help"});
  REQUIRE(help.wait_exit(30) == 0);
  CHECK_THAT(help.output(), Catch::Contains("LOG.lcmlog"));
  CHECK_THAT(help.output(), !Catch::Contains("LC:"));  // Java's LCM prints this when it starts
}

TEST_CASE("tools/lcm-logplayer-gui starts under xvfb-run and replays a log onto its URL", "[logplayer][process]") {
  const fs::path dir = fs::temp_directory_path() / ("gap-test-logplayer-" + std::to_string(getpid()));
  fs::create_directories(dir);
  const std::string log = (dir / "play.lcmlog").string();
  write_log(log);
  const std::string url = gap::tools::testing::unique_udpm_url(5);
  lcm::LCM lcm(url);
  REQUIRE(lcm.good());
  Counter counter;
  lcm.subscribe("GAP_TEST_PLAYER", &Counter::on, &counter);

  ChildProcess player({"xvfb-run", "-a", std::string(GAP_SOURCE_DIR) + "/tools/lcm-logplayer-gui", "--lcm-url=" + url, log});
  // Event-driven: wait for the replayed events themselves, with a deadline far above the log's 2 s.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(90);
  while (counter.received < 10 && std::chrono::steady_clock::now() < deadline && player.running()) lcm.handleTimeout(200);
  INFO(player.output());
  CHECK(counter.received >= 10);
  CHECK(counter.well_formed);
  CHECK(player.running());  // the window stays up after the log ends
  CHECK_THAT(player.output(), !Catch::Contains("Exception"));
  CHECK_THAT(player.output(), !Catch::Contains("Unrecognized VM option"));
  fs::remove_all(dir);
}
