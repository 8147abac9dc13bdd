// Ridge regression and R^2 for the linear probe (probe.hpp). Torch-free.
#include "gap/trainer_policy/probe.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include <cmath>
#include <limits>
#include <stdexcept>

namespace gap::trainer_policy {

RidgeModel fit_ridge(const std::vector<float>& x, const std::vector<double>& y, int64_t n, int d, int k, double alpha) {
  if (n < 1 || d < 1 || k < 1 || alpha < 0.0 || static_cast<int64_t>(x.size()) != n * d ||
      static_cast<int64_t>(y.size()) != n * k)
    throw std::invalid_argument("fit_ridge: sizes do not match (n " + std::to_string(n) + ", d " + std::to_string(d) +
                                ", k " + std::to_string(k) + ") or alpha < 0");
  using Mat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const Mat X = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(x.data(), n, d)
                    .cast<double>();
  const Mat Y = Eigen::Map<const Mat>(y.data(), n, k);
  RidgeModel m;
  m.dim = d;
  m.outputs = k;
  const Eigen::RowVectorXd mu = X.colwise().mean();
  Mat Z = X.rowwise() - mu;
  Eigen::RowVectorXd sd = (Z.array().square().colwise().sum() / static_cast<double>(n)).sqrt();
  for (int j = 0; j < d; ++j)
    if (!(sd[j] > 1e-12)) sd[j] = 1.0;  // a constant feature: centred to 0, no scaling
  Z = Z.array().rowwise() / sd.array();
  const Eigen::RowVectorXd ymu = Y.colwise().mean();
  const Mat Yc = Y.rowwise() - ymu;
  Mat A = Z.transpose() * Z / static_cast<double>(n);
  A.diagonal().array() += alpha;
  const Mat B = Z.transpose() * Yc / static_cast<double>(n);
  // LDLT: semi-definite A (alpha 0 with collinear features) still factorises.
  const Mat W = A.ldlt().solve(B);
  m.mean.assign(mu.data(), mu.data() + d);
  m.scale.assign(sd.data(), sd.data() + d);
  m.weights.assign(static_cast<size_t>((d + 1) * k), 0.0);
  for (int j = 0; j < d; ++j)
    for (int o = 0; o < k; ++o) m.weights[static_cast<size_t>(j * k + o)] = W(j, o);
  for (int o = 0; o < k; ++o) m.weights[static_cast<size_t>(d * k + o)] = ymu[o];
  return m;
}

std::vector<double> ridge_predict(const RidgeModel& m, const std::vector<float>& x, int64_t n) {
  if (static_cast<int64_t>(x.size()) != n * m.dim) throw std::invalid_argument("ridge_predict: size does not match");
  const int d = m.dim, k = m.outputs;
  std::vector<double> out(static_cast<size_t>(n * k));
  for (int64_t i = 0; i < n; ++i)
    for (int o = 0; o < k; ++o) {
      double s = m.weights[static_cast<size_t>(d * k + o)];
      for (int j = 0; j < d; ++j)
        s += (static_cast<double>(x[static_cast<size_t>(i * d + j)]) - m.mean[static_cast<size_t>(j)]) /
             m.scale[static_cast<size_t>(j)] * m.weights[static_cast<size_t>(j * k + o)];
      out[static_cast<size_t>(i * k + o)] = s;
    }
  return out;
}

std::vector<double> r_squared(const std::vector<double>& y, const std::vector<double>& pred, int64_t n, int k) {
  if (static_cast<int64_t>(y.size()) != n * k || pred.size() != y.size())
    throw std::invalid_argument("r_squared: sizes do not match");
  std::vector<double> r(static_cast<size_t>(k), std::numeric_limits<double>::quiet_NaN());
  for (int o = 0; o < k; ++o) {
    double mean = 0;
    for (int64_t i = 0; i < n; ++i) mean += y[static_cast<size_t>(i * k + o)];
    mean /= static_cast<double>(std::max<int64_t>(n, 1));
    double tot = 0, res = 0;
    for (int64_t i = 0; i < n; ++i) {
      const double v = y[static_cast<size_t>(i * k + o)];
      tot += (v - mean) * (v - mean);
      res += (v - pred[static_cast<size_t>(i * k + o)]) * (v - pred[static_cast<size_t>(i * k + o)]);
    }
    if (tot > 1e-12 * std::max(1.0, static_cast<double>(n))) r[static_cast<size_t>(o)] = 1.0 - res / tot;
  }
  return r;
}

}  // namespace gap::trainer_policy
