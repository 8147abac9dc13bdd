#pragma once
// Synthetic motion-step sequences for the CPD tests and gap-bench cpd (one definition, so the
// test's "bench-like" cases are the bench's trajectories).

#include <random>
#include <vector>

#include "gap/trainer/cpd.hpp"

namespace gap::trainer::testing {

/// Piecewise motion: a random direction every 20-80 steps, per-step noise of `noise`.
inline std::vector<Step7> piecewise_steps(std::mt19937& rng, int n, double noise) {
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_int_distribution<int> seglen(20, 80);
  std::vector<Step7> s;
  while (static_cast<int>(s.size()) < n) {
    Step7 dir;
    for (auto& v : dir) v = 0.01 * g(rng);
    const int len = seglen(rng);
    for (int i = 0; i < len && static_cast<int>(s.size()) < n; ++i) {
      Step7 v = dir;
      for (auto& c : v) c += noise * g(rng);
      s.push_back(v);
    }
  }
  return s;
}

/// Against the pruning bound: long steps along x alternate with short steps along y (and the
/// same for rotation). The segment motion points along x, so c(a, b) ~ -(b - a) / 2 per term,
/// while the best direction (the bound's) is the diagonal, -(b - a) / sqrt(2): the bound stays
/// loose by ~0.2 per step, far starts are not pruned and the DP evaluates nearly every candidate.
inline std::vector<Step7> zigzag_steps(std::mt19937& rng, int n) {
  std::normal_distribution<double> g(0.0, 0.0005);
  std::vector<Step7> s(static_cast<size_t>(n));
  for (size_t i = 0; i < s.size(); ++i) {
    Step7 v = i % 2 == 0 ? Step7{0.02, 0, 0, 0.02, 0, 0, 0.01} : Step7{0, 0.004, 0, 0, 0.004, 0, 0.01};
    for (auto& c : v) c += g(rng);
    s[i] = v;
  }
  return s;
}

}  // namespace gap::trainer::testing
