// gap-bench cpd: exact CPD on a 10,000-step trajectory, with and without the exact pruning,
// on 1 and 2 threads; the pruning's worst case (one straight motion, nothing can be pruned);
// the O(n^3) brute force on a smaller n (it would take hours at 10,000), with the measured
// ratio at that n and the brute force extrapolated to 10,000 by n^3 scaling. Every timing is
// reported as best and median of its repeats (wall-clock and thread CPU), from the same runs.
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <iostream>
#include <random>
#include <utility>

#include <time.h>

#include "gap/trainer/cpd.hpp"

using namespace gap::trainer;

namespace {

// Piecewise motion: a random direction every 20-80 steps, with per-step noise.
std::vector<Step7> trajectory(int n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_int_distribution<int> seglen(20, 80);
  std::vector<Step7> s;
  while (static_cast<int>(s.size()) < n) {
    Step7 dir;
    for (auto& v : dir) v = 0.01 * g(rng);
    const int len = seglen(rng);
    for (int i = 0; i < len && static_cast<int>(s.size()) < n; ++i) {
      Step7 v = dir;
      for (auto& c : v) c += 0.002 * g(rng);
      s.push_back(v);
    }
  }
  return s;
}

// One direction throughout, with noise: one segment. Far starts are still pruned, as by PELT:
// splitting costs a penalty that the straight motion does not pay back.
std::vector<Step7> straight(int n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, 0.002);
  std::vector<Step7> s(static_cast<size_t>(n));
  const Step7 dir = {0.01, -0.005, 0.003, 0.01, 0.0, -0.01, 0.01};
  for (auto& v : s) {
    v = dir;
    for (auto& c : v) c += g(rng);
  }
  return s;
}

// Against the bound: long steps along x alternate with short steps along y (and the same for
// rotation). The segment motion points along x, so c(a, b) ~ -(b - a) / 2 per term, while the
// best direction (the bound's) is the diagonal, -(b - a) / sqrt(2): the bound stays loose by
// ~0.2 per step, far starts are not pruned and the DP evaluates nearly every candidate.
std::vector<Step7> zigzag(int n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, 0.0005);
  std::vector<Step7> s(static_cast<size_t>(n));
  for (size_t i = 0; i < s.size(); ++i) {
    Step7 v = i % 2 == 0 ? Step7{0.02, 0, 0, 0.02, 0, 0, 0.01} : Step7{0, 0.004, 0, 0, 0.004, 0, 0.01};
    for (auto& c : v) c += g(rng);
    s[i] = v;
  }
  return s;
}

double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

struct Timing {
  double best_ms = 0, median_ms = 0;          // wall-clock
  double best_cpu_ms = 0, median_cpu_ms = 0;  // this thread's CPU (a helper thread's is not counted)
  int reps = 0;
};

// The CPU time is what to judge on a shared, overloaded machine (wall-clock then includes time
// spent waiting for a core); with 2 threads only the wall-clock says what the second one gave.
template <class F>
Timing time_runs(int reps, F&& f) {
  std::vector<double> t, c;
  for (int r = 0; r < reps; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    const double c0 = thread_cpu_ms();
    f();
    c.push_back(thread_cpu_ms() - c0);
    t.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(t.begin(), t.end());
  std::sort(c.begin(), c.end());
  return {t.front(), t[t.size() / 2], c.front(), c[c.size() / 2], reps};
}

nlohmann::json to_json(const Timing& t) {
  return {{"best_ms", t.best_ms}, {"median_ms", t.median_ms}, {"best_cpu_ms", t.best_cpu_ms},
          {"median_cpu_ms", t.median_cpu_ms}, {"reps", t.reps}};
}

bool same(const CpdResult& a, const CpdResult& b) { return a.change_points == b.change_points && a.cost == b.cost; }

}  // namespace

int main() {
  const int n = 10000, n_small = 400;
  constexpr double kLimitMs = 50.0;
  CpdParams p;  // prune = true, threads = 1, AVX-512 where present: the defaults
  CpdParams p2 = p;
  p2.threads = 2;
  CpdParams full = p;
  full.prune = false;
  CpdParams full2 = full;
  full2.threads = 2;
  CpdParams portable = p;
  portable.simd = false;
  const auto big = trajectory(n, 7);
  CpdResult r, r2, rf, rf2, rp;
  // Warm up (page faults of the first allocation, CPU clock), then the measured repeats.
  r = cpd_exact(big, p);
  const Timing t1 = time_runs(21, [&] { r = cpd_exact(big, p); });
  const Timing t2 = time_runs(21, [&] { r2 = cpd_exact(big, p2); });
  const Timing tp = time_runs(5, [&] { rp = cpd_exact(big, portable); });
  const Timing tf = time_runs(5, [&] { rf = cpd_exact(big, full); });
  const Timing tf2 = time_runs(5, [&] { rf2 = cpd_exact(big, full2); });
  const auto line = straight(n, 9);
  CpdResult s1, s2, sf;
  const Timing ts1 = time_runs(5, [&] { s1 = cpd_exact(line, p); });
  const Timing ts2 = time_runs(5, [&] { s2 = cpd_exact(line, p2); });
  const Timing tsf = time_runs(3, [&] { sf = cpd_exact(line, full); });
  const auto zz = zigzag(n, 10);
  CpdResult z1, z2, zf;
  const Timing tz1 = time_runs(5, [&] { z1 = cpd_exact(zz, p); });
  const Timing tz2 = time_runs(5, [&] { z2 = cpd_exact(zz, p2); });
  const Timing tzf = time_runs(3, [&] { zf = cpd_exact(zz, full); });
  const auto small = trajectory(n_small, 8);
  CpdResult a, af, b;
  const Timing ta = time_runs(9, [&] { a = cpd_exact(small, p); });
  const Timing taf = time_runs(9, [&] { af = cpd_exact(small, full); });
  const Timing tb = time_runs(1, [&] { b = cpd_brute_force(small, p); });
  const double scale = static_cast<double>(n) / n_small;
  const double brute_ext = tb.median_cpu_ms * scale * scale * scale;
  nlohmann::json j = {
      {"bench", "cpd"},
      {"n", n},
      {"trajectory", "a random 7-d direction every 20-80 steps, noise 0.2 x direction scale (seed 7)"},
      {"exact_limit_ms", kLimitMs},
      // The default path (pruned, 1 thread): median wall-clock and thread CPU; best of 21.
      {"exact_ms", t1.median_ms},
      {"exact_best_ms", t1.best_ms},
      {"exact_cpu_ms", t1.median_cpu_ms},
      {"exact_ok", t1.median_ms <= kLimitMs},
      {"exact", to_json(t1)},
      {"exact_2threads_ms", t2.median_ms},
      {"exact_2threads_best_ms", t2.best_ms},
      {"exact_2threads_ok", t2.median_ms <= kLimitMs},
      {"exact_2threads", to_json(t2)},
      {"exact_2threads_same_result", same(r2, r)},
      {"candidates_evaluated", r.candidates},
      {"candidates_all", rf.candidates},
      {"candidates_fraction", static_cast<double>(r.candidates) / static_cast<double>(std::max<int64_t>(rf.candidates, 1))},
      // Without pruning: every candidate (the O(n^2) DP of before), same result to the bit.
      {"unpruned_ms", tf.median_ms},
      {"unpruned_best_ms", tf.best_ms},
      {"unpruned", to_json(tf)},
      {"unpruned_2threads", to_json(tf2)},
      {"pruned_same_result", same(r, rf)},
      {"unpruned_2threads_same_result", same(rf2, rf)},
      {"portable_loop_ms", tp.median_ms},
      {"portable_loop", to_json(tp)},
      {"portable_same_result", rp.change_points == r.change_points},
      {"portable_cost_diff", rp.cost - r.cost},
      {"change_points", r.change_points.size()},
      {"cost", r.cost},
      // One straight motion (one segment).
      {"straight_ms", ts1.median_ms},
      {"straight", to_json(ts1)},
      {"straight_2threads", to_json(ts2)},
      {"straight_unpruned", to_json(tsf)},
      {"straight_candidates_fraction",
       static_cast<double>(s1.candidates) / static_cast<double>(std::max<int64_t>(sf.candidates, 1))},
      {"straight_same_result", same(s1, sf) && same(s2, sf)},
      // Against the bound (the pruning's bad case): near O(n^2).
      {"zigzag_ms", tz1.median_ms},
      {"zigzag", to_json(tz1)},
      {"zigzag_2threads", to_json(tz2)},
      {"zigzag_unpruned", to_json(tzf)},
      {"zigzag_candidates_fraction",
       static_cast<double>(z1.candidates) / static_cast<double>(std::max<int64_t>(zf.candidates, 1))},
      {"zigzag_same_result", same(z1, zf) && same(z2, zf)},
      {"n_small", n_small},
      {"exact_small_ms", ta.median_cpu_ms},
      {"unpruned_small_ms", taf.median_cpu_ms},
      {"brute_force_small_ms", tb.median_cpu_ms},
      {"ratio_at_n_small", tb.median_cpu_ms / std::max(ta.median_cpu_ms, 1e-6)},
      {"same_result_at_n_small", a.change_points == b.change_points && af.change_points == b.change_points},
      {"cost_diff_at_n_small", a.cost - b.cost},
      {"brute_force_extrapolated_ms_at_n", brute_ext},
      {"ratio_extrapolated_at_n", brute_ext / std::max(t1.median_cpu_ms, 1e-6)},
      {"small_times", "cpu ms (median)"},
      {"scaling", "exact O(n^2) worst case (pruning skips provably worse starts), brute force O(n^3); "
                  "extrapolation = brute_small * (n/n_small)^3"}};
  std::cout << j.dump() << std::endl;
  return 0;
}
