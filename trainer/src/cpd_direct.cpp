// The CPD's definitions evaluated directly, step by step (cpd.hpp): the cost and lower bound of
// one segment and the cost of a segmentation, O(length) each. The references that the exact
// DP (cpd.cpp, from prefix sums) is tested against, and the step vectors of a state sequence.
#include <algorithm>
#include <cmath>

#include "cpd_kernels.hpp"

namespace gap::trainer {

using cpd_detail::sign_class;

std::vector<Step7> motion_steps(const std::vector<std::array<float, 7>>& states) {
  std::vector<Step7> steps;
  if (states.size() < 2) return steps;
  steps.resize(states.size() - 1);
  for (size_t i = 0; i + 1 < states.size(); ++i)
    for (size_t d = 0; d < 7; ++d)
      steps[i][d] = static_cast<double>(states[i + 1][d]) - static_cast<double>(states[i][d]);
  return steps;
}

double segment_cost_direct(const std::vector<Step7>& steps, int a, int b, const CpdParams& p) {
  double m[7] = {0, 0, 0, 0, 0, 0, 0};
  for (int i = a; i < b; ++i)
    for (int d = 0; d < 7; ++d) m[d] += steps[static_cast<size_t>(i)][static_cast<size_t>(d)];
  auto cosine = [](const double* x, const double* y, int dim, double eps) {
    double xx = 0, yy = 0, xy = 0;
    for (int d = 0; d < dim; ++d) {
      xx += x[d] * x[d];
      yy += y[d] * y[d];
      xy += x[d] * y[d];
    }
    const double nx = std::sqrt(xx), ny = std::sqrt(yy);
    return (nx > eps && ny > eps) ? xy / (nx * ny) : 0.0;
  };
  double c = 0.0;
  for (int i = a; i < b; ++i) {
    const double* v = steps[static_cast<size_t>(i)].data();
    if (p.cost == CpdCost::kGap) {
      c -= cosine(m, v, 3, p.eps_position);
      c -= p.alpha * cosine(m + 3, v + 3, 3, p.eps_rotation);
      if (sign_class(m[6], p.eps_gripper) == sign_class(v[6], p.eps_gripper)) c -= p.beta;
    } else {
      c -= cosine(m, v, 7, p.eps_position);
    }
  }
  return c;
}

double segment_lower_bound(const std::vector<Step7>& steps, int a, int b, const CpdParams& p) {
  double w[7] = {0, 0, 0, 0, 0, 0, 0}, cnt[3] = {0, 0, 0};
  for (int i = a; i < b; ++i) {
    const Step7& s = steps[static_cast<size_t>(i)];
    if (p.cost == CpdCost::kGap) {
      const double np = std::sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
      const double nr = std::sqrt(s[3] * s[3] + s[4] * s[4] + s[5] * s[5]);
      for (size_t d = 0; d < 3; ++d) {
        if (np > p.eps_position) w[d] += s[d] / np;
        if (nr > p.eps_rotation) w[d + 3] += s[d + 3] / nr;
      }
      cnt[sign_class(s[6], p.eps_gripper)] += 1.0;
    } else {
      double n2 = 0;
      for (double c : s) n2 += c * c;
      const double nn = std::sqrt(n2);
      if (nn > p.eps_position)
        for (size_t d = 0; d < 7; ++d) w[d] += s[d] / nn;
    }
  }
  if (p.cost == CpdCost::kCosine) {
    double w2 = 0;
    for (double c : w) w2 += c * c;
    return -std::sqrt(w2);
  }
  const double g = std::min(-p.beta * cnt[0], std::min(-p.beta * cnt[1], -p.beta * cnt[2]));
  return g - std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) -
         std::fabs(p.alpha) * std::sqrt(w[3] * w[3] + w[4] * w[4] + w[5] * w[5]);
}

double segmentation_cost(const std::vector<Step7>& steps, const std::vector<int>& cps,
                         const CpdParams& p) {
  const int n = static_cast<int>(steps.size());
  if (n == 0) return 0.0;
  double c = 0.0;
  int a = 0;
  for (size_t k = 0; k <= cps.size(); ++k) {
    const int b = k < cps.size() ? cps[k] : n;
    c += segment_cost_direct(steps, a, b, p) + p.penalty;
    a = b;
  }
  return c;
}

}  // namespace gap::trainer
