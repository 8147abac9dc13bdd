// Statistics, rate limiting, real-time logging, clocks, atomic outputs and named inputs.
#include <catch2/catch.hpp>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <thread>
#include <vector>

#include "gap/common/app.hpp"
#include "gap/common/atomic_file.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/log.hpp"
#include "gap/common/realtime.hpp"
#include "gap/common/stats.hpp"

TEST_CASE("DurationStats: mean exact, p99 never optimistic, max exact", "[stats]") {
  gap::DurationStats s;
  CHECK(s.percentile(0.99) == 0.0);
  for (int i = 1; i <= 1000; ++i) s.add(static_cast<double>(i % 100) + 0.5);  // 0.5 .. 99.5
  CHECK(s.count() == 1000);
  CHECK(s.mean() == Approx(50.0));
  CHECK(s.max() == Approx(99.5));
  const double p99 = s.percentile(0.99);
  CHECK(p99 >= 98.5);
  CHECK(p99 <= 99.5);
  s.add(5000.0);
  CHECK(s.max() == 5000.0);
  CHECK(s.percentile(1.0) == 5000.0);
  s.reset();
  CHECK(s.count() == 0);
  s.add(1e9);  // overflow bucket
  s.add(-1.0);
  CHECK(s.count() == 2);
  CHECK(s.percentile(1.0) == 1e9);
}

TEST_CASE("RateLimiter lets one line through per interval and counts the rest", "[log]") {
  gap::RateLimiter limiter(1000);
  uint64_t suppressed = 99;
  CHECK(limiter.allow(0, &suppressed));
  CHECK(suppressed == 0);
  CHECK(!limiter.allow(10, &suppressed));
  CHECK(!limiter.allow(999, &suppressed));
  CHECK(limiter.allow(1000, &suppressed));
  CHECK(suppressed == 2);
}

TEST_CASE("rt_log from several threads never blocks and counts drops", "[log]") {
  gap::rt_log_start();
  gap::set_log_level(gap::LogLevel::kError);  // formatted and queued, but only errors printed
  const uint64_t before = gap::rt_log_dropped();
  std::vector<std::thread> threads;
  std::atomic<uint64_t> accepted{0};
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&] {
      for (int i = 0; i < 5000; ++i)
        if (gap::rt_log(gap::LogLevel::kError, "line %d", i)) ++accepted;
    });
  for (auto& t : threads) t.join();
  gap::rt_log_flush();
  CHECK(accepted + (gap::rt_log_dropped() - before) == 20000);
  gap::set_log_level(gap::LogLevel::kInfo);
  gap::LogLevel level;
  CHECK(gap::parse_log_level("warn", &level));
  CHECK(level == gap::LogLevel::kWarn);
  CHECK(!gap::parse_log_level("loud", &level));
}

TEST_CASE("clocks", "[clock]") {
  const int64_t a = gap::monotonic_us();
  gap::sleep_until_monotonic_us(a + 2000);
  CHECK(gap::monotonic_us() >= a + 2000);
  CHECK(gap::wall_us() > 1600000000LL * 1000000LL);
  gap::ManualClock clock(10);
  clock.advance_us(5);
  CHECK(clock.now_us() == 15);
  clock.set_us(100);
  CHECK(clock.now_us() == 100);
}

TEST_CASE("apply_realtime reports what it was granted", "[realtime]") {
  gap::RealtimeOptions off;
  CHECK(!gap::apply_realtime(off).scheduler_ok);
  // Run in a scratch thread so the test runner's own scheduling is untouched.
  gap::RealtimeResult result;
  gap::RealtimeOptions on;
  on.enable = true;
  on.priority = 10;
  on.lock_memory = false;
  on.cpu = 0;
  std::thread([&] { result = gap::apply_realtime(on); }).join();
  CHECK(!result.message.empty());
  // Either granted or refused with a reason; never silent.
  if (!result.scheduler_ok) CHECK_THAT(result.message, Catch::Contains("refused"));
  else CHECK_THAT(result.message, Catch::Contains("granted"));
}

namespace {

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::vector<std::string> names_in(const std::filesystem::path& dir) {
  std::vector<std::string> n;
  for (const auto& e : std::filesystem::directory_iterator(dir)) n.push_back(e.path().filename().string());
  std::sort(n.begin(), n.end());
  return n;
}

}  // namespace

TEST_CASE("atomic outputs appear whole at the final name or not at all", "[atomic]") {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("gap_atomic_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  // The temporary is hidden, beside the final name, with its extension last (cv::imwrite).
  CHECK(gap::temp_path_beside((dir / "results.json").string()) ==
        (dir / (".results.tmp-" + std::to_string(getpid()) + ".json")).string());
  gap::write_file_atomic((dir / "a.json").string(), "{}\n");
  gap::write_file_atomic((dir / "a.json").string(), "{\"v\": 2}\n");  // replaces
  CHECK(slurp(dir / "a.json") == "{\"v\": 2}\n");
  {
    gap::StagedPath staged((dir / "b.lcmlog").string());
    std::ofstream(staged.temp()) << "half";
    CHECK_FALSE(fs::exists(dir / "b.lcmlog"));  // not at the final name while being written
    // No commit (an exception on the way): the temporary goes too.
  }
  CHECK(names_in(dir) == std::vector<std::string>{"a.json"});
  {
    gap::StagedPath staged((dir / "ds").string());  // a directory
    fs::create_directories(fs::path(staged.temp()) / "sub");
    std::ofstream(fs::path(staged.temp()) / "sub" / "f") << "x";
    staged.commit();
    CHECK(staged.committed());
  }
  CHECK(slurp(dir / "ds" / "sub" / "f") == "x");
  // A rename that fails: an error naming both paths, and no temporary left.
  fs::create_directories(dir / "blocked" / "inside");
  CHECK_THROWS_WITH(gap::write_file_atomic((dir / "blocked").string(), "x"), Catch::Contains("blocked"));
  CHECK(names_in(dir) == std::vector<std::string>{"a.json", "blocked", "ds"});
  CHECK_THROWS_WITH(gap::write_file_atomic((dir / "no" / "such" / "dir.json").string(), "x"),
                    Catch::Contains("cannot write"));
  fs::remove_all(dir);
}

TEST_CASE("named inputs that are missing or of the wrong kind are configuration errors naming the option", "[app]") {
  CHECK_NOTHROW(gap::require_file("--x", "/etc/hostname"));
  CHECK_THROWS_AS(gap::require_file("--x", "/nope-19"), gap::ConfigError);
  CHECK_THROWS_WITH(gap::require_file("--policy", "/nope-19"), Catch::Contains("--policy") && Catch::Contains("/nope-19"));
  CHECK_THROWS_WITH(gap::require_file("--policy", "/tmp"), Catch::Contains("not a file"));
  CHECK_THROWS_WITH(gap::require_file("--policy", ""), Catch::Contains("no file given"));
  CHECK_NOTHROW(gap::require_directory("--data", "/tmp"));
  CHECK_THROWS_WITH(gap::require_directory("--data", "/etc/hostname"), Catch::Contains("not a directory"));
  CHECK_THROWS_WITH(gap::require_directory("--data", "/tmp", "no-manifest-19.json"), Catch::Contains("no no-manifest-19.json in /tmp"));
  CHECK_NOTHROW(gap::require_executable("--logger", "sh"));  // in $PATH
  CHECK_NOTHROW(gap::require_executable("--logger", "/bin/sh"));
  CHECK_THROWS_WITH(gap::require_executable("--logger", "no-such-program-19"), Catch::Contains("not in $PATH"));
  const std::filesystem::path plain = std::filesystem::temp_directory_path() / ("gap_plain_" + std::to_string(getpid()));
  std::ofstream(plain) << "not a program";
  std::filesystem::permissions(plain, std::filesystem::perms::owner_read | std::filesystem::perms::owner_write);
  CHECK_THROWS_WITH(gap::require_executable("--logger", plain.string()), Catch::Contains("no executable file"));
  std::filesystem::remove(plain);
}
