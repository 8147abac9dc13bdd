// Statistics of a study (stats.hpp).
#include "gap/study/stats.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <stdexcept>
#include <utility>

namespace gap::study {

double normal_quantile(double p) {
  if (!(p > 0.0 && p < 1.0)) throw std::invalid_argument("normal_quantile: p must be in (0, 1)");
  // Acklam's rational approximation (|rel. error| < 1.2e-9), then one Halley step on erfc.
  static const double a[] = {-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02,
                             1.383577518672690e+02,  -3.066479806614716e+01, 2.506628277459239e+00};
  static const double b[] = {-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02,
                             6.680131188771972e+01,  -1.328068155288572e+01};
  static const double c[] = {-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00,
                             -2.549732539343734e+00, 4.374664141464968e+00,  2.938163982698783e+00};
  static const double d[] = {7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00,
                             3.754408661907416e+00};
  const double lo = 0.02425;
  double x;
  if (p < lo) {
    const double q = std::sqrt(-2 * std::log(p));
    x = (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
        ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1);
  } else if (p <= 1 - lo) {
    const double q = p - 0.5, r = q * q;
    x = (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q /
        (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1);
  } else {
    const double q = std::sqrt(-2 * std::log(1 - p));
    x = -(((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
        ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1);
  }
  const double e = 0.5 * std::erfc(-x / std::sqrt(2.0)) - p;
  const double u = e * 2.5066282746310002 /* sqrt(2 pi) */ * std::exp(x * x / 2);
  return x - u / (1 + x * u / 2);
}

Interval wilson_interval(int64_t successes, int64_t n, double confidence) {
  if (n <= 0) return {0.0, 1.0};
  if (successes < 0 || successes > n) throw std::invalid_argument("wilson_interval: successes not in [0, n]");
  const double z = normal_quantile(0.5 + confidence / 2);
  const double nn = static_cast<double>(n), p = static_cast<double>(successes) / nn, z2 = z * z;
  const double denom = 1 + z2 / nn;
  const double center = (p + z2 / (2 * nn)) / denom;
  const double half = z / denom * std::sqrt(p * (1 - p) / nn + z2 / (4 * nn * nn));
  // Exact ends at 0 and n (the formula gives them up to rounding).
  return {successes == 0 ? 0.0 : std::max(0.0, center - half), successes == n ? 1.0 : std::min(1.0, center + half)};
}

double mean(const std::vector<double>& v) {
  if (v.empty()) return 0.0;
  double s = 0;
  for (double x : v) s += x;
  return s / static_cast<double>(v.size());
}

double sample_std(const std::vector<double>& v) {
  if (v.size() < 2) return 0.0;
  const double m = mean(v);
  double s = 0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / static_cast<double>(v.size() - 1));
}

namespace {
/// The value at quantile q of sorted `v` (linear interpolation between order statistics).
double quantile_sorted(const std::vector<double>& v, double q) {
  const double pos = q * static_cast<double>(v.size() - 1);
  const size_t i = static_cast<size_t>(std::floor(pos));
  const size_t j = std::min(i + 1, v.size() - 1);
  return v[i] + (pos - static_cast<double>(i)) * (v[j] - v[i]);
}
}  // namespace

PairedDifference paired_bootstrap(const std::vector<PairedOutcome>& pairs, int64_t samples, uint64_t seed,
                                  double confidence) {
  PairedDifference out;
  out.pairs = static_cast<int64_t>(pairs.size());
  if (pairs.empty()) return out;
  // Per (stratum, group), the differences d = a - b in {-1, 0, 1}; strata and their groups in
  // first-appearance order.
  std::vector<std::vector<std::vector<double>>> strata;
  std::map<int64_t, size_t> stratum_at;
  std::map<std::pair<int64_t, int64_t>, std::pair<size_t, size_t>> where;
  double total = 0;
  for (const auto& p : pairs) {
    auto st = stratum_at.find(p.stratum);
    if (st == stratum_at.end()) {
      st = stratum_at.emplace(p.stratum, strata.size()).first;
      strata.emplace_back();
    }
    auto it = where.find({p.stratum, p.group});
    if (it == where.end()) {
      auto& groups = strata[st->second];
      it = where.emplace(std::make_pair(p.stratum, p.group), std::make_pair(st->second, groups.size())).first;
      groups.emplace_back();
      ++out.groups;
    }
    const double d = (p.a ? 1.0 : 0.0) - (p.b ? 1.0 : 0.0);
    strata[it->second.first][it->second.second].push_back(d);
    total += d;
  }
  out.strata = static_cast<int64_t>(strata.size());
  out.difference = total / static_cast<double>(pairs.size());
  std::mt19937_64 rng(seed);  // its output sequence is fixed by the standard: the same everywhere
  auto draw = [&rng](size_t n) { return static_cast<size_t>(rng() % n); };
  std::vector<double> stats(static_cast<size_t>(std::max<int64_t>(1, samples)));
  for (double& s : stats) {
    double sum = 0;
    size_t count = 0;
    for (const auto& groups : strata)
      for (size_t g = 0; g < groups.size(); ++g) {
        const auto& grp = groups[draw(groups.size())];
        for (size_t k = 0; k < grp.size(); ++k) sum += grp[draw(grp.size())];
        count += grp.size();
      }
    s = sum / static_cast<double>(count);
  }
  std::sort(stats.begin(), stats.end());
  const double tail = (1 - confidence) / 2;
  out.ci = {quantile_sorted(stats, tail), quantile_sorted(stats, 1 - tail)};
  return out;
}

int64_t rollouts_to_detect(double p_a, double p_b, double alpha, double power) {
  if (!(p_a >= 0 && p_a <= 1 && p_b >= 0 && p_b <= 1)) throw std::invalid_argument("rollouts_to_detect: p not in [0, 1]");
  if (p_a == p_b) return -1;
  const double za = normal_quantile(1 - alpha / 2), zb = normal_quantile(power);
  const double pbar = (p_a + p_b) / 2;
  const double root = za * std::sqrt(2 * pbar * (1 - pbar)) + zb * std::sqrt(p_a * (1 - p_a) + p_b * (1 - p_b));
  const double n = root * root / ((p_a - p_b) * (p_a - p_b));
  return static_cast<int64_t>(std::ceil(n - 1e-9));
}

}  // namespace gap::study
