// The float32 filter's bound, checked tile by tile: cpd_exact_checked (the CPD's internal
// header) hands this test every tile that the filter bounds, evaluated in double too, and the
// bound must not exceed any candidate's double value (not only the chosen ones). Only where
// the CPU has AVX-512: elsewhere the filter is off and this checks the results alone.
#include <catch2/catch.hpp>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <random>

#include "cpd_kernels.hpp"
#include "gap/trainer/cpd.hpp"

namespace {

struct BoundCheck {
  std::atomic<int64_t> tiles{0}, violations{0};
};

// May run on two threads at once (CpdParams::threads): atomics only, and stderr.
void check_bound(void* ctx, double fb, const double* v, int t0, int t1, int b) {
  auto* c = static_cast<BoundCheck*>(ctx);
  c->tiles.fetch_add(1, std::memory_order_relaxed);
  for (int a = t0; a < t1; ++a)
    if (std::isfinite(v[a - t0]) && fb > v[a - t0]) {
      if (c->violations.fetch_add(1, std::memory_order_relaxed) == 0)
        std::fprintf(stderr, "float bound %.17g > %.17g (a %d b %d)\n", fb, v[a - t0], a, b);
    }
}

}  // namespace

using gap::trainer::CpdParams;
using gap::trainer::Step7;

TEST_CASE("the float filter's bound holds for every tile and end (regimes near its limits)") {
  std::mt19937 rng(11);
  std::normal_distribution<double> g(0, 1);
  std::uniform_int_distribution<int> len(300, 1200), seglen(2, 80);
  std::uniform_real_distribution<double> u(0, 1);
  int64_t float_tiles = 0;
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
    BoundCheck check;
    const auto a = gap::trainer::cpd_detail::cpd_exact_checked(s, p, &check_bound, &check);
    const auto b = gap::trainer::cpd_exact(s, ref);
    REQUIRE(check.violations.load() == 0);
    REQUIRE(check.tiles.load() == a.candidates_float / 128);  // every tile the filter bounded was checked
    REQUIRE(a.change_points == b.change_points);
    REQUIRE(a.cost == b.cost);
    float_tiles += check.tiles.load();
  }
  // Where the CPU has AVX-512 the filter ran, so the check above was not vacuous.
  if (gap::trainer::cpd_detail::avx512_kernels() != nullptr) CHECK(float_tiles > 0);
}
