#pragma once
// Internal to the CPD (trainer/src/cpd*.cpp and its tests): the prefix sums the exact DP reads
// and the kernels that evaluate candidates from them. docs/trainer.md, "CPD", says why each
// exists; cpd.cpp is the DP that calls them.
#include <cstddef>
#include <limits>
#include <vector>

#include "gap/trainer/cpd.hpp"

namespace gap::trainer::cpd_detail {

constexpr double kInf = std::numeric_limits<double>::infinity();

inline int sign_class(double g, double eps) noexcept {  // 0: +, 1: zero, 2: -
  return g > eps ? 0 : (g < -eps ? 2 : 1);
}

// Prefix sums in structure-of-arrays form so that the kernels' loops over a vectorize.
struct Prefix {
  int n = 0;
  std::vector<double> m[7];    // prefix of v_i, per dimension
  std::vector<double> u[7];    // prefix of unit vectors: kGap: [0..2] position, [3..5] rotation;
                               // kCosine: all 7 of the 7-d unit vector
  std::vector<double> cnt[3];  // kGap: prefix counts of sgn(v_g) in {+, 0, -}
};

// The float filter's inputs: per start a the prefix values minus those at its tile's first
// start (small magnitudes, so float keeps them accurate), per tile the largest of them.
struct FloatTiles {
  std::vector<float> m[7], u[6], c[3], f;
  std::vector<double> dm, dr, du, dur, dg, df;
};

// cpd_prefix.cpp: the inputs of the kernels. Throws on a non-finite step.
Prefix build_prefix(const std::vector<Step7>& steps, const CpdParams& p);
// Sizes ft for n starts; slack_m, slack_u: the double path's own rounding of prefix differences.
void init_float_tiles(const Prefix& x, FloatTiles* ft, double* slack_m, double* slack_u);
// Appends tile [t0, t1) (after every earlier tile) from F = f.
void add_float_tile(const Prefix& x, const double* f, int t0, int t1, double slack_m, double slack_u,
                    FloatTiles* ft);

// cpd_kernels.cpp, portable (cloned for x86-64-v4 / v3 / default), all for a in [a0, a1):
// out[a] = F[a] + c(a, b), kGap and kCosine.
using GapKernel = void (*)(const Prefix& x, const double* f, int a0, int a1, int b, double alpha,
                           double beta, double eps_p2, double eps_r2, double eps_g, double* out);
void eval_gap(const Prefix& x, const double* f, int a0, int a1, int b, double alpha, double beta,
              double eps_p2, double eps_r2, double eps_g, double* out);
void eval_cosine(const Prefix& x, const double* f, int a0, int a1, int b, double eps2, double* out);
// min of v[lo..hi) (hi > lo) and the first index attaining it.
double min_first(const double* v, int lo, int hi, int* arg);
// The pruning bound LB (cpd.hpp, segment_lower_bound) from the prefix sums:
// out[b - e0] = LB(t, b) for b in [e0, e1), and min over a in [t0, t1) of F[a] + LB(a, t1).
void end_bounds(const Prefix& x, const CpdParams& p, int t, int e0, int e1, double abs_alpha, double* out);
double tile_bound(const Prefix& x, const CpdParams& p, const double* f, int t0, int t1, double abs_alpha);

// cpd_avx512.cpp (GCC on x86-64; cpd_no_avx512.cpp elsewhere): null where the CPU (or the
// build) has no AVX-512, else the AVX-512 double kernel and the float filter: a lower bound
// of min over a in [t0, t1) of F[a] - F[t0] + c(a, b) (t1 - t0 a multiple of 16), tile k of ft.
struct Avx512Kernels {
  GapKernel eval_gap;
  float (*float_tile_bound)(const Prefix& x, const FloatTiles& ft, size_t k, int t0, int t1, int b,
                            const CpdParams& p);
};
const Avx512Kernels* avx512_kernels();

// cpd.cpp: cpd_exact with a check on the float filter for tests (test_cpd_bound.cpp): called
// for every tile the filter bounds, with the bound fb and the tile's double values v[a - t0] =
// F[a] + c(a, b) for a in [t0, t1). May be called from two threads at once.
using FloatBoundCheck = void (*)(void* ctx, double fb, const double* v, int t0, int t1, int b);
CpdResult cpd_exact_checked(const std::vector<Step7>& steps, const CpdParams& p, FloatBoundCheck check,
                            void* ctx);

}  // namespace gap::trainer::cpd_detail
