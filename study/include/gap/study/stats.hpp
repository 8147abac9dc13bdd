#pragma once
/// @file stats.hpp
/// The statistics of a study (docs/study.md, "Statistics"): pure functions, deterministic.

#include <cstdint>
#include <vector>

namespace gap::study {

struct Interval {
  double low = 0.0, high = 0.0;
};

/// Standard normal quantile (inverse CDF), |error| < 1e-9 for p in (0, 1).
double normal_quantile(double p);

/// Wilson score interval of a binomial proportion, `successes` of `n`, two-sided level
/// `confidence` (0.95). n = 0: [0, 1].
Interval wilson_interval(int64_t successes, int64_t n, double confidence = 0.95);

/// Mean and sample standard deviation (n - 1; 0 for fewer than two values).
double mean(const std::vector<double>& v);
double sample_std(const std::vector<double>& v);

/// One pair of rollouts: methods a and b on the same placement (eval seed, episode,
/// placement seed) with the same training seed (`group`), in one task (`stratum`).
struct PairedOutcome {
  int64_t group = 0;
  bool a = false, b = false;
  int64_t stratum = 0;  ///< a fixed block (the task): never resampled, its groups only within it
};

struct PairedDifference {
  double difference = 0.0;  ///< mean(a) - mean(b) over the pairs, in [-1, 1]
  Interval ci;              ///< bootstrap percentile interval of `difference`
  int64_t pairs = 0;
  int64_t groups = 0;  ///< distinct (stratum, group)
  int64_t strata = 0;
};

/// The paired difference a - b with a two-level bootstrap: each replicate draws the groups
/// (training seeds) with replacement, then within each drawn group its pairs with
/// replacement, so both the training-seed and the placement variance are in the interval.
/// With one group it is the plain paired bootstrap. Several strata (tasks pooled): the
/// strata are kept as they are and each replicate redraws every stratum's own groups from
/// that stratum only, so the interval is for the mean effect over exactly these tasks, and a
/// task with more pairs weighs more. One stratum gives the same numbers as before strata
/// existed. Deterministic: mt19937_64(`seed`) and the pairs in the order given. No pairs:
/// difference 0, ci [0, 0], pairs 0.
PairedDifference paired_bootstrap(const std::vector<PairedOutcome>& pairs, int64_t samples, uint64_t seed,
                                  double confidence = 0.95);

/// Rollouts per method needed to detect success rates p_a vs p_b with a two-sided test at
/// `alpha` with `power` (two independent proportions, normal approximation without continuity
/// correction, Fleiss): n = (z_{1-alpha/2} sqrt(2 pbar qbar) + z_power sqrt(pa qa + pb qb))^2
/// / (pa - pb)^2, rounded up. -1 when p_a == p_b (no effect to detect).
int64_t rollouts_to_detect(double p_a, double p_b, double alpha = 0.05, double power = 0.8);

}  // namespace gap::study
