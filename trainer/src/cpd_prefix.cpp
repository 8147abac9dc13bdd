// The inputs of the CPD kernels: prefix sums of the step vectors, their unit vectors and the
// gripper sign counts (so that a segment's cost is O(1), cpd.cpp), and the float filter's
// tile-relative float copies of them.
#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "cpd_kernels.hpp"

namespace gap::trainer::cpd_detail {

Prefix build_prefix(const std::vector<Step7>& steps, const CpdParams& p) {
  Prefix x;
  x.n = static_cast<int>(steps.size());
  const size_t len = steps.size() + 1;
  for (auto& v : x.m) v.assign(len, 0.0);
  for (auto& v : x.u) v.assign(len, 0.0);
  for (auto& v : x.cnt) v.assign(len, 0.0);
  for (size_t i = 0; i < steps.size(); ++i) {
    const Step7& s = steps[i];
    for (int d = 0; d < 7; ++d) {
      if (!std::isfinite(s[static_cast<size_t>(d)])) throw std::invalid_argument("cpd: non-finite step vector");
      x.m[d][i + 1] = x.m[d][i] + s[static_cast<size_t>(d)];
    }
    double unit[7] = {0, 0, 0, 0, 0, 0, 0};
    if (p.cost == CpdCost::kGap) {
      const double np = std::sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
      const double nr = std::sqrt(s[3] * s[3] + s[4] * s[4] + s[5] * s[5]);
      for (int d = 0; d < 3; ++d) {
        unit[d] = np > p.eps_position ? s[static_cast<size_t>(d)] / np : 0.0;
        unit[d + 3] = nr > p.eps_rotation ? s[static_cast<size_t>(d + 3)] / nr : 0.0;
      }
    } else {
      double n2 = 0;
      for (double c : s) n2 += c * c;
      const double nn = std::sqrt(n2);
      for (int d = 0; d < 7; ++d) unit[d] = nn > p.eps_position ? s[static_cast<size_t>(d)] / nn : 0.0;
    }
    for (int d = 0; d < 7; ++d) x.u[d][i + 1] = x.u[d][i] + unit[d];
    const int c = sign_class(s[6], p.eps_gripper);
    for (int k = 0; k < 3; ++k) x.cnt[k][i + 1] = x.cnt[k][i] + (k == c ? 1.0 : 0.0);
  }
  return x;
}

void init_float_tiles(const Prefix& x, FloatTiles* ft, double* slack_m, double* slack_u) {
  const size_t len = static_cast<size_t>(x.n) + 1;
  for (auto& v : ft->m) v.resize(len);
  for (auto& v : ft->u) v.resize(len);
  for (auto& v : ft->c) v.resize(len);
  ft->f.resize(len);
  double mmax = 0;
  for (int d = 0; d < 7; ++d)
    for (double v : x.m[d]) mmax = std::max(mmax, std::fabs(v));
  *slack_m = 1e-7 * mmax;
  *slack_u = 1e-7 * x.n;
}

void add_float_tile(const Prefix& x, const double* f, int t0, int t1, double slack_m, double slack_u, FloatTiles* ft) {
  const int r = t0;
  double dm = 0, dr = 0, du = 0, dur = 0, dg = 0, df = 0;
  for (int a = t0; a < t1; ++a) {
    double q[4] = {0, 0, 0, 0};
    for (int d = 0; d < 7; ++d) {
      const double v = x.m[d][static_cast<size_t>(a)] - x.m[d][static_cast<size_t>(r)];
      ft->m[d][static_cast<size_t>(a)] = static_cast<float>(v);
      if (d < 6) q[d / 3] += v * v;
      else dg = std::max(dg, std::fabs(v));
    }
    for (int d = 0; d < 6; ++d) {
      const double v = x.u[d][static_cast<size_t>(a)] - x.u[d][static_cast<size_t>(r)];
      ft->u[d][static_cast<size_t>(a)] = static_cast<float>(v);
      q[2 + d / 3] += v * v;
    }
    for (int k = 0; k < 3; ++k)
      ft->c[k][static_cast<size_t>(a)] =
          static_cast<float>(x.cnt[k][static_cast<size_t>(a)] - x.cnt[k][static_cast<size_t>(r)]);
    const double fv = f[a] - f[r];
    ft->f[static_cast<size_t>(a)] = static_cast<float>(fv);
    dm = std::max(dm, std::sqrt(q[0]));
    dr = std::max(dr, std::sqrt(q[1]));
    du = std::max(du, std::sqrt(q[2]));
    dur = std::max(dur, std::sqrt(q[3]));
    df = std::max(df, std::fabs(fv));
  }
  // slack: the double path's own rounding of prefix differences, relative to the prefix sums.
  ft->dm.push_back(dm + slack_m);
  ft->dr.push_back(dr + slack_m);
  ft->du.push_back(du + slack_u);
  ft->dur.push_back(dur + slack_u);
  ft->dg.push_back(dg + slack_m);
  ft->df.push_back(df);
}

}  // namespace gap::trainer::cpd_detail
