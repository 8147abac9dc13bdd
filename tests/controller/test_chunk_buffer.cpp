// ChunkBuffer: hostile-input validation, start guard, sessions, latency compensation, the
// reference curve (anchored, monotone, through the waypoints), ensembling.
#include <catch2/catch.hpp>

#include "gap/controller/chunk_buffer.hpp"
#include "servo_test_util.hpp"

using gap::controller::Anchor;
using gap::controller::ChunkBuffer;
using gap::controller::ChunkBufferConfig;
using gap::controller::ChunkResult;
using gap::controller::JointTrajectory;
using gap::controller::ReferenceSample;

namespace {

constexpr int64_t kStart = 5000000;  // servo start (sim time, us)
const Eigen::Quaterniond kDown = Eigen::Quaterniond(gap::controller::testing::fk(gap::controller::testing::gap6(), {0, 0, 0, 0, 0, 0}).linear());

struct BufRig {
  explicit BufRig(ChunkBufferConfig cfg = {})
      : model(gap::controller::testing::gap6()), buf(model, JointTrajectory::limits_from(model, 1.0, 1.0), cfg) {
    buf.set_started(kStart);
    anchor.position = Eigen::Vector3d(0.30, 0.0, 0.35);
    anchor.rotation = kDown.toRotationMatrix();
    anchor.q = gap::JointVector::Zero(6);
    anchor.dq = gap::JointVector::Zero(6);
  }
  const gap::RobotModel& model;
  ChunkBuffer buf;
  Anchor anchor;
};

gap::action_chunk_t good(int64_t obs, int64_t seq = 1, int64_t session = 1) {
  return gap::controller::testing::ee_chunk(obs, seq, Eigen::Vector3d(0.4, 0.1, 0.3), kDown, 0.5, 9, 0.1, session);
}

}  // namespace

TEST_CASE("chunks before the first ARM_STATE are not taken", "[chunks]") {
  const auto& model = gap::controller::testing::gap6();
  ChunkBuffer buf(model, JointTrajectory::limits_from(model, 1.0, 1.0), {});
  CHECK(buf.offer(good(kStart), kStart) == ChunkResult::kNotReady);
  CHECK(buf.counters().rejected == 1);
}

TEST_CASE("malformed and non-finite chunks are rejected and counted", "[chunks][hostile]") {
  BufRig r;
  const int64_t now = kStart + 1000;
  auto check = [&](gap::action_chunk_t c, ChunkResult expect) {
    c.seq = 100;  // order is not what is under test
    CHECK(r.buf.offer(c, now) == expect);
  };
  auto c = good(now);
  c.horizon = 0;
  check(c, ChunkResult::kMalformed);
  c = good(now);
  c.horizon = 10;  // arrays hold 9
  check(c, ChunkResult::kMalformed);
  c = good(now);
  c.horizon = -3;
  check(c, ChunkResult::kMalformed);
  c = gap::controller::testing::ee_chunk(now, 1, Eigen::Vector3d(0.4, 0, 0.3), kDown, 1.0, 65);  // too long
  check(c, ChunkResult::kMalformed);
  c = good(now);
  c.kind = 7;
  check(c, ChunkResult::kMalformed);
  c = good(now);
  c.dt = 0.0;
  check(c, ChunkResult::kMalformed);
  c = good(now);
  c.dt = NAN;
  check(c, ChunkResult::kNonFinite);
  c = good(now);
  c.position[3].resize(2);
  check(c, ChunkResult::kMalformed);
  c = good(now);
  c.position[4][1] = NAN;
  check(c, ChunkResult::kNonFinite);
  c = good(now);
  c.orientation[0][2] = INFINITY;
  check(c, ChunkResult::kNonFinite);
  c = good(now);
  c.orientation[2] = {0.0, 0.0, 0.0, 0.0};
  check(c, ChunkResult::kNonFinite);
  c = good(now);
  c.gripper[8] = -INFINITY;
  check(c, ChunkResult::kNonFinite);
  c = good(now);
  c.kind = gap::action_chunk_t::KIND_JOINT;  // joint kind without joint data
  check(c, ChunkResult::kMalformed);
  c.num_joints = 5;
  c.joint_q.assign(9, std::vector<double>(5, 0.0));
  check(c, ChunkResult::kMalformed);  // wrong joint count
  CHECK(r.buf.counters().rejected == 14);
  CHECK(r.buf.counters().accepted == 0);
  CHECK_FALSE(r.buf.has_pending());
}

TEST_CASE("age, future stamps, start guard and sessions", "[chunks]") {
  BufRig r;
  const int64_t now = kStart + 2000000;
  CHECK(r.buf.offer(good(now - 600000), now) == ChunkResult::kTooOld);  // > 500 ms
  CHECK(r.buf.offer(good(now + 30000), now) == ChunkResult::kFuture);   // > 20 ms ahead
  CHECK(r.buf.offer(good(kStart - 1, 1), kStart + 1000) == ChunkResult::kStartGuard);
  CHECK(r.buf.offer(good(now - 100000, 5, 1), now) == ChunkResult::kAccepted);
  CHECK(r.buf.offer(good(now - 90000, 5, 1), now) == ChunkResult::kOutOfOrder);   // seq not newer
  CHECK(r.buf.offer(good(now - 150000, 9, 2), now) == ChunkResult::kStaleSession);  // older, other session
  CHECK(r.buf.offer(good(now - 50000, 1, 2), now) == ChunkResult::kAccepted);     // newer session
  CHECK(r.buf.counters().dropped == 1);  // the first was superseded before any tick used it
  r.buf.set_guard(now);
  CHECK(r.buf.offer(good(now - 10000, 2, 2), now) == ChunkResult::kStartGuard);
  CHECK(r.buf.offer(good(now, 3, 2), now) == ChunkResult::kAccepted);
}

TEST_CASE("latency compensation drops the steps already in the past", "[chunks]") {
  BufRig r;
  const int64_t now = kStart + 1000000;
  REQUIRE(r.buf.offer(good(now - 250000), now) == ChunkResult::kAccepted);
  REQUIRE(r.buf.activate_pending(now, r.anchor));
  CHECK(r.buf.counters().steps_dropped == 2);  // obs + 100 ms and obs + 200 ms are past
  CHECK(r.buf.covers(now - 250000 + 900000));
  CHECK_FALSE(r.buf.covers(now - 250000 + 900001));
  // A chunk whose every step is past is rejected outright.
  CHECK(r.buf.offer(good(now - 950000, 2), now) == ChunkResult::kTooOld);
}

TEST_CASE("Hermite reference: starts at the anchor and passes through the waypoints", "[chunks]") {
  ChunkBufferConfig cfg;
  cfg.smoothing_us = 0;
  BufRig r(cfg);
  const int64_t now = kStart + 1000000;
  auto c = good(now);
  for (int k = 0; k < 9; ++k) c.position[static_cast<size_t>(k)] = {0.30 + 0.01 * (k + 1), 0.0, 0.35};
  r.anchor.linear_velocity = Eigen::Vector3d(0.05, 0.0, 0.0);
  REQUIRE(r.buf.offer(c, now) == ChunkResult::kAccepted);
  REQUIRE(r.buf.activate_pending(now, r.anchor));
  ReferenceSample s;
  REQUIRE(r.buf.sample(now, &s));
  CHECK((s.position - r.anchor.position).norm() < 1e-12);
  CHECK((s.linear_velocity - r.anchor.linear_velocity).norm() < 1e-9);  // C1 at the seam
  for (int k = 0; k < 9; ++k) {
    REQUIRE(r.buf.sample(now + 100000 * (k + 1), &s));
    CHECK(s.position.x() == Approx(0.30 + 0.01 * (k + 1)).margin(1e-12));
  }
  // Monotone between waypoints, and holds after the last one.
  double prev = 0.0;
  for (int64_t t = now; t <= now + 1000000; t += 1000) {
    r.buf.sample(t, &s);
    CHECK(s.position.x() >= prev - 1e-12);
    CHECK(s.position.x() <= 0.39 + 1e-12);
    prev = s.position.x();
  }
  CHECK(s.linear_velocity.norm() == 0.0);
}

TEST_CASE("targets outside the workspace box or the joint limits are clamped and counted", "[chunks][hostile]") {
  BufRig r;
  const int64_t now = kStart + 1000000;
  auto c = gap::controller::testing::ee_chunk(now, 1, Eigen::Vector3d(5.0, -5.0, -1.0), kDown, 3.0);
  REQUIRE(r.buf.offer(c, now) == ChunkResult::kAccepted);
  CHECK(r.buf.counters().targets_clamped == 18);  // 9 positions, 9 grippers
  REQUIRE(r.buf.activate_pending(now, r.anchor));
  ReferenceSample s;
  r.buf.sample(now + 2000000, &s);
  const auto& ws = gap::controller::testing::gap6().cartesian();
  CHECK(s.position.x() == Approx(ws.workspace_max.x()));
  CHECK(s.position.y() == Approx(ws.workspace_min.y()));
  CHECK(s.position.z() == Approx(ws.workspace_min.z()));
  CHECK(s.gripper == 1.0);

  gap::action_chunk_t j = c;
  j.seq = 2;
  j.kind = gap::action_chunk_t::KIND_JOINT;
  j.num_joints = 6;
  j.joint_q.assign(9, std::vector<double>{10.0, -10.0, 0.0, 0.0, 0.0, 0.0});
  REQUIRE(r.buf.offer(j, now) == ChunkResult::kAccepted);
  REQUIRE(r.buf.activate_pending(now, r.anchor));
  r.buf.sample(now + 2000000, &s);
  const auto lim = JointTrajectory::limits_from(gap::controller::testing::gap6(), 1.0, 1.0);
  CHECK(s.q[0] == Approx(lim[0].upper));
  CHECK(s.q[1] == Approx(lim[1].lower));
}

TEST_CASE("temporal ensembling averages overlapping chunks with ACT weights", "[chunks]") {
  ChunkBufferConfig cfg;
  cfg.ensemble = true;
  cfg.ensemble_k = 0.5;
  BufRig r(cfg);
  const int64_t now = kStart + 1000000;
  auto a = gap::controller::testing::ee_chunk(now, 1, Eigen::Vector3d(0.40, 0.0, 0.35), kDown);
  auto b = gap::controller::testing::ee_chunk(now + 100000, 2, Eigen::Vector3d(0.50, 0.0, 0.35), kDown);
  REQUIRE(r.buf.offer(a, now) == ChunkResult::kAccepted);
  REQUIRE(r.buf.activate_pending(now, r.anchor));
  REQUIRE(r.buf.offer(b, now + 100000) == ChunkResult::kAccepted);
  REQUIRE(r.buf.activate_pending(now + 100000, r.anchor));
  ReferenceSample s;
  r.buf.sample(now + 800000, &s);  // both hold their targets there
  const double w0 = 1.0, w1 = std::exp(-0.5);
  CHECK(s.position.x() == Approx((w0 * 0.40 + w1 * 0.50) / (w0 + w1)).margin(1e-9));
}

TEST_CASE("smoothed reference: straight paths exact, corners cut by at most dv w / 4, C1", "[chunks]") {
  ChunkBufferConfig cfg;
  cfg.smoothing_us = 40000;
  BufRig r(cfg);
  const int64_t now = kStart + 1000000;
  // 0.1 m/s along x for 4 steps, then a stop: a velocity step of 0.1 m/s at now + 400 ms.
  auto c = good(now);
  for (int k = 0; k < 9; ++k) c.position[static_cast<size_t>(k)] = {0.30 + 0.01 * std::min(k + 1, 4), 0.0, 0.35};
  r.anchor.linear_velocity = Eigen::Vector3d(0.1, 0.0, 0.0);  // already moving: no seam kink
  REQUIRE(r.buf.offer(c, now) == ChunkResult::kAccepted);
  REQUIRE(r.buf.activate_pending(now, r.anchor));
  ReferenceSample s, prev;
  double worst_cut = 0.0, worst_dv = 0.0;
  r.buf.sample(now, &prev);
  CHECK((prev.position - r.anchor.position).norm() < 1e-12);
  CHECK((prev.linear_velocity - r.anchor.linear_velocity).norm() < 1e-12);
  for (int64_t t = now + 1000; t <= now + 1200000; t += 1000) {
    r.buf.sample(t, &s);
    const double exact = std::min(0.30 + 0.1 * static_cast<double>(t - now) * 1e-6, 0.34);
    worst_cut = std::max(worst_cut, std::fabs(s.position.x() - exact));
    worst_dv = std::max(worst_dv, std::fabs(s.linear_velocity.x() - prev.linear_velocity.x()));
    if (t < now + 350000) CHECK(s.position.x() == Approx(exact).margin(1e-12));  // straight: exact
    prev = s;
  }
  CHECK(worst_cut <= 0.1 * 0.04 / 4.0 + 1e-9);  // dv w / 4 = 1 mm
  CHECK(worst_dv <= 0.1 / 0.08 * 1e-3 + 1e-9);  // velocity ramps at dv / 2w: no step
  CHECK(s.position.x() == Approx(0.34).margin(1e-12));
  CHECK(s.linear_velocity.x() == 0.0);
}
