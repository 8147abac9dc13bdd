// Change point detection: exact O(n^2) DP with O(1) segment costs, and the O(n^3) reference.
//
// Why the O(1) cost holds: the segment motion M = sum of step vectors telescopes into a
// prefix-sum difference, and sum_i cos(M, v_i) = M . (U_b - U_a) / |M| where U is the prefix
// sum of the unit step vectors (0 for steps without direction). The gripper term counts the
// steps whose sign equals sgn(M_g): prefix counts per sign class.
#include "gap/trainer/cpd.hpp"

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#include <immintrin.h>
#define GAP_CPD_AVX512 1
#endif

#include <algorithm>
#include <cmath>
#ifdef GAP_CPD_VERIFY_FLOAT_BOUND
#include <cstdio>
#include <cstdlib>
#endif
#include <limits>
#include <stdexcept>
#include <thread>

namespace gap::trainer {
namespace {

#ifndef GAP_CPD_FINE_TILE
#define GAP_CPD_FINE_TILE 128
#endif
constexpr int kFineTile = GAP_CPD_FINE_TILE;  // a multiple of 16 (the float filter's width)

constexpr double kInf = std::numeric_limits<double>::infinity();

int sign_class(double g, double eps) noexcept {  // 0: +, 1: zero, 2: -
  return g > eps ? 0 : (g < -eps ? 2 : 1);
}

// Prefix sums in structure-of-arrays form so that the inner loop over a vectorizes.
struct Prefix {
  int n = 0;
  std::vector<double> m[7];   // prefix of v_i, per dimension
  std::vector<double> u[7];   // prefix of unit vectors: kGap: [0..2] position, [3..5] rotation;
                              // kCosine: all 7 of the 7-d unit vector
  std::vector<double> cnt[3]; // kGap: prefix counts of sgn(v_g) in {+, 0, -}
};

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

// The hot loop: out[a] = F[a] + c(a, b) for a in [a0, a1). Cloned for x86-64-v3 (AVX2+FMA)
// with a portable default; -fno-math-errno (set on this file) lets sqrt vectorize.
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define GAP_CPD_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define GAP_CPD_CLONES
#endif

GAP_CPD_CLONES
void eval_gap(const Prefix& x, const double* __restrict f, int a0, int a1, int b, double alpha,
              double beta, double eps_p2, double eps_r2, double eps_g, double* __restrict out) {
  const double* __restrict m0 = x.m[0].data();
  const double* __restrict m1 = x.m[1].data();
  const double* __restrict m2 = x.m[2].data();
  const double* __restrict m3 = x.m[3].data();
  const double* __restrict m4 = x.m[4].data();
  const double* __restrict m5 = x.m[5].data();
  const double* __restrict m6 = x.m[6].data();
  const double* __restrict u0 = x.u[0].data();
  const double* __restrict u1 = x.u[1].data();
  const double* __restrict u2 = x.u[2].data();
  const double* __restrict u3 = x.u[3].data();
  const double* __restrict u4 = x.u[4].data();
  const double* __restrict u5 = x.u[5].data();
  const double* __restrict cp = x.cnt[0].data();
  const double* __restrict cz = x.cnt[1].data();
  const double* __restrict cm = x.cnt[2].data();
  const double bm0 = m0[b], bm1 = m1[b], bm2 = m2[b], bm3 = m3[b], bm4 = m4[b], bm5 = m5[b],
               bm6 = m6[b];
  const double bu0 = u0[b], bu1 = u1[b], bu2 = u2[b], bu3 = u3[b], bu4 = u4[b], bu5 = u5[b];
  const double bcp = cp[b], bcz = cz[b], bcm = cm[b];
  for (int a = a0; a < a1; ++a) {
    const double px = bm0 - m0[a], py = bm1 - m1[a], pz = bm2 - m2[a];
    const double rx = bm3 - m3[a], ry = bm4 - m4[a], rz = bm5 - m5[a];
    const double np2 = px * px + py * py + pz * pz;
    const double nr2 = rx * rx + ry * ry + rz * rz;
    const double dp = px * (bu0 - u0[a]) + py * (bu1 - u1[a]) + pz * (bu2 - u2[a]);
    const double dr = rx * (bu3 - u3[a]) + ry * (bu4 - u4[a]) + rz * (bu5 - u5[a]);
    // Branch-free so that the loop vectorizes: every operand is computed, then selected.
    const double tp = np2 > eps_p2 ? dp / std::sqrt(np2 > eps_p2 ? np2 : 1.0) : 0.0;
    const double tr = nr2 > eps_r2 ? dr / std::sqrt(nr2 > eps_r2 ? nr2 : 1.0) : 0.0;
    const double g = bm6 - m6[a];
    const double sp = bcp - cp[a], sm = bcm - cm[a], sz = bcz - cz[a];
    const double same = g > eps_g ? sp : (g < -eps_g ? sm : sz);
    out[a] = f[a] - tp - alpha * tr - beta * same;
  }
}

#ifdef GAP_CPD_AVX512
// The same loop with AVX-512 intrinsics: sqrt and division are what limit the portable
// loop (about 7 cycles per candidate), so 1/sqrt comes from vrsqrt14pd refined by two
// Newton steps (relative error ~1e-16, like sqrt + div), 8 candidates per instruction.
__attribute__((target("avx512f"))) void eval_gap_avx512(const Prefix& x, const double* __restrict f, int a0,
                                                        int a1, int b, double alpha, double beta, double eps_p2,
                                                        double eps_r2, double eps_g, double* __restrict out) {
  const double* m[7];
  const double* u[6];
  for (int d = 0; d < 7; ++d) m[d] = x.m[d].data();
  for (int d = 0; d < 6; ++d) u[d] = x.u[d].data();
  const double* cp = x.cnt[0].data();
  const double* cz = x.cnt[1].data();
  const double* cm = x.cnt[2].data();
  __m512d bm[7], bu[6];
  for (int d = 0; d < 7; ++d) bm[d] = _mm512_set1_pd(m[d][b]);
  for (int d = 0; d < 6; ++d) bu[d] = _mm512_set1_pd(u[d][b]);
  const __m512d bcp = _mm512_set1_pd(cp[b]), bcz = _mm512_set1_pd(cz[b]), bcm = _mm512_set1_pd(cm[b]);
  const __m512d ep2 = _mm512_set1_pd(eps_p2), er2 = _mm512_set1_pd(eps_r2);
  const __m512d egp = _mm512_set1_pd(eps_g), egm = _mm512_set1_pd(-eps_g);
  const __m512d va = _mm512_set1_pd(alpha), vb = _mm512_set1_pd(beta);
  const __m512d half = _mm512_set1_pd(0.5), three_half = _mm512_set1_pd(1.5);
// Macros, not lambdas: a lambda does not inherit the function's target("avx512f").
#define GAP_INV_SQRT(out, v)                                                       \
  do {                                                                             \
    __m512d y_ = _mm512_maskz_rsqrt14_pd(0xFF, v); /* maskz: GCC 12 warns on the plain form */ \
    const __m512d hv_ = _mm512_mul_pd(half, v);                                    \
    y_ = _mm512_mul_pd(y_, _mm512_fnmadd_pd(_mm512_mul_pd(hv_, y_), y_, three_half)); \
    out = _mm512_mul_pd(y_, _mm512_fnmadd_pd(_mm512_mul_pd(hv_, y_), y_, three_half)); \
  } while (0)
#define GAP_LD(p) _mm512_maskz_loadu_pd(k, (p) + a)
  for (int a = a0; a < a1; a += 8) {
    const int n = a1 - a;
    const __mmask8 k = n >= 8 ? static_cast<__mmask8>(0xFF) : static_cast<__mmask8>((1u << n) - 1u);
    const __m512d px = _mm512_sub_pd(bm[0], GAP_LD(m[0])), py = _mm512_sub_pd(bm[1], GAP_LD(m[1])),
                  pz = _mm512_sub_pd(bm[2], GAP_LD(m[2]));
    const __m512d rx = _mm512_sub_pd(bm[3], GAP_LD(m[3])), ry = _mm512_sub_pd(bm[4], GAP_LD(m[4])),
                  rz = _mm512_sub_pd(bm[5], GAP_LD(m[5]));
    const __m512d np2 = _mm512_fmadd_pd(px, px, _mm512_fmadd_pd(py, py, _mm512_mul_pd(pz, pz)));
    const __m512d nr2 = _mm512_fmadd_pd(rx, rx, _mm512_fmadd_pd(ry, ry, _mm512_mul_pd(rz, rz)));
    const __m512d dp = _mm512_fmadd_pd(px, _mm512_sub_pd(bu[0], GAP_LD(u[0])),
                                       _mm512_fmadd_pd(py, _mm512_sub_pd(bu[1], GAP_LD(u[1])),
                                                       _mm512_mul_pd(pz, _mm512_sub_pd(bu[2], GAP_LD(u[2])))));
    const __m512d dr = _mm512_fmadd_pd(rx, _mm512_sub_pd(bu[3], GAP_LD(u[3])),
                                       _mm512_fmadd_pd(ry, _mm512_sub_pd(bu[4], GAP_LD(u[4])),
                                                       _mm512_mul_pd(rz, _mm512_sub_pd(bu[5], GAP_LD(u[5])))));
    const __mmask8 okp = _mm512_cmp_pd_mask(np2, ep2, _CMP_GT_OQ);
    const __mmask8 okr = _mm512_cmp_pd_mask(nr2, er2, _CMP_GT_OQ);
    __m512d ip, ir;
    GAP_INV_SQRT(ip, np2);
    GAP_INV_SQRT(ir, nr2);
    const __m512d tp = _mm512_maskz_mul_pd(okp, dp, ip);
    const __m512d tr = _mm512_maskz_mul_pd(okr, dr, ir);
    const __m512d g = _mm512_sub_pd(bm[6], GAP_LD(m[6]));
    const __mmask8 gp = _mm512_cmp_pd_mask(g, egp, _CMP_GT_OQ);
    const __mmask8 gm = _mm512_cmp_pd_mask(g, egm, _CMP_LT_OQ);
    __m512d same = _mm512_sub_pd(bcz, GAP_LD(cz));
    same = _mm512_mask_blend_pd(gp, same, _mm512_sub_pd(bcp, GAP_LD(cp)));
    same = _mm512_mask_blend_pd(gm, same, _mm512_sub_pd(bcm, GAP_LD(cm)));
    __m512d v = _mm512_sub_pd(GAP_LD(f), tp);
    v = _mm512_fnmadd_pd(va, tr, v);
    v = _mm512_fnmadd_pd(vb, same, v);
    _mm512_mask_storeu_pd(out + a, k, v);
  }
}
#undef GAP_INV_SQRT
#undef GAP_LD

bool have_avx512() {
  static const bool yes = __builtin_cpu_supports("avx512f") != 0;
  return yes;
}

// The float32 filter (kGap, AVX-512): for a tile of starts and one end b, a lower bound of
// min_a (F[a] + c(a, b)) computed in float, 16 candidates per instruction, from values stored
// relative to the tile's first start r (so that their magnitudes stay small). The tile is
// evaluated in double only when this bound does not exceed the best candidate so far, so the
// result is the double path's, to the bit. The bound is v_float - tol with tol a worst-case
// bound of |v_float - v_double| (first-order rounding analysis, times 2-4 for safety):
//   cos terms: |tp_f - tp| <= 2 eps (Du + |W|) + 4 eps (Dm + |P|) |W| / |P| + 12 eps |W|
//   (P, W: segment motion and unit-vector sum, |W| <= L = b - a; Dm, Du: the largest |value -
//   value at r| in the tile, from the float rounding of tile-relative inputs), likewise alpha tr;
//   exact counts for beta; eps |F[a] - F[r]| and eps per addition for the rest.
// Lanes where float cannot decide a dead band (|P|^2 near eps_p^2, |R|^2 near eps_r^2, |g| near
// eps_g, within the same error bound) and non-finite lanes get -inf: the tile is re-evaluated.
struct FloatTiles {
  std::vector<float> m[7], u[6], c[3], f;  // per start a: value at a minus value at its tile's r
  std::vector<double> dm, dr, du, dur, dg, df;  // per tile: largest relative magnitudes
};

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

// min over a in [t0, t1) (t1 - t0 a multiple of 16) of a lower bound of F[a] - F[t0] + c(a, b).
__attribute__((target("avx512f"))) float float_tile_bound(const Prefix& x, const FloatTiles& ft, size_t k, int t0,
                                                         int t1, int b, const CpdParams& p) {
  constexpr double kEps = 1.0 / 16777216.0;  // float unit roundoff 2^-24
  const int r = t0;
  const size_t sb = static_cast<size_t>(b), sr = static_cast<size_t>(r);
  __m512 bm[7], bu[6], bc[3];
  for (int d = 0; d < 7; ++d) bm[d] = _mm512_set1_ps(static_cast<float>(x.m[d][sb] - x.m[d][sr]));
  for (int d = 0; d < 6; ++d) bu[d] = _mm512_set1_ps(static_cast<float>(x.u[d][sb] - x.u[d][sr]));
  for (int c = 0; c < 3; ++c) bc[c] = _mm512_set1_ps(static_cast<float>(x.cnt[c][sb] - x.cnt[c][sr]));
  const double aa = std::fabs(p.alpha), ab = std::fabs(p.beta);
  const double dm = ft.dm[k], dr = ft.dr[k], du = ft.du[k], dur = ft.dur[k], dg = ft.dg[k], df = ft.df[k];
  // tol = eps (A0 + L (A1 + Cp / |P| + Cr / |R|)), each term 2-4x its first-order bound.
  const __m512 a0 = _mm512_set1_ps(static_cast<float>(kEps * (8 * du + 8 * aa * dur + 8 * df)));
  const __m512 a1 = _mm512_set1_ps(static_cast<float>(kEps * (72 + 72 * aa + 2 * ab + 6 * (1 + aa + ab))));
  const __m512 cp16 = _mm512_set1_ps(static_cast<float>(kEps * 16 * dm));
  const __m512 cr16 = _mm512_set1_ps(static_cast<float>(kEps * 16 * aa * dr));
  const double ep2 = p.eps_position * p.eps_position, er2 = p.eps_rotation * p.eps_rotation;
  const __m512 vep2 = _mm512_set1_ps(static_cast<float>(ep2)), ver2 = _mm512_set1_ps(static_cast<float>(er2));
  const __m512 bandp = _mm512_set1_ps(static_cast<float>(ep2 * 16 * kEps * (1 + dm / p.eps_position) + 1e-30));
  const __m512 bandr = _mm512_set1_ps(static_cast<float>(er2 * 16 * kEps * (1 + dr / p.eps_rotation) + 1e-30));
  const __m512 veg = _mm512_set1_ps(static_cast<float>(p.eps_gripper));
  const __m512 bandg0 = _mm512_set1_ps(static_cast<float>(8 * kEps * dg + 1e-30)), bandg1 = _mm512_set1_ps(static_cast<float>(8 * kEps));
  const __m512 va = _mm512_set1_ps(static_cast<float>(p.alpha)), vb = _mm512_set1_ps(static_cast<float>(p.beta));
  const __m512 half = _mm512_set1_ps(0.5f), three_half = _mm512_set1_ps(1.5f);
  const __m512 ninf = _mm512_set1_ps(-std::numeric_limits<float>::infinity());
  const __m512 lane = _mm512_set_ps(15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0);
  __m512 acc = _mm512_set1_ps(std::numeric_limits<float>::infinity());
  for (int a = t0; a < t1; a += 16) {
    const size_t sa = static_cast<size_t>(a);
#define GAP_LDF(arr) _mm512_loadu_ps(ft.arr.data() + sa)
    const __m512 px = _mm512_sub_ps(bm[0], GAP_LDF(m[0])), py = _mm512_sub_ps(bm[1], GAP_LDF(m[1])),
                 pz = _mm512_sub_ps(bm[2], GAP_LDF(m[2]));
    const __m512 rx = _mm512_sub_ps(bm[3], GAP_LDF(m[3])), ry = _mm512_sub_ps(bm[4], GAP_LDF(m[4])),
                 rz = _mm512_sub_ps(bm[5], GAP_LDF(m[5]));
    const __m512 np2 = _mm512_fmadd_ps(px, px, _mm512_fmadd_ps(py, py, _mm512_mul_ps(pz, pz)));
    const __m512 nr2 = _mm512_fmadd_ps(rx, rx, _mm512_fmadd_ps(ry, ry, _mm512_mul_ps(rz, rz)));
    const __m512 dp = _mm512_fmadd_ps(px, _mm512_sub_ps(bu[0], GAP_LDF(u[0])),
                                      _mm512_fmadd_ps(py, _mm512_sub_ps(bu[1], GAP_LDF(u[1])),
                                                      _mm512_mul_ps(pz, _mm512_sub_ps(bu[2], GAP_LDF(u[2])))));
    const __m512 dq = _mm512_fmadd_ps(rx, _mm512_sub_ps(bu[3], GAP_LDF(u[3])),
                                      _mm512_fmadd_ps(ry, _mm512_sub_ps(bu[4], GAP_LDF(u[4])),
                                                      _mm512_mul_ps(rz, _mm512_sub_ps(bu[5], GAP_LDF(u[5])))));
    const __mmask16 okp = _mm512_cmp_ps_mask(np2, vep2, _CMP_GT_OQ);
    const __mmask16 okr = _mm512_cmp_ps_mask(nr2, ver2, _CMP_GT_OQ);
    __m512 ip = _mm512_maskz_rsqrt14_ps(okp, np2);
    ip = _mm512_mul_ps(ip, _mm512_fnmadd_ps(_mm512_mul_ps(_mm512_mul_ps(half, np2), ip), ip, three_half));
    __m512 ir = _mm512_maskz_rsqrt14_ps(okr, nr2);
    ir = _mm512_mul_ps(ir, _mm512_fnmadd_ps(_mm512_mul_ps(_mm512_mul_ps(half, nr2), ir), ir, three_half));
    ip = _mm512_maskz_mov_ps(okp, ip);
    ir = _mm512_maskz_mov_ps(okr, ir);
    const __m512 tp = _mm512_mul_ps(dp, ip), tr = _mm512_mul_ps(dq, ir);
    const __m512 g = _mm512_sub_ps(bm[6], GAP_LDF(m[6]));
    const __mmask16 gp = _mm512_cmp_ps_mask(g, veg, _CMP_GT_OQ);
    const __mmask16 gm = _mm512_cmp_ps_mask(g, _mm512_sub_ps(_mm512_setzero_ps(), veg), _CMP_LT_OQ);
    __m512 same = _mm512_sub_ps(bc[1], GAP_LDF(c[1]));
    same = _mm512_mask_blend_ps(gp, same, _mm512_sub_ps(bc[0], GAP_LDF(c[0])));
    same = _mm512_mask_blend_ps(gm, same, _mm512_sub_ps(bc[2], GAP_LDF(c[2])));
    __m512 v = _mm512_sub_ps(GAP_LDF(f), tp);
    v = _mm512_fnmadd_ps(va, tr, v);
    v = _mm512_fnmadd_ps(vb, same, v);
#undef GAP_LDF
    const __m512 len = _mm512_sub_ps(_mm512_set1_ps(static_cast<float>(b - a)), lane);  // exact below 2^24
    const __m512 tol =
        _mm512_fmadd_ps(len, _mm512_fmadd_ps(cp16, ip, _mm512_fmadd_ps(cr16, ir, a1)), a0);
    __m512 lb = _mm512_sub_ps(v, tol);
    // Undecidable dead bands and non-finite lanes: -inf (the tile goes to the double kernel).
    const __m512 absg = _mm512_abs_ps(g);
    __mmask16 amb = _mm512_cmp_ps_mask(_mm512_abs_ps(_mm512_sub_ps(np2, vep2)), bandp, _CMP_LE_OQ);
    amb |= _mm512_cmp_ps_mask(_mm512_abs_ps(_mm512_sub_ps(nr2, ver2)), bandr, _CMP_LE_OQ);
    amb |= _mm512_cmp_ps_mask(_mm512_abs_ps(_mm512_sub_ps(absg, veg)), _mm512_fmadd_ps(bandg1, absg, bandg0),
                              _CMP_LE_OQ);
    amb |= _mm512_cmp_ps_mask(lb, lb, _CMP_UNORD_Q);
    amb |= _mm512_cmp_ps_mask(_mm512_abs_ps(lb), _mm512_set1_ps(std::numeric_limits<float>::max()), _CMP_GT_OQ);
    lb = _mm512_mask_mov_ps(lb, amb, ninf);
    acc = _mm512_maskz_min_ps(0xFFFF, acc, lb);  // maskz: GCC 12 warns on the plain form
  }
  alignas(64) float lanes[16];  // (_mm512_reduce_min_ps trips GCC 12's uninitialized warning)
  _mm512_store_ps(lanes, acc);
  float m = lanes[0];
  for (int i = 1; i < 16; ++i) m = lanes[i] < m ? lanes[i] : m;
  return m;
}
#endif

GAP_CPD_CLONES
void eval_cosine(const Prefix& x, const double* __restrict f, int a0, int a1, int b, double eps2,
                 double* __restrict out) {
  const double* __restrict m[7];
  const double* __restrict u[7];
  double bm[7], bu[7];
  for (int d = 0; d < 7; ++d) {
    m[d] = x.m[d].data();
    u[d] = x.u[d].data();
    bm[d] = m[d][b];
    bu[d] = u[d][b];
  }
  for (int a = a0; a < a1; ++a) {
    double n2 = 0, dot = 0;
    for (int d = 0; d < 7; ++d) {
      const double p = bm[d] - m[d][a];
      n2 += p * p;
      dot += p * (bu[d] - u[d][a]);
    }
    out[a] = f[a] - (n2 > eps2 ? dot / std::sqrt(n2 > eps2 ? n2 : 1.0) : 0.0);
  }
}

// min of v[lo..hi) (hi > lo) and the first index attaining it. A vectorized min reduction,
// then a blockwise search for the first equal element: a plain argmin loop does not vectorize.
GAP_CPD_CLONES
double min_first(const double* __restrict v, int lo, int hi, int* arg) {
  double best = v[lo];
#pragma omp simd reduction(min : best)
  for (int a = lo; a < hi; ++a) best = v[a] < best ? v[a] : best;
  constexpr int kBlock = 16;
  int a = lo;
  for (; a + kBlock <= hi; a += kBlock) {
    int hit = 0;
#pragma omp simd reduction(| : hit)
    for (int k = 0; k < kBlock; ++k) hit |= v[a + k] == best ? 1 : 0;
    if (hit) break;
  }
  *arg = lo;
  for (; a < hi; ++a) {
    if (v[a] == best) {
      *arg = a;
      break;
    }
  }
  return best;
}

// c(a, b) through the same hot loop, so that both CPD paths share one formula.
double prefix_cost(const Prefix& x, const CpdParams& p, int a, int b) {
  std::vector<double> zeros(static_cast<size_t>(a) + 1, 0.0), out(static_cast<size_t>(a) + 1, 0.0);
  if (p.cost == CpdCost::kGap) {
    eval_gap(x, zeros.data(), a, a + 1, b, p.alpha, p.beta, p.eps_position * p.eps_position,
             p.eps_rotation * p.eps_rotation, p.eps_gripper, out.data());
  } else {
    eval_cosine(x, zeros.data(), a, a + 1, b, p.eps_position * p.eps_position, out.data());
  }
  return out[static_cast<size_t>(a)];
}

void check_params(const CpdParams& p) {
  if (p.min_segment < 1) throw std::invalid_argument("cpd: min_segment must be >= 1");
  if (!std::isfinite(p.alpha) || !std::isfinite(p.beta) || !std::isfinite(p.penalty))
    throw std::invalid_argument("cpd: alpha, beta and penalty must be finite");
}

// The pruning bound LB(i, j) of the segment [i, j) (see cpd_exact), from the prefix sums:
// -|W_p| - |alpha| |W_r| + min_s(-beta cnt_s) for kGap, -|W| for kCosine.
GAP_CPD_CLONES
void end_bounds(const Prefix& x, const CpdParams& p, int t, int e0, int e1, double abs_alpha,
                double* __restrict out) {  // out[b - e0] = LB(t, b), b in [e0, e1)
  const double* __restrict u[7];
  double tu[7];
  for (int d = 0; d < 7; ++d) {
    u[d] = x.u[d].data();
    tu[d] = u[d][t];
  }
  if (p.cost == CpdCost::kGap) {
    const double* __restrict cp = x.cnt[0].data();
    const double* __restrict cz = x.cnt[1].data();
    const double* __restrict cm = x.cnt[2].data();
    const double beta = p.beta, tcp = cp[t], tcz = cz[t], tcm = cm[t];
    for (int b = e0; b < e1; ++b) {
      const double wx = u[0][b] - tu[0], wy = u[1][b] - tu[1], wz = u[2][b] - tu[2];
      const double rx = u[3][b] - tu[3], ry = u[4][b] - tu[4], rz = u[5][b] - tu[5];
      const double g0 = -beta * (cp[b] - tcp), g1 = -beta * (cz[b] - tcz), g2 = -beta * (cm[b] - tcm);
      const double g = std::min(g0, std::min(g1, g2));
      out[b - e0] = g - std::sqrt(wx * wx + wy * wy + wz * wz) - abs_alpha * std::sqrt(rx * rx + ry * ry + rz * rz);
    }
  } else {
    for (int b = e0; b < e1; ++b) {
      double w2 = 0;
      for (int d = 0; d < 7; ++d) w2 += (u[d][b] - tu[d]) * (u[d][b] - tu[d]);
      out[b - e0] = -std::sqrt(w2);
    }
  }
}

// H_T = min over a in [t0, t1) of F[a] + LB(a, t1).
double tile_bound(const Prefix& x, const CpdParams& p, const double* f, int t0, int t1, double abs_alpha) {
  const double* u[7];
  for (int d = 0; d < 7; ++d) u[d] = x.u[d].data();
  double h = kInf;
  for (int a = t0; a < t1; ++a) {
    double lb;
    if (p.cost == CpdCost::kGap) {
      const double wx = u[0][t1] - u[0][a], wy = u[1][t1] - u[1][a], wz = u[2][t1] - u[2][a];
      const double rx = u[3][t1] - u[3][a], ry = u[4][t1] - u[4][a], rz = u[5][t1] - u[5][a];
      double g = kInf;
      for (int k = 0; k < 3; ++k) g = std::min(g, -p.beta * (x.cnt[k][static_cast<size_t>(t1)] - x.cnt[k][static_cast<size_t>(a)]));
      lb = g - std::sqrt(wx * wx + wy * wy + wz * wz) - abs_alpha * std::sqrt(rx * rx + ry * ry + rz * rz);
    } else {
      double w2 = 0;
      for (int d = 0; d < 7; ++d) w2 += (u[d][t1] - u[d][a]) * (u[d][t1] - u[d][a]);
      lb = -std::sqrt(w2);
    }
    h = std::min(h, f[a] + lb);
  }
  return h;
}


CpdResult backtrack(const std::vector<int>& prev, int n, double cost) {
  CpdResult r;
  r.cost = cost;
  for (int b = n; b > 0; b = prev[static_cast<size_t>(b)]) {
    const int a = prev[static_cast<size_t>(b)];
    if (a > 0) r.change_points.push_back(a);
  }
  std::vector<int> asc(r.change_points.rbegin(), r.change_points.rend());
  r.change_points = std::move(asc);
  return r;
}

}  // namespace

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

CpdResult cpd_exact(const std::vector<Step7>& steps, const CpdParams& p) {
  check_params(p);
  const int n = static_cast<int>(steps.size());
  const Prefix x = build_prefix(steps, p);
  if (n == 0) return {};
  const int mseg = p.min_segment;
  if (int64_t{n} < 2 * int64_t{mseg}) {  // one segment (64-bit: min_segment may be INT_MAX)
    CpdResult r{{}, prefix_cost(x, p, 0, n) + p.penalty};
    r.candidates = 1;
    return r;
  }
  std::vector<double> f(static_cast<size_t>(n) + 1, kInf), tmp(static_cast<size_t>(n) + 1, kInf);
  std::vector<int> prev(static_cast<size_t>(n) + 1, 0);
  f[0] = 0.0;
  const double ep2 = p.eps_position * p.eps_position, er2 = p.eps_rotation * p.eps_rotation;
  auto* gap_kernel = &eval_gap;
#ifdef GAP_CPD_AVX512
  if (p.simd && have_avx512()) gap_kernel = &eval_gap_avx512;
  // The float32 filter (see float_tile_bound): kGap, AVX-512, positive dead bands (its error
  // bound divides by them), counts and lengths exact in float.
  const bool use_float = p.float_filter && p.simd && have_avx512() && p.cost == CpdCost::kGap &&
                         p.eps_position > 0 && p.eps_rotation > 0 && p.eps_gripper >= 0 && n < (1 << 23);
  FloatTiles ft;
  double slack_m = 0, slack_u = 0;
  if (use_float) {
    for (auto& v : ft.m) v.resize(static_cast<size_t>(n) + 1);
    for (auto& v : ft.u) v.resize(static_cast<size_t>(n) + 1);
    for (auto& v : ft.c) v.resize(static_cast<size_t>(n) + 1);
    ft.f.resize(static_cast<size_t>(n) + 1);
    double mmax = 0;
    for (int d = 0; d < 7; ++d)
      for (double v : x.m[d]) mmax = std::max(mmax, std::fabs(v));
    slack_m = 1e-7 * mmax;
    slack_u = 1e-7 * n;
  }
#else
  const bool use_float = false;
#endif
  const bool parallel = p.threads > 1 && n >= 2000;
  std::vector<double> tmp2(parallel ? tmp.size() : 0);
  // buf[a] = F[a] + c(a, b) for a in [lo, hi).
  auto eval_into = [&](double* buf, int lo, int hi, int b) {
    if (p.cost == CpdCost::kGap) gap_kernel(x, f.data(), lo, hi, b, p.alpha, p.beta, ep2, er2, p.eps_gripper, buf);
    else eval_cosine(x, f.data(), lo, hi, b, ep2, buf);
  };
  // Candidates for F[b]: a = 0 and every a in [mseg, b - mseg]. The starts a >= mseg are cut
  // into tiles of kTile starts; tile k = [mseg + k kTile, mseg + (k + 1) kTile) is "final" for a
  // block of kBlockB ends [b0, b1) once its end <= b0 - mseg + 1 (every a in it is a valid
  // candidate of every b of the block and its F[a] is known). A block first takes the final
  // tiles, nearest first, each tile reused by all b of the block (the prefix arrays, 13-17
  // doubles per a, outgrow L2 at n = 10,000), then each b in order takes the few remaining
  // a's near the diagonal.
  //
  // Pruning (exact; docs/trainer.md, "Why the pruning is exact"): LB(a, b) = -|W_p(a,b)| -
  // |alpha| |W_r(a,b)| + min_s(-beta cnt_s(a,b)), with W the sums of unit step vectors, is a
  // lower bound of c(a, b) (c uses one particular direction, LB the best one) and
  // superadditive (a minimum of a sum >= the sum of the minima): LB(a,b) >= LB(a,t) + LB(t,b).
  // So for every a in tile T = [t0, t1) and b >= t1:
  //   F[a] + c(a, b) >= H_T + LB(t1, b),   H_T = min_{a in T} (F[a] + LB(a, t1)),
  // and a tile whose bound exceeds the best candidate found so far (plus a margin far above
  // the rounding error of either side) cannot hold the minimum, nor tie with it: skipping it
  // changes neither F[b] nor the chosen a. A tile that survives is bounded once more by the
  // float32 filter (float_tile_bound: float values minus a worst-case rounding bound) before
  // the double kernel evaluates it; the nearest tile goes straight to double.
  // Tiles of 128 starts are fine-grained enough for the bounds; with neither bound, 1024 (fewer
  // kernel calls, each tile still reused from L2 by the block's 32 ends).
  constexpr int kBlockB = 32;
  const int kTile = p.prune || use_float ? kFineTile : 1024;
  constexpr int64_t kSplitWork = int64_t{1} << 17;  // candidates (~0.2 ms): a thread start is ~0.05 ms
  const double abs_alpha = std::fabs(p.alpha);
  // Rounding of either side is ~1e-16 relative to the prefix sums (<= n) and to F: the margin
  // (with 1e-12 |best| below) is orders of magnitude above it and far below a useful bound gap.
  const double margin = 1e-9 * (1.0 + n) * (1.0 + abs_alpha + std::fabs(p.beta));
  std::vector<double> tile_h;  // H_T of the final tiles
  tile_h.reserve(static_cast<size_t>(n / kTile) + 1);
  std::vector<double> lb(p.prune ? (static_cast<size_t>(n / kTile) + 1) * kBlockB : 0);
  double best[kBlockB];
  int arg[kBlockB];
  int64_t evaluated = 0, evaluated2 = 0, evaluated_f = 0, evaluated2_f = 0;
  for (int b0 = mseg; b0 <= n; b0 += kBlockB) {
    const int b1 = std::min(b0 + kBlockB, n + 1);
    for (int b = b0; b < b1; ++b) {
      eval_into(tmp.data(), 0, 1, b);
      best[b - b0] = tmp[0];
      arg[b - b0] = 0;
    }
    evaluated += b1 - b0;
    const int final_hi = b0 - mseg + 1;
    while (mseg + (static_cast<int>(tile_h.size()) + 1) * kTile <= final_hi) {
      const int t0 = mseg + static_cast<int>(tile_h.size()) * kTile;
      tile_h.push_back(tile_bound(x, p, f.data(), t0, t0 + kTile, abs_alpha));
#ifdef GAP_CPD_AVX512
      if (use_float) add_float_tile(x, f.data(), t0, t0 + kTile, slack_m, slack_u, &ft);
#endif
    }
    const int tiles = static_cast<int>(tile_h.size());
    const int full_hi = mseg + tiles * kTile;
    // Final tiles k in [k_lo, k_hi) for ends [e0, e1) into buffer buf, nearest tile first;
    // ends are independent, so two threads can split them without changing any result.
    // lb[k * kBlockB + (b - b0)] = LB(end of tile k, b).
    auto phase1 = [&](int k_lo, int k_hi, int e0, int e1, double* buf, int64_t* count, int64_t* count_float) {
      for (int k = k_hi - 1; k >= k_lo; --k) {
        const int t0 = mseg + k * kTile, t1 = t0 + kTile;
        const double h = tile_h[static_cast<size_t>(k)];
        for (int b = e0; b < e1; ++b) {
          double& bb = best[b - b0];
          const double thr = bb + margin + 1e-12 * std::fabs(bb);
          if (p.prune && h + lb[static_cast<size_t>(k * kBlockB + (b - b0))] > thr) continue;
#ifdef GAP_CPD_AVX512
          if (use_float && k != tiles - 1) {  // the nearest tile usually holds the minimum: straight to double
            *count_float += kTile;
            const double fb = f[static_cast<size_t>(t0)] +
                              static_cast<double>(float_tile_bound(x, ft, static_cast<size_t>(k), t0, t1, b, p));
#ifdef GAP_CPD_VERIFY_FLOAT_BOUND  // test builds: the bound must hold for every tile, not only the chosen
            eval_into(buf, t0, t1, b);
            for (int a = t0; a < t1; ++a)
              if (std::isfinite(buf[a]) && fb > buf[a]) {
                std::fprintf(stderr, "float bound %.17g > %.17g (a %d b %d)\n", fb, buf[a], a, b);
                std::abort();
              }
#endif
            if (fb > thr) continue;
          }
#else
          (void)count_float;
#endif
          eval_into(buf, t0, t1, b);
          *count += kTile;
          int ia = 0;
          const double v = min_first(buf, t0, t1, &ia);
          // Tiles go from near to far: on a tie the earlier (smaller) a wins.
          if (v < bb || (v == bb && ia < arg[b - b0])) {
            bb = v;
            arg[b - b0] = ia;
          }
        }
      }
    };
    if (p.prune)
      for (int k = 0; k < tiles; ++k)
        end_bounds(x, p, mseg + (k + 1) * kTile, b0, b1, abs_alpha, lb.data() + static_cast<size_t>(k) * kBlockB);
    int k_split = tiles;
    bool split = false;
    if (parallel && tiles > 1) {
      // The nearest tile first (it usually holds the minimum, and then the bound prunes most
      // others); the rest is split between two threads only when what survives the bound so
      // far is worth starting a thread for.
      phase1(tiles - 1, tiles, b0, b1, tmp.data(), &evaluated, &evaluated_f);
      k_split = tiles - 1;
      int64_t work = 0;
      for (int k = 0; k < k_split; ++k)
        for (int b = b0; b < b1; ++b)
          if (!p.prune ||
              !(tile_h[static_cast<size_t>(k)] + lb[static_cast<size_t>(k * kBlockB + (b - b0))] >
                best[b - b0] + margin + 1e-12 * std::fabs(best[b - b0])))
            work += kTile;
      split = work >= kSplitWork;
    }
    if (split) {
      const int mid = b0 + (b1 - b0) / 2;
      std::thread helper(phase1, 0, k_split, mid, b1, tmp2.data(), &evaluated2, &evaluated2_f);
      phase1(0, k_split, b0, mid, tmp.data(), &evaluated, &evaluated_f);
      helper.join();
    } else {
      phase1(0, k_split, b0, b1, tmp.data(), &evaluated, &evaluated_f);
    }
    for (int b = b0; b < b1; ++b) {
      const int lo = full_hi, hi = b - mseg + 1;
      if (hi > lo) {
        eval_into(tmp.data(), lo, hi, b);
        evaluated += hi - lo;
        int ia = 0;
        const double v = min_first(tmp.data(), lo, hi, &ia);
        if (v < best[b - b0]) {
          best[b - b0] = v;
          arg[b - b0] = ia;
        }
      }
      f[static_cast<size_t>(b)] = best[b - b0] + p.penalty;
      prev[static_cast<size_t>(b)] = arg[b - b0];
    }
  }
  CpdResult r = backtrack(prev, n, f[static_cast<size_t>(n)]);
  r.candidates = evaluated + evaluated2;
  r.candidates_float = evaluated_f + evaluated2_f;
  return r;
}

CpdResult cpd_brute_force(const std::vector<Step7>& steps, const CpdParams& p) {
  check_params(p);
  const int n = static_cast<int>(steps.size());
  if (n == 0) return {};
  for (const Step7& s : steps)
    for (double v : s)
      if (!std::isfinite(v)) throw std::invalid_argument("cpd: non-finite step vector");
  const int mseg = p.min_segment;
  if (int64_t{n} < 2 * int64_t{mseg}) return CpdResult{{}, segment_cost_direct(steps, 0, n, p) + p.penalty};
  std::vector<double> f(static_cast<size_t>(n) + 1, kInf);
  std::vector<int> prev(static_cast<size_t>(n) + 1, 0);
  f[0] = 0.0;
  for (int b = mseg; b <= n; ++b) {
    double best = kInf;
    int arg = 0;
    for (int a = 0; a <= b - mseg; ++a) {
      if (!(f[static_cast<size_t>(a)] < kInf)) continue;  // unreachable prefix
      const double v = f[static_cast<size_t>(a)] + segment_cost_direct(steps, a, b, p);
      if (v < best) {
        best = v;
        arg = a;
      }
    }
    f[static_cast<size_t>(b)] = best + p.penalty;
    prev[static_cast<size_t>(b)] = arg;
  }
  return backtrack(prev, n, f[static_cast<size_t>(n)]);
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
