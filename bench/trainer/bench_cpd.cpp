// gap-bench cpd: exact CPD on a 10,000-step trajectory: the default (lower-bound pruning and
// the float32 filter), each bound alone and neither (the reference), on 1 and 2 threads; a
// straight motion and a zigzag built against the lower bound;
// the O(n^3) brute force on a smaller n (it would take hours at 10,000), with the measured
// ratio at that n and the brute force extrapolated to 10,000 by n^3 scaling. Every timing is
// reported as best and median of its repeats (wall-clock and thread CPU), from the same runs.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <iostream>
#include <random>
#include <utility>

#include <time.h>

#include "cpd_trajectories.hpp"
#include "gap/common/app.hpp"
#include "gap/trainer/cpd.hpp"

using namespace gap::trainer;

namespace {

// Piecewise motion: a random direction every 20-80 steps, with per-step noise.
std::vector<Step7> trajectory(int n, uint32_t seed) {
  std::mt19937 rng(seed);
  return testing::piecewise_steps(rng, n, 0.002);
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

// Against the bound (cpd_trajectories.hpp): the DP evaluates nearly every candidate.
std::vector<Step7> zigzag(int n, uint32_t seed) {
  std::mt19937 rng(seed);
  return testing::zigzag_steps(rng, n);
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

double frac(int64_t part, int64_t all) { return static_cast<double>(part) / static_cast<double>(std::max<int64_t>(all, 1)); }

constexpr int kN = 10000, kNSmall = 400;
constexpr double kLimitMs = 50.0;

// The configurations compared: the default and each bound alone on the same DP, and the
// reference that evaluates every candidate in double (the DP before the bounds).
struct Configs {
  CpdParams p, p2, prune_only, float_only, full, full2, portable;
  Configs() {
    p2.threads = 2;  // p: the defaults: prune and float filter on, 1 thread, AVX-512 where present
    prune_only.float_filter = false;
    float_only.prune = false;
    full.prune = false;
    full.float_filter = false;
    full2 = full;
    full2.threads = 2;
    portable = full;
    portable.simd = false;
  }
};

// The random piecewise trajectory at n = 10000: every configuration, all of them required to
// give the same result to the bit. `exact_cpu_ms` gets the default's median CPU time.
nlohmann::json random_section(const Configs& k, double* exact_cpu_ms) {
  const auto big = trajectory(kN, 7);
  CpdResult r, r2, rpo, rfo, rf, rf2, rp;
  // Warm up (page faults of the first allocation, CPU clock), then the measured repeats.
  r = cpd_exact(big, k.p);
  const Timing t1 = time_runs(21, [&] { r = cpd_exact(big, k.p); });
  const Timing t2 = time_runs(21, [&] { r2 = cpd_exact(big, k.p2); });
  const Timing tpo = time_runs(11, [&] { rpo = cpd_exact(big, k.prune_only); });
  const Timing tfo = time_runs(5, [&] { rfo = cpd_exact(big, k.float_only); });
  const Timing tf = time_runs(5, [&] { rf = cpd_exact(big, k.full); });
  const Timing tf2 = time_runs(5, [&] { rf2 = cpd_exact(big, k.full2); });
  const Timing tp = time_runs(3, [&] { rp = cpd_exact(big, k.portable); });
  *exact_cpu_ms = t1.median_cpu_ms;
  return {
      {"trajectory", "a random 7-d direction every 20-80 steps, noise 0.2 x direction scale (seed 7)"},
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
      {"candidates_all", rf.candidates},
      {"candidates_double", r.candidates},
      {"candidates_float", r.candidates_float},
      {"candidates_double_fraction", frac(r.candidates, rf.candidates)},
      // One bound at a time, and neither (the reference: every candidate in double, the DP
      // before this change); all must give the same result to the bit.
      {"prune_only", to_json(tpo)},
      {"prune_only_candidates_double_fraction", frac(rpo.candidates, rf.candidates)},
      {"float_only", to_json(tfo)},
      {"float_only_candidates_double_fraction", frac(rfo.candidates, rf.candidates)},
      {"reference_ms", tf.median_ms},
      {"reference", to_json(tf)},
      {"reference_2threads", to_json(tf2)},
      {"same_result_as_reference", same(r, rf) && same(rpo, rf) && same(rfo, rf) && same(rf2, rf)},
      {"portable_reference", to_json(tp)},
      {"portable_same_change_points", rp.change_points == rf.change_points},
      {"portable_cost_diff", rp.cost - rf.cost},
      {"change_points", r.change_points.size()},
      {"cost", r.cost}};
}

// One straight motion (one segment).
nlohmann::json straight_section(const Configs& k) {
  const auto line = straight(kN, 9);
  CpdResult s1, sf;
  const Timing ts1 = time_runs(5, [&] { s1 = cpd_exact(line, k.p); });
  const Timing tsf = time_runs(3, [&] { sf = cpd_exact(line, k.full); });
  return {{"straight", to_json(ts1)},
          {"straight_reference", to_json(tsf)},
          {"straight_candidates_double_fraction", frac(s1.candidates, sf.candidates)},
          {"straight_same_result", same(s1, sf)}};
}

// Against the lower bound (the pruning's bad case): the float filter carries it.
nlohmann::json zigzag_section(const Configs& k) {
  const auto zz = zigzag(kN, 10);
  CpdResult z1, z2, zpo, zf;
  const Timing tz1 = time_runs(7, [&] { z1 = cpd_exact(zz, k.p); });
  const Timing tz2 = time_runs(7, [&] { z2 = cpd_exact(zz, k.p2); });
  const Timing tzpo = time_runs(3, [&] { zpo = cpd_exact(zz, k.prune_only); });
  const Timing tzf = time_runs(3, [&] { zf = cpd_exact(zz, k.full); });
  return {{"zigzag_ms", tz1.median_ms},
          {"zigzag", to_json(tz1)},
          {"zigzag_2threads", to_json(tz2)},
          {"zigzag_prune_only", to_json(tzpo)},
          {"zigzag_reference", to_json(tzf)},
          {"zigzag_candidates_double_fraction", frac(z1.candidates, zf.candidates)},
          {"zigzag_prune_only_candidates_double_fraction", frac(zpo.candidates, zf.candidates)},
          {"zigzag_same_result", same(z1, zf) && same(z2, zf) && same(zpo, zf)}};
}

// The brute force at n = 400, and extrapolated to n by n^3 against the default's CPU time.
nlohmann::json brute_force_section(const Configs& k, double exact_cpu_ms) {
  const auto small = trajectory(kNSmall, 8);
  CpdResult a, af, b;
  const Timing ta = time_runs(9, [&] { a = cpd_exact(small, k.p); });  // (too short for the bounds to matter)
  const Timing taf = time_runs(9, [&] { af = cpd_exact(small, k.full); });
  const Timing tb = time_runs(1, [&] { b = cpd_brute_force(small, k.p); });
  const double scale = static_cast<double>(kN) / kNSmall;
  const double brute_ext = tb.median_cpu_ms * scale * scale * scale;
  return {{"n_small", kNSmall},
          {"exact_small_ms", ta.median_cpu_ms},
          {"reference_small_ms", taf.median_cpu_ms},
          {"brute_force_small_ms", tb.median_cpu_ms},
          {"ratio_at_n_small", tb.median_cpu_ms / std::max(ta.median_cpu_ms, 1e-6)},
          {"same_result_at_n_small", a.change_points == b.change_points && af.change_points == b.change_points},
          {"cost_diff_at_n_small", a.cost - b.cost},
          {"brute_force_extrapolated_ms_at_n", brute_ext},
          {"ratio_extrapolated_at_n", brute_ext / std::max(exact_cpu_ms, 1e-6)},
          {"small_times", "cpu ms (median)"},
          {"scaling", "exact O(n^2) worst case (pruning skips provably worse starts), brute force O(n^3); "
                      "extrapolation = brute_small * (n/n_small)^3"}};
}

int run_bench() {
  const Configs k;
  double exact_cpu_ms = 0;
  nlohmann::json j = {{"bench", "cpd"}, {"n", kN}, {"exact_limit_ms", kLimitMs}};
  j.update(random_section(k, &exact_cpu_ms));
  j.update(straight_section(k));
  j.update(zigzag_section(k));
  j.update(brute_force_section(k, exact_cpu_ms));
  std::cout << j.dump() << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-bench cpd: exact CPD on 10000-step trajectories (bounds, threads) vs brute force at n = 400 (JSON on stdout)", "gap-bench cpd"};
  return gap::run_main(app, argc, argv, run_bench);
}
