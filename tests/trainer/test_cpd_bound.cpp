// The float32 filter's bound, checked tile by tile: this test links its own copy of cpd.cpp
// built with GAP_CPD_VERIFY_FLOAT_BOUND, which evaluates every float-bounded tile in double
// too and aborts if the bound exceeds any candidate's double value (not only the chosen ones).
#include <catch2/catch.hpp>

#include <cmath>
#include <random>

#include "gap/trainer/cpd.hpp"

using gap::trainer::CpdParams;
using gap::trainer::Step7;

TEST_CASE("the float filter's bound holds for every tile and end (regimes near its limits)") {
  std::mt19937 rng(11);
  std::normal_distribution<double> g(0, 1);
  std::uniform_int_distribution<int> len(300, 1200), seglen(2, 80);
  std::uniform_real_distribution<double> u(0, 1);
  for (int t = 0; t < 120; ++t) {
    const int n = len(rng), kind = t % 5;
    const double scale = std::pow(10.0, t % 5 - 2);  // 0.01 .. 100 x
    const double noise = 0.0005 * (t % 7);
    std::vector<Step7> s;
    while (static_cast<int>(s.size()) < n) {
      Step7 d;
      for (auto& v : d) v = 0.01 * g(rng);
      const int l = seglen(rng);
      for (int i = 0; i < l && static_cast<int>(s.size()) < n; ++i) {
        Step7 v = d;
        if (kind == 1)  // zigzag: the lower bound cannot prune, the float filter carries it
          v = s.size() % 2 == 0 ? Step7{0.02, 0, 0, 0.02, 0, 0, 0.01} : Step7{0, 0.004, 0, 0, 0.004, 0, 0.01};
        for (auto& c : v) c += noise * g(rng);
        if (kind == 2 && i % 3 == 0) v = Step7{};
        if (kind == 3) {  // segment motions near the dead bands
          for (size_t k = 0; k < 6; ++k) v[k] = 2.1e-4 * ((i + static_cast<int>(k)) % 2 ? 1 : -1) * (k < 3 ? 1 : 10);
          v[6] = ((i % 3) - 1) * 1.0001e-3;
        }
        for (auto& c : v) c *= scale;
        s.push_back(v);
      }
    }
    CpdParams p;
    p.min_segment = 1 + t % 8;
    p.penalty = t % 9 == 0 ? 0.0 : 3 * u(rng);
    p.alpha = 2.5 * u(rng) - 0.5;
    p.beta = t % 4 == 0 ? 2 * u(rng) - 1 : 2e-3;
    p.prune = t % 2 == 0;  // without the lower bound, every tile goes through the float filter
    CpdParams ref = p;
    ref.prune = false;
    ref.float_filter = false;
    INFO("trial " << t << " kind " << kind);
    const auto a = gap::trainer::cpd_exact(s, p);  // aborts on a violated bound
    const auto b = gap::trainer::cpd_exact(s, ref);
    REQUIRE(a.change_points == b.change_points);
    REQUIRE(a.cost == b.cost);
  }
}
