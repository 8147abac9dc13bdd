// systemd/gap-launch@.service: the keys a robot PC relies on, `systemd-analyze verify` clean
// (skipped with a message where systemd-analyze is missing), and its ExecStart, with the
// install paths mapped onto this checkout, a command line gap-launch accepts.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "run_process.hpp"

namespace fs = std::filesystem;

namespace {

const std::string kUnit = std::string(GAP_SOURCE_DIR) + "/systemd/gap-launch@.service";

// key -> every value it has in the unit (ExecStart= and friends may repeat), "Section.Key".
std::multimap<std::string, std::string> parse_unit(const std::string& text) {
  std::multimap<std::string, std::string> out;
  std::stringstream ss(text);
  std::string line, section;
  while (std::getline(ss, line)) {
    if (line.empty() || line[0] == '#' || line[0] == ';') continue;
    if (line[0] == '[') {
      section = line.substr(1, line.find(']') - 1);
      continue;
    }
    const auto eq = line.find('=');
    REQUIRE(eq != std::string::npos);
    out.emplace(section + "." + line.substr(0, eq), line.substr(eq + 1));
  }
  return out;
}

std::string one(const std::multimap<std::string, std::string>& u, const std::string& key) {
  INFO(key);
  REQUIRE(u.count(key) == 1);
  return u.find(key)->second;
}

std::string replace_all(std::string s, const std::string& from, const std::string& to) {
  for (size_t pos = s.find(from); pos != std::string::npos; pos = s.find(from, pos + to.size())) s.replace(pos, from.size(), to);
  return s;
}

// The unit as it would be installed, with /opt/gap-stack -> this checkout and its build,
// /etc/gap-stack -> `etc`.
std::string localised(const std::string& unit, const std::string& etc) {
  std::string s = replace_all(unit, "/opt/gap-stack/build", GAP_BINARY_DIR);
  s = replace_all(s, "/opt/gap-stack", GAP_SOURCE_DIR);
  return replace_all(s, "/etc/gap-stack", etc);
}

std::string sh_quote(const std::string& s) { return "'" + replace_all(s, "'", "'\\''") + "'"; }

}  // namespace

TEST_CASE("gap-launch@.service has what a robot PC needs", "[systemd]") {
  const std::string text = gap::testing::read_file(kUnit);
  REQUIRE_FALSE(text.empty());
  const auto u = parse_unit(text);
  CHECK_THAT(one(u, "Unit.After"), Catch::Contains("network-online.target"));
  CHECK_THAT(one(u, "Unit.Wants"), Catch::Contains("network-online.target"));
  CHECK(one(u, "Service.Restart") == "on-failure");
  CHECK(one(u, "Service.RestartPreventExitStatus") == "2");  // a bad launch file: no restart loop
  CHECK(one(u, "Service.KillMode") == "mixed");                // gap-launch stops its own children
  CHECK(one(u, "Service.KillSignal") == "SIGTERM");
  CHECK(one(u, "Service.StandardOutput") == "journal");
  CHECK(one(u, "Service.StandardError") == "journal");
  CHECK(one(u, "Service.User") == "gap");
  CHECK(one(u, "Service.LimitRTPRIO") == "99");
  CHECK(one(u, "Service.LimitMEMLOCK") == "infinity");
  CHECK(one(u, "Service.WorkingDirectory") == "/opt/gap-stack");
  CHECK_THAT(one(u, "Service.ExecStart"), Catch::StartsWith("/opt/gap-stack/build/bin/gap-launch /etc/gap-stack/%i.toml"));
  CHECK(one(u, "Install.WantedBy") == "multi-user.target");
  // The dedicated user's sysusers.d entry exists and names that user.
  CHECK_THAT(gap::testing::read_file(std::string(GAP_SOURCE_DIR) + "/systemd/gap-stack.sysusers.conf"),
             Catch::Contains("u gap "));
}

TEST_CASE("gap-launch@.service passes systemd-analyze verify and its ExecStart is a valid gap-launch command",
          "[systemd][process]") {
  const fs::path etc = fs::temp_directory_path() / ("gap-test-systemd-" + std::to_string(getpid()));
  fs::remove_all(etc);
  fs::create_directories(etc);
  // The instance's file as docs/ROBOT-PC.md suggests: the shipped one included, an argument set
  // through GAP_LAUNCH_ARGS (/etc/gap-stack/sim.env).
  std::ofstream(etc / "sim.toml") << "[args]\nstack = \"sim\"\n[[include]]\nfile = \"" << GAP_SOURCE_DIR
                                  << "/launch/sim.toml\"\n[launch]\nname = \"${stack}\"\n";
  const std::string launch_args = "stack=gap-test-systemd";
  const std::string unit = localised(gap::testing::read_file(kUnit), etc.string());
  const auto u = parse_unit(unit);

  // ExecStart for instance "sim" with --check: validates the file and resolves every command,
  // starting nothing. Run where the unit runs it; systemd splits $GAP_LAUNCH_ARGS at spaces.
  std::string exec = replace_all(one(u, "Service.ExecStart"), "%i", "sim");
  REQUIRE_THAT(exec, Catch::EndsWith(" $GAP_LAUNCH_ARGS"));
  exec = replace_all(exec, "$GAP_LAUNCH_ARGS", launch_args);
  std::stringstream words(exec);
  std::string program, rest, w;
  words >> program;
  while (words >> w) rest += " " + sh_quote(w);
  REQUIRE(fs::exists(program));
  const auto check = gap::testing::run_process("cd " + sh_quote(one(u, "Service.WorkingDirectory")) + " && " +
                                               sh_quote(program) + " --check" + rest);
  INFO(check.output);
  CHECK(check.code == 0);
  CHECK_THAT(check.output, Catch::Contains("launch 'gap-test-systemd'") && Catch::Contains("start order"));

  const auto which = gap::testing::run_process("command -v systemd-analyze");
  if (which.code != 0) {
    WARN("systemd-analyze not found: `systemd-analyze verify` of the unit skipped (apt-get install systemd)");
    fs::remove_all(etc);
    return;
  }
  // verify wants an instance name for a template; it checks keys, values and that ExecStart is
  // executable. It exits 0 after some warnings, so any line about our unit counts as a failure.
  const fs::path instance = etc / "gap-launch@sim.service";
  std::ofstream(instance) << unit;
  const auto v = gap::testing::run_process("systemd-analyze verify " + sh_quote(instance.string()));
  INFO(v.output);
  CHECK(v.code == 0);
  CHECK_THAT(v.output, !Catch::Contains("gap-launch@sim.service"));

  // The check can fail: a misspelt key is reported.
  const fs::path bad = etc / "gap-launch@bad.service";
  std::ofstream(bad) << replace_all(unit, "KillMode=mixed", "KillMod=mixed");
  const auto vb = gap::testing::run_process("systemd-analyze verify " + sh_quote(bad.string()));
  CHECK_THAT(vb.output, Catch::Contains("KillMod"));
  fs::remove_all(etc);
}
