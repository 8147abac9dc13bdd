// gap-soak: the seeded schedule, that every hostile message is one the contract rejects, seq
// counting, and the 2-minute soak of the live stack (gap-launch, sim, servo, expert, record).
#include <catch2/catch.hpp>

#include <gap/action_chunk_t.hpp>
#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>

#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>

#include "gap/common/channels.hpp"
#include "gap/soak/garbage.hpp"
#include "gap/soak/monitor.hpp"
#include "gap/soak/schedule.hpp"
#include "run_process.hpp"

namespace fs = std::filesystem;
using namespace gap::soak;

namespace {

bool finite_all(const std::vector<double>& v) {
  for (double x : v)
    if (!std::isfinite(x)) return false;
  return true;
}

}  // namespace

TEST_CASE("the chaos schedule is a function of its seed", "[soak]") {
  ScheduleOptions o;
  o.processes = {"sim", "servo", "expert", "record"};
  o.seed = 7;
  o.faults = 200;
  const auto a = make_schedule(o), b = make_schedule(o);
  REQUIRE(a.size() == 200);
  std::vector<std::string> da, db;
  for (const auto& f : a) da.push_back(describe(f));
  for (const auto& f : b) db.push_back(describe(f));
  CHECK(da == db);
  o.faults = 20;  // a shorter run gets a prefix of the same schedule
  const auto c = make_schedule(o);
  for (size_t i = 0; i < c.size(); ++i) CHECK(describe(c[i]) == da[i]);
  o.seed = 8;
  o.faults = 200;
  std::vector<std::string> dd;
  for (const auto& f : make_schedule(o)) dd.push_back(describe(f));
  CHECK(dd != da);
  // Every kind and every target occurs, and every fault is bounded.
  std::set<std::string> kinds, targets;
  for (const auto& f : a) {
    kinds.insert(fault_kind_name(f.kind));
    if (!f.target.empty()) targets.insert(f.target);
    CHECK(f.gap_s >= o.min_gap_s);
    CHECK(f.gap_s <= o.max_gap_s);
    CHECK(f.duration_s <= std::max({o.max_freeze_s, o.max_flood_s, o.max_hog_s}));
  }
  CHECK(kinds.size() == 5);
  CHECK(targets.size() == 4);
}

TEST_CASE("every hostile message is one the contract says to drop", "[soak]") {
  Templates t;  // defaults, then real-looking templates
  Rng rng(3);
  std::map<std::string, int> by_kind;
  for (int round = 0; round < 2; ++round) {
    if (round == 1) {
      t.have_state = t.have_command = t.have_chunk = true;
      t.state.num_joints = 6;
      t.state.q.assign(6, 0.1);
      t.state.dq.assign(6, 0.0);
      t.state.tau.assign(6, 0.0);
      t.state.utime = 50'000'000;
      t.command.num_joints = 6;
      for (auto* v : {&t.command.q, &t.command.dq, &t.command.tau, &t.command.kp, &t.command.kd}) v->assign(6, 0.0);
    }
    for (int i = 0; i < 20000; ++i) {
      const Garbage g = make_garbage(rng, t);
      ++by_kind[g.kind];
      const int n = static_cast<int>(g.bytes.size());
      INFO(g.channel << " " << g.kind);
      if (g.channel == gap::channels::kArmCommand) {
        gap::arm_command_t c;
        if (c.decode(g.bytes.data(), 0, n) >= 0) {
          // Decodable commands: a wrong size or a non-finite value, never an in-contract one.
          const bool sizes = c.num_joints == 6 && c.q.size() == 6;
          CHECK((!sizes || !finite_all(c.q) || !finite_all(c.dq) || !finite_all(c.tau) || !std::isfinite(c.gripper)));
        }
      } else if (g.channel == gap::channels::kArmState) {
        gap::arm_state_t s;
        if (s.decode(g.bytes.data(), 0, n) >= 0 && g.kind != "stale") {
          CHECK((s.num_joints != 6 || !finite_all(s.q) || !finite_all(s.dq) || std::abs(s.dq[0]) + std::abs(s.dq[1]) +
                 std::abs(s.dq[2]) + std::abs(s.dq[3]) + std::abs(s.dq[4]) + std::abs(s.dq[5]) > 1e200));
        }
      } else if (g.channel == gap::channels::kPolicyAction) {
        gap::action_chunk_t c;
        if (c.decode(g.bytes.data(), 0, n) >= 0 && g.kind != "stale") {
          bool bad = c.horizon < 1 || c.horizon > 64 || !(c.dt >= 1e-3 && c.dt <= 2.0) ||
                     (c.kind == gap::action_chunk_t::KIND_JOINT && c.num_joints != 6);
          for (const auto& p : c.position) bad = bad || !finite_all(p);
          for (const auto& q : c.orientation) {
            bad = bad || !finite_all(q);
            if (q.size() == 4 && finite_all(q)) bad = bad || std::abs(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] - 1) > 0.1;
          }
          CHECK(bad);
        }
      } else if (g.channel == gap::channels::kEstop || g.channel == gap::channels::kSimControl) {
        CHECK((g.kind == "random_bytes" || g.kind == "truncated"));
      }
    }
  }
  for (const char* k : {"random_bytes", "truncated", "wrong_size", "nan", "inf", "huge", "stale"}) CHECK(by_kind[k] > 100);
}

TEST_CASE("seq counting finds restarts and gaps", "[soak]") {
  SeqCounter c;
  for (int64_t s : {5, 6, 7, 10, 11, 0, 1, 2, 4}) c.add(s);
  CHECK(c.messages == 9);
  CHECK(c.runs == 2);
  CHECK(c.missing == 3);  // 8, 9 and 3
  CHECK(c.first_gap_after == 7);
  CHECK(c.published() == 12);
  gap::arm_state_t s{};
  s.seq = 1234;
  s.num_joints = 0;
  std::vector<uint8_t> b(static_cast<size_t>(s.getEncodedSize()));
  s.encode(b.data(), 0, static_cast<int>(b.size()));
  CHECK(message_seq("ARM_STATE", b.data(), b.size()) == 1234);
  CHECK(message_seq("ARM_COMMAND", b.data(), b.size()) == -1);  // wrong type for the channel
  CHECK(message_seq("UNKNOWN", b.data(), b.size()) == -1);
  CHECK(message_hash("A", b.data(), b.size()) != message_hash("B", b.data(), b.size()));
}

// The 2-minute soak (docs/soak.md). Seed 12's first faults include a kill of the expert, the
// servo and the recorder, SIGTERM, freezes of the servo, recorder and sim, a flood and a hog.
TEST_CASE("two minutes of chaos on the live stack without a violation", "[soak][process]") {
  const fs::path out = fs::temp_directory_path() / ("gap_soak_test_" + std::to_string(getpid()));
  fs::remove_all(out);
  const auto r = gap::testing::run_process("nice -n 5 " + std::string(GAP_BINARY_DIR) + "/bin/gap-soak --out " + out.string() +
                                           " --duration-s 120 --seed 12");
  INFO(r.output);
  const std::string text = gap::testing::read_file((out / "report.json").string());
  REQUIRE(!text.empty());
  const auto report = nlohmann::json::parse(text);
  INFO("violations: " << report["violations"].dump(2));
  CHECK(report["violations"]["count"] == 0);
  CHECK(r.code == 0);
  // The run did what it says: faults of several kinds, restarts, hostile traffic, checks.
  CHECK(report["faults"]["total"].get<int>() >= 6);
  CHECK(report["faults"]["by_kind"].size() >= 3);
  CHECK(report["injected"]["total"].get<int>() > 0);
  CHECK(report["commands_checked"].get<int>() > 50000);
  CHECK(report["rest_checks"]["started"].get<int>() >= 1);
  CHECK(report["stop"]["orphans"] == 0);
  CHECK(report["recordings"].size() >= 1);
  if (report["violations"]["count"] == 0) fs::remove_all(out);  // else kept: the evidence
}

TEST_CASE("gap-launch killed with SIGKILL leaves no process of the stack behind", "[soak][process]") {
  const fs::path out = fs::temp_directory_path() / ("gap_soak_kill_test_" + std::to_string(getpid()));
  fs::remove_all(out);
  const auto r = gap::testing::run_process(std::string(GAP_BINARY_DIR) + "/bin/gap-soak --out " + out.string() +
                                           " --duration-s 15 --max-faults 0 --kill-launch-at-end");
  INFO(r.output);
  const auto report = nlohmann::json::parse(gap::testing::read_file((out / "report.json").string()));
  INFO("violations: " << report["violations"].dump(2));
  CHECK(report["stop"]["signal"] == "SIGKILL");
  CHECK(report["recordings"].size() == 1);
  CHECK(report["stop"]["orphans"] == 0);
  CHECK(report["violations"]["count"] == 0);
  CHECK(r.code == 0);
  fs::remove_all(out);
}
