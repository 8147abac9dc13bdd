// gap::study statistics against known values (Wilson intervals of docs/RESULTS.md, textbook
// sample sizes, normal quantiles) and the bootstrap's determinism and limits.
#include <catch2/catch.hpp>

#include <cmath>

#include "gap/study/stats.hpp"

using namespace gap::study;

TEST_CASE("stats: normal quantiles") {
  CHECK(normal_quantile(0.975) == Approx(1.959963984540054).epsilon(1e-12));
  CHECK(normal_quantile(0.8) == Approx(0.8416212335729143).epsilon(1e-12));
  CHECK(normal_quantile(0.5) == Approx(0.0).margin(1e-12));
  CHECK(normal_quantile(0.001) == Approx(-3.090232306167813).epsilon(1e-10));
  CHECK(normal_quantile(0.999999) == Approx(4.753424308817089).epsilon(1e-9));
  CHECK_THROWS(normal_quantile(0.0));
  CHECK_THROWS(normal_quantile(1.0));
}

TEST_CASE("stats: Wilson 95% intervals (the values docs/RESULTS.md quotes)") {
  auto check = [](int64_t s, int64_t n, double lo, double hi) {
    const Interval w = wilson_interval(s, n);
    CHECK(w.low == Approx(lo).margin(1e-9));
    CHECK(w.high == Approx(hi).margin(1e-9));
  };
  check(42, 60, 0.5749129205308552, 0.8010183386123089);  // 70.0% [57.5, 80.1]
  check(60, 60, 0.93982814785791, 1.0);                    // 100% [94.0, 100]
  check(59, 60, 0.9114487027240993, 0.9970518402052136);  // 98.3% [91.1, 99.7]
  check(5, 10, 0.23659309051256405, 0.763406909487436);
  check(0, 10, 0.0, 0.27753279986288915);
  check(1, 1, 0.20654931437723745, 1.0);
  const Interval none = wilson_interval(0, 0);
  CHECK(none.low == 0.0);
  CHECK(none.high == 1.0);
  CHECK_THROWS(wilson_interval(3, 2));
}

TEST_CASE("stats: mean and sample standard deviation") {
  CHECK(mean({}) == 0.0);
  CHECK(sample_std({5.0}) == 0.0);
  CHECK(mean({1, 2, 3, 4}) == Approx(2.5));
  CHECK(sample_std({2, 4, 4, 4, 5, 5, 7, 9}) == Approx(2.138089935299395));  // population std 2
}

TEST_CASE("stats: rollouts needed to detect a difference (two proportions, alpha 0.05, power 0.8)") {
  CHECK(rollouts_to_detect(0.5, 0.6) == 388);  // Fleiss, no continuity correction: 387.3
  CHECK(rollouts_to_detect(0.6, 0.5) == 388);  // symmetric
  CHECK(rollouts_to_detect(0.9, 0.5) == 20);   // 19.38
  CHECK(rollouts_to_detect(0.7, 0.467) == 70); // 69.08: RESULTS.md's concat vs GAP, ood
  CHECK(rollouts_to_detect(0.4, 0.4) == -1);
  CHECK_THROWS(rollouts_to_detect(1.5, 0.5));
}

TEST_CASE("stats: paired bootstrap: limits, determinism, and agreement with the normal approximation") {
  // Every pair a = 1, b = 0: the difference is exactly 1 in every replicate.
  std::vector<PairedOutcome> all_one(30, PairedOutcome{0, true, false});
  PairedDifference d = paired_bootstrap(all_one, 2000, 7);
  CHECK(d.difference == 1.0);
  CHECK(d.ci.low == 1.0);
  CHECK(d.ci.high == 1.0);
  CHECK(d.pairs == 30);
  CHECK(d.groups == 1);
  CHECK(paired_bootstrap({}, 100, 1).pairs == 0);

  // 400 pairs, one group: 120 (1, 0), 40 (0, 1), the rest ties: d = 0.2, sd of d_i =
  // sqrt(E[d^2] - d^2) = sqrt(0.4 - 0.04) = 0.6; normal CI 0.2 +- 1.96 * 0.6 / 20.
  std::vector<PairedOutcome> pairs;
  for (int i = 0; i < 400; ++i) pairs.push_back({0, i < 120 || (i >= 160 && i < 280), (i >= 120 && i < 160) || (i >= 160 && i < 280)});
  d = paired_bootstrap(pairs, 20000, 1);
  CHECK(d.difference == Approx(0.2));
  CHECK(d.ci.low == Approx(0.2 - 1.96 * 0.03).margin(0.006));
  CHECK(d.ci.high == Approx(0.2 + 1.96 * 0.03).margin(0.006));
  const PairedDifference again = paired_bootstrap(pairs, 20000, 1);
  CHECK(again.ci.low == d.ci.low);  // bit for bit: same seed, same order
  CHECK(again.ci.high == d.ci.high);
  const PairedDifference other = paired_bootstrap(pairs, 20000, 2);
  CHECK(other.ci.low != d.ci.low);

  // Two training seeds that disagree (+1 everywhere vs 0 everywhere): the seed-level draw
  // puts both extremes in the interval, which a pooled bootstrap over rollouts would not.
  std::vector<PairedOutcome> split;
  for (int i = 0; i < 50; ++i) split.push_back({0, true, false});
  for (int i = 0; i < 50; ++i) split.push_back({1, true, true});
  d = paired_bootstrap(split, 4000, 3);
  CHECK(d.groups == 2);
  CHECK(d.difference == Approx(0.5));
  CHECK(d.ci.low == Approx(0.0));
  CHECK(d.ci.high == Approx(1.0));
}

TEST_CASE("stats: paired bootstrap with tasks as strata: each task's seeds redrawn within that task only") {
  // Task 0: two training seeds, every pair +1. Task 1: two seeds, every pair a tie. Kept as
  // strata, every replicate has 100 pairs at +1 and 100 at 0: the interval is the point 0.5.
  std::vector<PairedOutcome> pairs;
  for (int g = 0; g < 2; ++g)
    for (int i = 0; i < 50; ++i) pairs.push_back({g, true, false, 0});
  for (int g = 0; g < 2; ++g)
    for (int i = 0; i < 50; ++i) pairs.push_back({g, true, true, 1});
  const PairedDifference d = paired_bootstrap(pairs, 4000, 5);
  CHECK(d.strata == 2);
  CHECK(d.groups == 4);  // (task, seed), seed 0 of task 0 is not seed 0 of task 1
  CHECK(d.pairs == 200);
  CHECK(d.difference == Approx(0.5));
  CHECK(d.ci.low == Approx(0.5));
  CHECK(d.ci.high == Approx(0.5));
  // The same four groups as one task: tasks are then resampled too, and the interval opens.
  std::vector<PairedOutcome> one_task = pairs;
  for (size_t i = 0; i < one_task.size(); ++i) one_task[i] = {static_cast<int64_t>(i / 50), one_task[i].a, one_task[i].b, 0};
  const PairedDifference u = paired_bootstrap(one_task, 4000, 5);
  CHECK(u.strata == 1);
  CHECK(u.groups == 4);
  CHECK(u.ci.low < 0.3);
  CHECK(u.ci.high > 0.7);
  // One stratum, whatever its label, gives bit for bit what no stratum gives.
  std::vector<PairedOutcome> labelled = one_task;
  for (auto& p : labelled) p.stratum = 7;
  const PairedDifference l = paired_bootstrap(labelled, 4000, 5);
  CHECK(l.ci.low == u.ci.low);
  CHECK(l.ci.high == u.ci.high);
}
