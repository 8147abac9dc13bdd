// CPD: the O(n^2) DP equals the O(n^3) brute force; known switches are recovered; edge cases.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <random>

#include "cpd_trajectories.hpp"
#include "gap/trainer/cpd.hpp"
#include "gap/trainer/proprio.hpp"

using gap::trainer::CpdCost;
using gap::trainer::CpdParams;
using gap::trainer::Step7;

namespace {

std::vector<Step7> random_steps(std::mt19937& rng, int n) {
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_int_distribution<int> kind(0, 9);
  std::vector<Step7> s(static_cast<size_t>(n));
  for (auto& v : s) {
    const int k = kind(rng);
    for (int d = 0; d < 7; ++d) v[static_cast<size_t>(d)] = g(rng) * 0.01;
    if (k == 0) v = Step7{};                        // no motion at all
    if (k == 1) v[0] = v[1] = v[2] = 0.0;           // rotation only
    if (k == 2) v[3] = v[4] = v[5] = 0.0;           // translation only
    if (k <= 5) v[6] = 0.0;                         // gripper still most of the time
  }
  return s;
}

// Piecewise-straight motion: segment k moves along dirs[k] for lens[k] steps, with noise.
std::vector<Step7> piecewise(const std::vector<Step7>& dirs, const std::vector<int>& lens,
                             double noise, uint32_t seed, std::vector<int>* switches) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, noise);
  std::vector<Step7> s;
  for (size_t k = 0; k < dirs.size(); ++k) {
    if (k > 0) switches->push_back(static_cast<int>(s.size()));
    for (int i = 0; i < lens[k]; ++i) {
      Step7 v = dirs[k];
      for (int d = 0; d < 3; ++d) v[static_cast<size_t>(d)] += g(rng);          // position noise
      for (int d = 3; d < 6; ++d) v[static_cast<size_t>(d)] += 0.3 * g(rng);    // small rotation noise
      s.push_back(v);
    }
  }
  return s;
}

// Like gap-bench cpd's trajectory, and the zigzag that keeps the pruning bound loose.
std::vector<Step7> bench_like(std::mt19937& rng, int n, double noise) {
  return gap::trainer::testing::piecewise_steps(rng, n, noise);
}
std::vector<Step7> zigzag(std::mt19937& rng, int n) { return gap::trainer::testing::zigzag_steps(rng, n); }

CpdParams random_params(std::mt19937& rng, int trial) {
  std::uniform_int_distribution<int> mseg(1, 10);
  std::uniform_real_distribution<double> pen(0.0, 4.0), ab(-0.5, 2.0), be(-0.5, 0.5);
  CpdParams p;
  p.min_segment = mseg(rng);
  p.penalty = pen(rng);
  p.alpha = ab(rng);  // negative weights too: the bound uses |alpha| and min over signs
  p.beta = trial % 4 == 0 ? be(rng) : 2e-3;
  p.cost = trial % 5 == 4 ? CpdCost::kCosine : CpdCost::kGap;
  return p;
}

}  // namespace

TEST_CASE("the pruning bound: LB <= c and LB is superadditive") {
  std::mt19937 rng(4242);
  for (int trial = 0; trial < 200; ++trial) {
    const CpdParams p = random_params(rng, trial);
    const auto steps = trial % 2 == 0 ? random_steps(rng, 60) : bench_like(rng, 60, 0.004);
    std::uniform_int_distribution<int> pos(0, 60);
    for (int k = 0; k < 20; ++k) {
      int a = pos(rng), t = pos(rng), b = pos(rng);
      if (a > t) std::swap(a, t);
      if (t > b) std::swap(t, b);
      if (a > t) std::swap(a, t);
      INFO("trial " << trial << " a " << a << " t " << t << " b " << b);
      const double lab = gap::trainer::segment_lower_bound(steps, a, b, p);
      if (b > a) REQUIRE(lab <= gap::trainer::segment_cost_direct(steps, a, b, p) + 1e-12);
      REQUIRE(lab >= gap::trainer::segment_lower_bound(steps, a, t, p) +
                         gap::trainer::segment_lower_bound(steps, t, b, p) - 1e-12);
    }
  }
}

TEST_CASE("the bounds change nothing: same change points and cost to the bit, also vs brute force") {
  std::mt19937 rng(2024);
  int64_t pruned = 0, all = 0;
  for (int trial = 0; trial < 60; ++trial) {
    std::uniform_int_distribution<int> len(150, 1500);
    const int n = len(rng);
    const CpdParams p = random_params(rng, trial);
    std::vector<Step7> steps;
    switch (trial % 4) {
      case 0: steps = random_steps(rng, n); break;
      case 1: steps = bench_like(rng, n, 0.002); break;
      case 2: steps = bench_like(rng, n, 0.01); break;
      default: steps = zigzag(rng, n); break;
    }
    CpdParams full = p;  // the reference: every candidate in double
    full.prune = false;
    full.float_filter = false;
    CpdParams prune_only = p, float_only = p;
    prune_only.float_filter = false;
    float_only.prune = false;
    CpdParams portable = p;
    portable.simd = false;
    const auto a = gap::trainer::cpd_exact(steps, p);
    const auto b = gap::trainer::cpd_exact(steps, full);
    const auto c = gap::trainer::cpd_exact(steps, portable);
    INFO("trial " << trial << " n " << n << " min_segment " << p.min_segment << " penalty " << p.penalty);
    REQUIRE(a.change_points == b.change_points);
    REQUIRE(a.cost == b.cost);
    for (const CpdParams& q : {prune_only, float_only}) {
      const auto d = gap::trainer::cpd_exact(steps, q);
      REQUIRE(d.change_points == b.change_points);
      REQUIRE(d.cost == b.cost);
      REQUIRE(d.candidates <= b.candidates);
    }
    REQUIRE(a.candidates <= b.candidates);
    // The portable loop rounds differently (sqrt + div instead of rsqrt + Newton): it may pick
    // the other side of a near-tie, never a worse segmentation.
    REQUIRE(c.cost == Approx(a.cost).epsilon(1e-12));
    if (c.change_points != a.change_points)
      REQUIRE(gap::trainer::segmentation_cost(steps, c.change_points, p) ==
              Approx(gap::trainer::segmentation_cost(steps, a.change_points, p)).epsilon(1e-12));
    if (trial % 4 == 1) {
      pruned += a.candidates;
      all += b.candidates;
    }
  }
  // The bench-like trajectories are pruned for real (the comparison above is not vacuous).
  CHECK(static_cast<double>(pruned) < 0.5 * static_cast<double>(all));
  // The float filter alone skips most of the zigzag, which the lower bound cannot prune (on
  // CPUs without AVX-512 there is no float filter and both evaluate everything).
  std::mt19937 rz(31);
  const auto zz = zigzag(rz, 1500);
  CpdParams p0, pf, pn;
  pf.prune = false;
  pn.prune = false;
  pn.float_filter = false;
  const auto zf = gap::trainer::cpd_exact(zz, pf), zn = gap::trainer::cpd_exact(zz, pn);
  CHECK(zf.change_points == zn.change_points);
  CHECK(zf.cost == zn.cost);
  if (__builtin_cpu_supports("avx512f")) CHECK(zf.candidates < zn.candidates / 2);
  // Against the O(n^3) reference where pruning acts (n large enough for several tiles).
  for (uint32_t seed = 1; seed <= 4; ++seed) {
    std::mt19937 r2(seed);
    const auto steps = bench_like(r2, 520, 0.002);
    CpdParams p;
    p.penalty = seed % 2 == 0 ? 1.0 : 0.3;
    const auto fast = gap::trainer::cpd_exact(steps, p);
    CpdParams full = p;
    full.prune = false;
    full.float_filter = false;
    REQUIRE(fast.candidates < gap::trainer::cpd_exact(steps, full).candidates);
    const auto slow = gap::trainer::cpd_brute_force(steps, p);
    REQUIRE(fast.change_points == slow.change_points);
    REQUIRE(fast.cost == Approx(slow.cost).margin(1e-9));
  }
}

TEST_CASE("two threads split the surviving tiles without changing the result") {
  std::mt19937 rng(99);
  for (int kind = 0; kind < 2; ++kind) {
    // zigzag: the lower bound prunes nothing (the second thread starts without the float
    // filter); bench-like: mostly pruned.
    const auto steps = kind == 0 ? zigzag(rng, 6000) : bench_like(rng, 6000, 0.002);
    CpdParams one;
    CpdParams two = one;
    two.threads = 2;
    CpdParams ref = one;
    ref.prune = false;
    ref.float_filter = false;
    CpdParams ref2 = ref;
    ref2.threads = 2;
    const auto a = gap::trainer::cpd_exact(steps, one);
    const auto b = gap::trainer::cpd_exact(steps, two);
    const auto c = gap::trainer::cpd_exact(steps, ref2);
    CHECK(a.change_points == b.change_points);
    CHECK(a.cost == b.cost);
    CHECK(c.change_points == a.change_points);
    CHECK(c.cost == a.cost);
  }
}

TEST_CASE("exact DP equals brute force on random small trajectories") {
  std::mt19937 rng(12345);
  int ties = 0;
  for (int trial = 0; trial < 300; ++trial) {
    std::uniform_int_distribution<int> len(1, 48), mseg(1, 6);
    std::uniform_real_distribution<double> pen(0.0, 4.0), ab(0.0, 2.0);
    CpdParams p;
    p.min_segment = mseg(rng);
    p.penalty = pen(rng);
    p.alpha = ab(rng);
    p.beta = trial % 3 == 0 ? 0.5 : 2e-3;
    p.cost = trial % 5 == 4 ? CpdCost::kCosine : CpdCost::kGap;
    const auto steps = random_steps(rng, len(rng));
    const auto fast = gap::trainer::cpd_exact(steps, p);
    const auto slow = gap::trainer::cpd_brute_force(steps, p);
    CpdParams portable = p;
    portable.simd = false;  // the portable loop must agree too (AVX-512 is used where present)
    const auto plain = gap::trainer::cpd_exact(steps, portable);
    REQUIRE(plain.cost == Approx(fast.cost).margin(1e-9));
    REQUIRE(plain.change_points == fast.change_points);
    INFO("trial " << trial << " n " << steps.size() << " min_segment " << p.min_segment);
    REQUIRE(fast.cost == Approx(slow.cost).margin(1e-9));
    // Indices must agree except at exact ties (zero-motion steps make some splits
    // interchangeable); then both segmentations must be optimal.
    if (fast.change_points != slow.change_points) {
      ++ties;
      REQUIRE(gap::trainer::segmentation_cost(steps, slow.change_points, p) ==
              Approx(fast.cost).margin(1e-9));
    }
    REQUIRE(gap::trainer::segmentation_cost(steps, fast.change_points, p) ==
            Approx(fast.cost).margin(1e-9));
    for (size_t k = 0; k < fast.change_points.size(); ++k) {
      const int prev = k == 0 ? 0 : fast.change_points[k - 1];
      REQUIRE(fast.change_points[k] - prev >= p.min_segment);
    }
    if (!fast.change_points.empty())
      REQUIRE(static_cast<int>(steps.size()) - fast.change_points.back() >= p.min_segment);
  }
  CHECK(ties <= 15);  // ties are rare: the index comparison is a real test
}

TEST_CASE("known switches of piecewise-straight trajectories are recovered") {
  const std::vector<Step7> dirs = {
      {0.01, 0, 0, 0, 0, 0, 0},       // move along x
      {0, 0.01, 0, 0, 0, 0, 0},       // then y
      {0, 0, -0.01, 0, 0, 0.02, 0},   // down while turning
      {0, 0, 0.01, 0, 0, 0, -0.05},   // lift while closing the gripper
      {-0.007, 0.007, 0.004, 0, 0, 0, 0}};
  const std::vector<int> lens = {30, 25, 40, 12, 35};
  for (uint32_t seed = 1; seed <= 10; ++seed) {
    std::vector<int> truth;
    const auto steps = piecewise(dirs, lens, 0.0015, seed, &truth);
    CpdParams p;
    const auto r = gap::trainer::cpd_exact(steps, p);
    REQUIRE(r.change_points.size() == truth.size());
    for (size_t k = 0; k < truth.size(); ++k) REQUIRE(std::abs(r.change_points[k] - truth[k]) <= 1);
    const auto b = gap::trainer::cpd_brute_force(steps, p);
    REQUIRE(b.change_points == r.change_points);
  }
}

TEST_CASE("known switches of a long piecewise-straight trajectory, with the bounds active") {
  // 40 phases (the 5 directions above, with varying lengths), ~1800 steps: far tiles are
  // skipped, and the result is the reference's (every candidate in double) to the bit.
  const std::vector<Step7> base = {{0.01, 0, 0, 0, 0, 0, 0},
                                   {0, 0.01, 0, 0, 0, 0, 0},
                                   {0, 0, -0.01, 0, 0, 0.02, 0},
                                   {0, 0, 0.01, 0, 0, 0, -0.05},
                                   {-0.007, 0.007, 0.004, 0, 0, 0, 0}};
  std::vector<Step7> dirs;
  std::vector<int> lens;
  std::mt19937 rng(8);
  std::uniform_int_distribution<int> len(15, 75);
  for (int k = 0; k < 40; ++k) {
    dirs.push_back(base[static_cast<size_t>(k % 5)]);
    lens.push_back(len(rng));
  }
  std::vector<int> truth;
  const auto steps = piecewise(dirs, lens, 0.0015, 3, &truth);
  CpdParams p;
  CpdParams ref = p;
  ref.prune = false;
  ref.float_filter = false;
  const auto r = gap::trainer::cpd_exact(steps, p);
  const auto q = gap::trainer::cpd_exact(steps, ref);
  REQUIRE(r.change_points.size() == truth.size());
  for (size_t k = 0; k < truth.size(); ++k) REQUIRE(std::abs(r.change_points[k] - truth[k]) <= 1);
  CHECK(r.change_points == q.change_points);
  CHECK(r.cost == q.cost);
  CHECK(r.candidates < q.candidates / 4);
}

TEST_CASE("long trajectories: two threads, the portable loop and one thread agree") {
  std::mt19937 rng(77);
  const auto steps = random_steps(rng, 3000);
  CpdParams one;
  CpdParams two = one;
  two.threads = 2;
  CpdParams plain = one;
  plain.simd = false;
  const auto a = gap::trainer::cpd_exact(steps, one);
  const auto b = gap::trainer::cpd_exact(steps, two);
  const auto c = gap::trainer::cpd_exact(steps, plain);
  CHECK(a.change_points == b.change_points);
  CHECK(a.cost == b.cost);
  CHECK(a.change_points == c.change_points);
  CHECK(a.cost == Approx(c.cost).epsilon(1e-12));
  CHECK(gap::trainer::segmentation_cost(steps, a.change_points, one) == Approx(a.cost).epsilon(1e-9));
}

TEST_CASE("zero motion, a single step and identical states") {
  CpdParams p;
  // Zero motion: every cosine is 0 and every gripper sign (0) agrees with the segment's (0).
  std::vector<Step7> zero(50, Step7{});
  auto r = gap::trainer::cpd_exact(zero, p);
  CHECK(r.change_points.empty());
  CHECK(r.cost == Approx(p.penalty - p.beta * 50));
  CHECK(gap::trainer::cpd_brute_force(zero, p).cost == Approx(r.cost));
  // A single step agrees perfectly with itself.
  std::vector<Step7> one = {Step7{0.01, 0, 0, 0.1, 0, 0, 0.2}};
  r = gap::trainer::cpd_exact(one, p);
  CHECK(r.change_points.empty());
  CHECK(r.cost == Approx(p.penalty - 1.0 - p.alpha - p.beta));
  // States that never change: motion_steps gives zeros; one state gives no steps at all.
  std::vector<gap::trainer::State7> same(20, gap::trainer::State7{0.3f, -0.1f, 0.5f, 1, 2, 3, 1});
  const auto steps = gap::trainer::motion_steps(same);
  REQUIRE(steps.size() == 19);
  CHECK(gap::trainer::cpd_exact(steps, p).change_points.empty());
  CHECK(gap::trainer::motion_steps({same[0]}).empty());
  CHECK(gap::trainer::cpd_exact({}, p).cost == 0.0);
  // Bad parameters and non-finite input are errors, not crashes.
  CpdParams bad;
  bad.min_segment = 0;
  CHECK_THROWS_AS(gap::trainer::cpd_exact(one, bad), std::invalid_argument);
  std::vector<Step7> nan = {Step7{std::nan(""), 0, 0, 0, 0, 0, 0}};
  CHECK_THROWS_AS(gap::trainer::cpd_exact(nan, p), std::invalid_argument);
  // Hostile but finite: a huge min_segment is one segment; huge steps (squares overflow) give
  // some valid segmentation (NaN costs never win), never a crash, with and without the bounds.
  CpdParams huge_seg = p;
  huge_seg.min_segment = std::numeric_limits<int>::max();
  CHECK(gap::trainer::cpd_exact(zero, huge_seg).change_points.empty());
  std::mt19937 rng(5);
  auto wild = bench_like(rng, 700, 0.002);
  for (size_t i = 0; i < wild.size(); i += 7) wild[i][static_cast<size_t>(i % 7)] = i % 2 ? 1e200 : -1e300;
  CpdParams full = p;
  full.prune = false;
  full.float_filter = false;
  for (const auto& w : {gap::trainer::cpd_exact(wild, p), gap::trainer::cpd_exact(wild, full)}) {
    for (size_t k = 0; k < w.change_points.size(); ++k) {
      CHECK(w.change_points[k] >= p.min_segment);
      CHECK(w.change_points[k] <= static_cast<int>(wild.size()) - p.min_segment);
      if (k > 0) CHECK(w.change_points[k] - w.change_points[k - 1] >= p.min_segment);
    }
  }
}

TEST_CASE("orientation through +-pi stays continuous: no false change point") {
  // Yaw turns steadily from 170 deg to 250 deg (through +-180) while moving along x: one phase.
  gap::trainer::ProprioTracker tracker;
  std::vector<gap::trainer::State7> states;
  for (int i = 0; i <= 60; ++i) {
    const double yaw = (170.0 + 80.0 * i / 60.0) * M_PI / 180.0;
    const double pos[3] = {0.01 * i, 0.2, 0.3};
    const double q[4] = {std::cos(yaw / 2), 0, 0, std::sin(yaw / 2)};
    states.push_back(tracker.update(pos, q, 1.0));
  }
  // theta_z rises monotonically past pi instead of jumping to -pi.
  for (size_t i = 1; i < states.size(); ++i) REQUIRE(states[i][5] > states[i - 1][5]);
  CHECK(states.back()[5] - states.front()[5] == Approx(80.0 * M_PI / 180.0).epsilon(1e-4));
  const auto steps = gap::trainer::motion_steps(states);
  CpdParams p;
  const auto r = gap::trainer::cpd_exact(steps, p);
  CHECK(r.change_points.empty());
  // The steps all agree: cost is -(1 + alpha + beta) per step plus one penalty.
  CHECK(r.cost == Approx(p.penalty - 60 * (1 + p.alpha + p.beta)).epsilon(1e-4));
}

TEST_CASE("theta is measured from tool-down: a sub-milliradian tilt cannot flip it") {
  // Tool-down is a rotation by pi: the rotation vector of the orientation itself is +-pi
  // by the sign of the tilt. Measured from tool-down, both tilts give theta ~ 0.
  for (const double tilt : {-5e-4, -1e-6, 0.0, 1e-6, 5e-4}) {
    gap::trainer::ProprioTracker tracker;
    const Eigen::Quaterniond q = Eigen::Quaterniond(Eigen::AngleAxisd(tilt, Eigen::Vector3d::UnitY())) *
                                 Eigen::Quaterniond(0.0, 1.0, 0.0, 0.0);
    const double qw[4] = {q.w(), q.x(), q.y(), q.z()};
    const double pos[3] = {0.4, 0.0, 0.2};
    const auto s = tracker.update(pos, qw, 1.0);
    for (int k = 3; k < 6; ++k) CHECK(std::abs(s[static_cast<size_t>(k)]) <= std::abs(tilt) + 1e-7);
  }
}
