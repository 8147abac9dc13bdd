// gap-echo, gap-hz and gap-top --once as real processes against a publisher in this test
// (its own udpm port): decoded JSON lines and text, hostile payloads, rates, exit codes.
#include <catch2/catch.hpp>

#include <gap/arm_state_t.hpp>
#include <gap/auth_status_t.hpp>
#include <gap/servo_status_t.hpp>
#include <lcm/lcm-cpp.hpp>
#include <nlohmann/json.hpp>

#include <atomic>
#include <chrono>
#include <map>
#include <sstream>
#include <thread>

#include "../tools/child_process.hpp"

using gap::tools::testing::ChildProcess;

namespace {

const std::string kBin = std::string(GAP_BINARY_DIR) + "/bin/";

/// Publishes ARM_STATE at `hz` on an absolute schedule (a late wake-up catches up, so the
/// rate over seconds holds on a loaded machine), SERVO_STATUS at 10 Hz, and two hostile
/// channels: BROKEN (a truncated arm_state_t) and FOREIGN (not an LCM type of ours).
class Publisher {
 public:
  Publisher(const std::string& url, double hz) : lcm_(url) {
    REQUIRE(lcm_.good());
    thread_ = std::thread([this, hz] {
      const auto period = std::chrono::duration<double>(1.0 / hz);
      auto next = std::chrono::steady_clock::now();
      gap::arm_state_t s{};
      s.num_joints = 6;
      s.q.assign(6, 0.5);
      s.dq.assign(6, 0.0);
      s.tau.assign(6, 0.0);
      s.ee_orientation[0] = 1;
      gap::servo_status_t st{};
      st.state = gap::servo_status_t::STATE_HOLDING;
      std::vector<uint8_t> buf(static_cast<size_t>(s.getEncodedSize()));
      const char foreign[] = "plain bytes, no fingerprint of ours";
      int64_t i = 0;
      while (!stop_) {
        s.seq = i;
        s.utime = i * 1000;
        lcm_.publish("ARM_STATE", &s);
        if (i % static_cast<int64_t>(hz / 10) == 0) {
          st.seq = i;
          lcm_.publish("SERVO_STATUS", &st);
          s.encode(buf.data(), 0, static_cast<int>(buf.size()));
          lcm_.publish("BROKEN", buf.data(), static_cast<unsigned>(buf.size() / 2));
          lcm_.publish("FOREIGN", foreign, sizeof foreign);
        }
        ++i;
        next += std::chrono::duration_cast<std::chrono::steady_clock::duration>(period);
        std::this_thread::sleep_until(next);
      }
    });
  }
  ~Publisher() {
    stop_ = true;
    thread_.join();
  }

 private:
  lcm::LCM lcm_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

std::vector<nlohmann::json> json_lines(const std::string& text) {
  std::vector<nlohmann::json> out;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line))
    if (!line.empty() && line[0] == '{') out.push_back(nlohmann::json::parse(line));
  return out;
}

int exit_code(ChildProcess& p, double timeout_s = 60) {
  const int st = p.wait_exit(timeout_s);
  return st != -1 && WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

}  // namespace

TEST_CASE("gap-echo prints decoded JSON lines and text and names hostile payloads", "[monitor][process]") {
  const std::string url = gap::tools::testing::unique_udpm_url(31);
  Publisher pub(url, 200);
  ChildProcess echo({kBin + "gap-echo", "ARM_STATE", "-n", "5", "--lcm-url", url, "--duration", "60"});
  REQUIRE(exit_code(echo) == 0);
  const auto lines = json_lines(echo.output());
  INFO(echo.output());
  REQUIRE(lines.size() == 5);
  int64_t last = -1;
  for (const auto& j : lines) {
    CHECK(j["channel"] == "ARM_STATE");
    CHECK(j["type"] == "arm_state_t");
    CHECK(j["status"] == "ok");
    CHECK(j["msg"]["num_joints"] == 6);
    CHECK(j["msg"]["q"].size() == 6);
    CHECK(j["msg"]["seq"].get<int64_t>() > last);
    last = j["msg"]["seq"].get<int64_t>();
  }

  ChildProcess text({kBin + "gap-echo", "SERVO_STATUS", "-n", "1", "--text", "--lcm-url", url, "--duration", "60"});
  REQUIRE(exit_code(text) == 0);
  CHECK_THAT(text.output(), Catch::Contains("--- SERVO_STATUS (servo_status_t") && Catch::Contains("  state: 1") &&
                                Catch::Contains("  ticks: 0"));

  ChildProcess broken({kBin + "gap-echo", "BROKEN|FOREIGN", "-n", "4", "--lcm-url", url, "--duration", "60"});
  REQUIRE(exit_code(broken) == 0);
  bool saw_broken = false, saw_foreign = false;
  for (const auto& j : json_lines(broken.output())) {
    if (j["channel"] == "BROKEN") {
      saw_broken = true;
      CHECK(j["status"] == "decode_failed");
      CHECK(j["type"] == "arm_state_t");
    } else {
      saw_foreign = true;
      CHECK(j["status"] == "unknown_type");
      CHECK(j["type"].is_null());
      CHECK(j["fingerprint"].get<std::string>().size() == 16);
    }
  }
  CHECK(saw_broken);
  CHECK(saw_foreign);

  // Nothing on the channel within the duration: exit 1.
  ChildProcess quiet({kBin + "gap-echo", "NOTHING_HERE", "--lcm-url", url, "--duration", "1"});
  CHECK(exit_code(quiet) == 1);
}

TEST_CASE("gap-hz reports the publisher's rate and its interval spread", "[monitor][process]") {
  const std::string url = gap::tools::testing::unique_udpm_url(32);
  Publisher pub(url, 200);
  ChildProcess hz({kBin + "gap-hz", "ARM_STATE", "--lcm-url", url, "--window", "2", "--report", "0.5", "--duration", "4.2",
                   "--json"});
  REQUIRE(exit_code(hz) == 0);
  const auto lines = json_lines(hz.output());
  INFO(hz.output());
  REQUIRE(lines.size() >= 4);
  const auto& j = lines.back();
  CHECK(j["channel"] == "ARM_STATE");
  // 200 Hz over the last 2 s; generous against a loaded machine (the schedule catches up).
  CHECK(j["rate_hz"].get<double>() > 150);
  CHECK(j["rate_hz"].get<double>() < 250);
  CHECK(j["min_ms"].get<double>() <= 5.0);
  CHECK(j["max_ms"].get<double>() >= 5.0);
  CHECK(j["std_ms"].get<double>() >= 0.0);
  CHECK(j["in_window"].get<int64_t>() > 300);

  ChildProcess text({kBin + "gap-hz", "SERVO_STATUS", "--lcm-url", url, "--report", "0.5", "--duration", "2.2"});
  REQUIRE(exit_code(text) == 0);
  CHECK_THAT(text.output(), Catch::Contains("SERVO_STATUS: ") && Catch::Contains(" Hz  min ") && Catch::Contains("std"));

  ChildProcess quiet({kBin + "gap-hz", "NOTHING_HERE", "--lcm-url", url, "--duration", "1"});
  CHECK(exit_code(quiet) == 1);
}

TEST_CASE("gap-top --once --json parses and counts decode failures", "[monitor][process]") {
  const std::string url = gap::tools::testing::unique_udpm_url(33);
  Publisher pub(url, 200);
  ChildProcess top({kBin + "gap-top", "--once", "--json", "--duration", "2", "--lcm-url", url});
  REQUIRE(exit_code(top) == 0);
  const nlohmann::json j = nlohmann::json::parse(top.output());
  CHECK(j["heard"] == true);
  CHECK(j["url"] == url);
  std::map<std::string, nlohmann::json> ch;
  for (const auto& c : j["channels"]) ch[c["channel"].get<std::string>()] = c;
  REQUIRE(ch.count("ARM_STATE") == 1);
  CHECK(ch["ARM_STATE"]["type"] == "arm_state_t");
  CHECK(ch["ARM_STATE"]["count"].get<int64_t>() > 100);
  CHECK(ch["BROKEN"]["decode_failures"].get<int64_t>() > 0);
  CHECK(ch["BROKEN"]["health"] == "WARN");
  CHECK(ch["FOREIGN"]["type"] == "?");
  CHECK(ch["FOREIGN"]["unknown_type"].get<int64_t>() > 0);
  bool servo = false;
  for (const auto& p : j["processes"])
    if (p["name"] == "servo") {
      servo = true;
      CHECK(p["state"] == "HOLDING");
    }
  CHECK(servo);

  // Quiet bus: exit 1 and the hints (the route, the TTL, the URL) in the document.
  ChildProcess quiet({kBin + "gap-top", "--once", "--json", "--duration", "1", "--lcm-url",
                      gap::tools::testing::unique_udpm_url(34)});
  REQUIRE(exit_code(quiet) == 1);
  CHECK_THAT(quiet.output(), Catch::Contains("ip route add 239.0.0.0/8 dev lo") && Catch::Contains("ttl"));
}

TEST_CASE("gap-top --once --json has an auth row per process that is BAD while its rejections grow", "[monitor][process]") {
  const std::string url = gap::tools::testing::unique_udpm_url(35);
  // Two processes' AUTH_STATUS (as LcmNode publishes it, faster than its 1 Hz default so that
  // a short listen sees several): one refusing forged messages, one clean.
  lcm::LCM lcm(url);
  REQUIRE(lcm.good());
  std::atomic<bool> stop{false};
  std::thread publisher([&] {
    gap::auth_status_t attacked{}, clean{};
    attacked.sender = "gap-servo";
    attacked.key_id = 3;
    clean.sender = "gap-sim";
    clean.key_id = 3;
    for (int64_t i = 0; !stop; ++i) {
      attacked.seq = clean.seq = i;
      attacked.messages_signed = clean.messages_signed = 10 * i;
      attacked.rejected = attacked.rejected_bad_mac = i;
      lcm.publish("AUTH_STATUS", &attacked);
      lcm.publish("AUTH_STATUS", &clean);
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  });
  ChildProcess top({kBin + "gap-top", "--once", "--json", "--duration", "2", "--lcm-url", url});
  const int code = exit_code(top);
  stop = true;
  publisher.join();
  INFO(top.output());
  REQUIRE(code == 0);
  const nlohmann::json j = nlohmann::json::parse(top.output());
  std::map<std::string, nlohmann::json> rows;
  for (const auto& p : j["processes"]) rows[p["name"].get<std::string>()] = p;
  REQUIRE(rows.count("auth:gap-servo") == 1);
  REQUIRE(rows.count("auth:gap-sim") == 1);
  CHECK(rows["auth:gap-servo"]["health"] == "BAD");
  CHECK_THAT(rows["auth:gap-servo"]["reason"].get<std::string>(), Catch::Contains("bad MAC"));
  CHECK(rows["auth:gap-servo"]["counters"]["rejected_in_window"].get<int64_t>() > 0);
  CHECK(rows["auth:gap-servo"]["counters"]["rejected_by"]["bad_mac"].get<int64_t>() > 0);
  CHECK(rows["auth:gap-servo"]["state"] == "key 3");
  CHECK(rows["auth:gap-sim"]["health"] == "ok");
  CHECK(rows["auth:gap-sim"]["counters"]["rejected"] == 0);
  CHECK(j["overall"] == "BAD");
  CHECK(j["healthy"] == false);
}

TEST_CASE("the monitor tools follow the command-line rules", "[monitor][process]") {
  for (const std::string tool : {"gap-top", "gap-echo", "gap-hz"}) {
    INFO(tool);
    ChildProcess help({kBin + tool, "--help"});
    CHECK(exit_code(help) == 0);
    CHECK_THAT(help.output(), Catch::Contains("docs/MONITORING.md"));
    ChildProcess bad({kBin + tool, "X", "--bogus"});
    CHECK(exit_code(bad) == 2);
  }
  ChildProcess no_channel({kBin + "gap-echo"});
  CHECK(exit_code(no_channel) == 2);
  ChildProcess json_alone({kBin + "gap-top", "--json"});
  CHECK(exit_code(json_alone) == 2);
  ChildProcess bad_window({kBin + "gap-hz", "X", "--window", "0"});
  CHECK(exit_code(bad_window) == 2);
}
