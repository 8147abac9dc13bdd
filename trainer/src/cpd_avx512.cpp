// The AVX-512 CPD kernels (GCC on x86-64; trainer/CMakeLists.txt builds cpd_no_avx512.cpp
// elsewhere): the double kernel with a fast reciprocal square root, and the float32 filter.
// Each function carries target("avx512f") rather than the file -mavx512f, so that nothing else
// compiled here (inline library code the linker may keep from this file) uses AVX-512; they run
// only where avx512_kernels() finds the CPU has it.
#include <immintrin.h>

#include <cmath>
#include <limits>

#include "cpd_kernels.hpp"

namespace gap::trainer::cpd_detail {
namespace {

// out[a] = F[a] + c(a, b) like eval_gap: sqrt and division are what limit the portable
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

// The float32 filter: for a tile of starts and one end b, a lower bound of
// min_a (F[a] + c(a, b)) computed in float, 16 candidates per instruction, from values stored
// relative to the tile's first start r (so that their magnitudes stay small). The DP evaluates
// the tile in double only when this bound does not exceed the best candidate so far, so the
// result is the double path's, to the bit. The bound is v_float - tol with tol a worst-case
// bound of |v_float - v_double| (first-order rounding analysis, times 2-4 for safety):
//   cos terms: |tp_f - tp| <= 2 eps (Du + |W|) + 4 eps (Dm + |P|) |W| / |P| + 12 eps |W|
//   (P, W: segment motion and unit-vector sum, |W| <= L = b - a; Dm, Du: the largest |value -
//   value at r| in the tile, from the float rounding of tile-relative inputs), likewise alpha tr;
//   exact counts for beta; eps |F[a] - F[r]| and eps per addition for the rest.
// Lanes where float cannot decide a dead band (|P|^2 near eps_p^2, |R|^2 near eps_r^2, |g| near
// eps_g, within the same error bound) and non-finite lanes get -inf: the tile is re-evaluated.

// The broadcast operands of one tile and end (always_inline, like the helpers below, keeps them
// in registers across the loop as when this was one function).
struct FloatOperands {
  __m512 bm[7], bu[6], bc[3];
  __m512 a0, a1, cp16, cr16, vep2, ver2, bandp, bandr, veg, bandg0, bandg1, va, vb, half, three_half, ninf, lane;
};

__attribute__((target("avx512f"), always_inline)) inline FloatOperands float_operands(const Prefix& x,
                                                                                    const FloatTiles& ft, size_t k,
                                                                                    int r, int b,
                                                                                    const CpdParams& p) {
  constexpr double kEps = 1.0 / 16777216.0;  // float unit roundoff 2^-24
  const size_t sb = static_cast<size_t>(b), sr = static_cast<size_t>(r);
  FloatOperands o;
  for (int d = 0; d < 7; ++d) o.bm[d] = _mm512_set1_ps(static_cast<float>(x.m[d][sb] - x.m[d][sr]));
  for (int d = 0; d < 6; ++d) o.bu[d] = _mm512_set1_ps(static_cast<float>(x.u[d][sb] - x.u[d][sr]));
  for (int c = 0; c < 3; ++c) o.bc[c] = _mm512_set1_ps(static_cast<float>(x.cnt[c][sb] - x.cnt[c][sr]));
  const double aa = std::fabs(p.alpha), ab = std::fabs(p.beta);
  const double dm = ft.dm[k], dr = ft.dr[k], du = ft.du[k], dur = ft.dur[k], dg = ft.dg[k], df = ft.df[k];
  // tol = eps (A0 + L (A1 + Cp / |P| + Cr / |R|)), each term 2-4x its first-order bound.
  o.a0 = _mm512_set1_ps(static_cast<float>(kEps * (8 * du + 8 * aa * dur + 8 * df)));
  o.a1 = _mm512_set1_ps(static_cast<float>(kEps * (72 + 72 * aa + 2 * ab + 6 * (1 + aa + ab))));
  o.cp16 = _mm512_set1_ps(static_cast<float>(kEps * 16 * dm));
  o.cr16 = _mm512_set1_ps(static_cast<float>(kEps * 16 * aa * dr));
  const double ep2 = p.eps_position * p.eps_position, er2 = p.eps_rotation * p.eps_rotation;
  o.vep2 = _mm512_set1_ps(static_cast<float>(ep2));
  o.ver2 = _mm512_set1_ps(static_cast<float>(er2));
  o.bandp = _mm512_set1_ps(static_cast<float>(ep2 * 16 * kEps * (1 + dm / p.eps_position) + 1e-30));
  o.bandr = _mm512_set1_ps(static_cast<float>(er2 * 16 * kEps * (1 + dr / p.eps_rotation) + 1e-30));
  o.veg = _mm512_set1_ps(static_cast<float>(p.eps_gripper));
  o.bandg0 = _mm512_set1_ps(static_cast<float>(8 * kEps * dg + 1e-30));
  o.bandg1 = _mm512_set1_ps(static_cast<float>(8 * kEps));
  o.va = _mm512_set1_ps(static_cast<float>(p.alpha));
  o.vb = _mm512_set1_ps(static_cast<float>(p.beta));
  o.half = _mm512_set1_ps(0.5f);
  o.three_half = _mm512_set1_ps(1.5f);
  o.ninf = _mm512_set1_ps(-std::numeric_limits<float>::infinity());
  o.lane = _mm512_set_ps(15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0);
  return o;
}

// The float values of starts [a, a + 16) minus their error bound; -inf where undecidable.
__attribute__((target("avx512f"), always_inline)) inline __m512 float_lanes(const FloatOperands& o,
                                                                          const FloatTiles& ft, int a, int b) {
  const __m512 *bm = o.bm, *bu = o.bu, *bc = o.bc;
  const __m512 half = o.half, three_half = o.three_half, va = o.va, vb = o.vb, vep2 = o.vep2, ver2 = o.ver2;
  const __m512 veg = o.veg, lane = o.lane;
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
      _mm512_fmadd_ps(len, _mm512_fmadd_ps(o.cp16, ip, _mm512_fmadd_ps(o.cr16, ir, o.a1)), o.a0);
  const __m512 lb = _mm512_sub_ps(v, tol);
  // Undecidable dead bands and non-finite lanes: -inf (the tile goes to the double kernel).
  const __m512 absg = _mm512_abs_ps(g);
  __mmask16 amb = _mm512_cmp_ps_mask(_mm512_abs_ps(_mm512_sub_ps(np2, vep2)), o.bandp, _CMP_LE_OQ);
  amb |= _mm512_cmp_ps_mask(_mm512_abs_ps(_mm512_sub_ps(nr2, ver2)), o.bandr, _CMP_LE_OQ);
  amb |= _mm512_cmp_ps_mask(_mm512_abs_ps(_mm512_sub_ps(absg, veg)), _mm512_fmadd_ps(o.bandg1, absg, o.bandg0),
                            _CMP_LE_OQ);
  amb |= _mm512_cmp_ps_mask(lb, lb, _CMP_UNORD_Q);
  amb |= _mm512_cmp_ps_mask(_mm512_abs_ps(lb), _mm512_set1_ps(std::numeric_limits<float>::max()), _CMP_GT_OQ);
  return _mm512_mask_mov_ps(lb, amb, o.ninf);
}

// min over a in [t0, t1) (t1 - t0 a multiple of 16) of a lower bound of F[a] - F[t0] + c(a, b).
__attribute__((target("avx512f"))) float float_tile_bound(const Prefix& x, const FloatTiles& ft, size_t k, int t0,
                                                         int t1, int b, const CpdParams& p) {
  const FloatOperands o = float_operands(x, ft, k, t0, b, p);
  __m512 acc = _mm512_set1_ps(std::numeric_limits<float>::infinity());
  for (int a = t0; a < t1; a += 16)
    acc = _mm512_maskz_min_ps(0xFFFF, acc, float_lanes(o, ft, a, b));  // maskz: GCC 12 warns on the plain form
  alignas(64) float lanes[16];  // (_mm512_reduce_min_ps trips GCC 12's uninitialized warning)
  _mm512_store_ps(lanes, acc);
  float m = lanes[0];
  for (int i = 1; i < 16; ++i) m = lanes[i] < m ? lanes[i] : m;
  return m;
}

}  // namespace

const Avx512Kernels* avx512_kernels() {
  static const Avx512Kernels kernels{&eval_gap_avx512, &float_tile_bound};
  static const bool yes = __builtin_cpu_supports("avx512f") != 0;
  return yes ? &kernels : nullptr;
}

}  // namespace gap::trainer::cpd_detail
