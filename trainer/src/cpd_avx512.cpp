// The AVX-512 CPD kernels (GCC on x86-64; trainer/CMakeLists.txt builds cpd_no_avx512.cpp
// elsewhere): the double kernel with a fast reciprocal square root, and the float32 filter.
// Each function carries target("avx512f") rather than the file -mavx512f, so that nothing else
// compiled here (inline library code the linker may keep from this file) uses AVX-512; they run
// only where avx512_kernels() finds the CPU has it.
#include <immintrin.h>

#include <cmath>
#include <limits>
#include <vector>

#include "cpd_kernels.hpp"

namespace gap::trainer::cpd_detail {
namespace {

#define GAP_AVX512_INLINE __attribute__((target("avx512f"), always_inline)) inline

// The operations of the candidate formula for 8 doubles (Pd) and 16 floats (Ps), so that the
// double kernel and the float filter share one formula (motion, value below). Functions, not
// lambdas, carry target("avx512f") (a lambda does not inherit it); always_inline keeps each
// kernel one loop, as when the formula was written out in each.
#define GAP_AVX512_OPS(Name, Vec, Mask, sfx)                                                          \
  struct Name {                                                                                        \
    using V = Vec;                                                                                     \
    using M = Mask;                                                                                    \
    static GAP_AVX512_INLINE V sub(V a, V b) { return _mm512_sub_##sfx(a, b); }                        \
    static GAP_AVX512_INLINE V mul(V a, V b) { return _mm512_mul_##sfx(a, b); }                        \
    static GAP_AVX512_INLINE V fmadd(V a, V b, V c) { return _mm512_fmadd_##sfx(a, b, c); }            \
    static GAP_AVX512_INLINE V fnmadd(V a, V b, V c) { return _mm512_fnmadd_##sfx(a, b, c); }          \
    static GAP_AVX512_INLINE M gt(V a, V b) { return _mm512_cmp_##sfx##_mask(a, b, _CMP_GT_OQ); }     \
    static GAP_AVX512_INLINE M lt(V a, V b) { return _mm512_cmp_##sfx##_mask(a, b, _CMP_LT_OQ); }     \
    static GAP_AVX512_INLINE V blend(M k, V a, V b) { return _mm512_mask_blend_##sfx(k, a, b); }       \
  }
GAP_AVX512_OPS(Pd, __m512d, __mmask8, pd);
GAP_AVX512_OPS(Ps, __m512, __mmask16, ps);
#undef GAP_AVX512_OPS

// Loads the prefix values of the lanes' starts a from arrays p[0..]: doubles where k is set
// (the tail of a range), floats all 16. Loaded where used, as the formula was written out, so
// that few registers hold loads and the broadcast operands stay in registers.
struct LoadPd {
  const double* const* p;
  int a;
  __mmask8 k;
  GAP_AVX512_INLINE __m512d operator()(int d) const { return _mm512_maskz_loadu_pd(k, p[d] + a); }
};
struct LoadPs {
  const std::vector<float>* p;
  size_t a;
  GAP_AVX512_INLINE __m512 operator()(int d) const { return _mm512_loadu_ps(p[d].data() + a); }
};

// Per lane (start a, end b): the squared norms of the segment's position and rotation motion
// P, R and their dot products with the segment's unit-vector sums W. bm, bu: the prefix values
// at b; lm, lu: loads of those at a.
template <class O>
struct Motion {
  typename O::V np2, nr2, dp, dr;
};

template <class O, class Ld>
GAP_AVX512_INLINE Motion<O> motion(const typename O::V* bm, const typename O::V* bu, const Ld& lm, const Ld& lu) {
  const auto px = O::sub(bm[0], lm(0)), py = O::sub(bm[1], lm(1)), pz = O::sub(bm[2], lm(2));
  const auto rx = O::sub(bm[3], lm(3)), ry = O::sub(bm[4], lm(4)), rz = O::sub(bm[5], lm(5));
  Motion<O> r;
  r.np2 = O::fmadd(px, px, O::fmadd(py, py, O::mul(pz, pz)));
  r.nr2 = O::fmadd(rx, rx, O::fmadd(ry, ry, O::mul(rz, rz)));
  r.dp = O::fmadd(px, O::sub(bu[0], lu(0)), O::fmadd(py, O::sub(bu[1], lu(1)), O::mul(pz, O::sub(bu[2], lu(2)))));
  r.dr = O::fmadd(rx, O::sub(bu[3], lu(3)), O::fmadd(ry, O::sub(bu[4], lu(4)), O::mul(rz, O::sub(bu[5], lu(5)))));
  return r;
}

// F[a] + c(a, b) from F[a] (lf), the cosine terms tp, tr, the gripper motion g and the sign
// counts at b (bc) and a (lc), {+, 0, -}: the steps whose sign equals sgn(g) (dead band egp,
// -egp = egm) count beta each.
template <class O, class Ld>
GAP_AVX512_INLINE typename O::V value(typename O::V lf, typename O::V tp, typename O::V tr, typename O::V g,
                                      typename O::V egp, typename O::V egm, const typename O::V* bc, const Ld& lc,
                                      typename O::V va, typename O::V vb) {
  const auto gp = O::gt(g, egp), gm = O::lt(g, egm);
  auto same = O::sub(bc[1], lc(1));
  same = O::blend(gp, same, O::sub(bc[0], lc(0)));
  same = O::blend(gm, same, O::sub(bc[2], lc(2)));
  auto v = O::sub(lf, tp);
  v = O::fnmadd(va, tr, v);
  return O::fnmadd(vb, same, v);
}

// 1/sqrt(v) from vrsqrt14pd refined by two Newton steps (relative error ~1e-16, like sqrt + div).
GAP_AVX512_INLINE __m512d inv_sqrt(__m512d v, __m512d half, __m512d three_half) {
  __m512d y = _mm512_maskz_rsqrt14_pd(0xFF, v);  // maskz: GCC 12 warns on the plain form
  const __m512d hv = _mm512_mul_pd(half, v);
  y = _mm512_mul_pd(y, _mm512_fnmadd_pd(_mm512_mul_pd(hv, y), y, three_half));
  return _mm512_mul_pd(y, _mm512_fnmadd_pd(_mm512_mul_pd(hv, y), y, three_half));
}

// out[a] = F[a] + c(a, b) like eval_gap: sqrt and division are what limit the portable
// loop (about 7 cycles per candidate), so 1/sqrt comes from inv_sqrt, 8 candidates per instruction.
__attribute__((target("avx512f"))) void eval_gap_avx512(const Prefix& x, const double* __restrict f, int a0,
                                                        int a1, int b, double alpha, double beta, double eps_p2,
                                                        double eps_r2, double eps_g, double* __restrict out) {
  const double* m[7];
  const double* u[6];
  const double* c[3];
  for (int d = 0; d < 7; ++d) m[d] = x.m[d].data();
  for (int d = 0; d < 6; ++d) u[d] = x.u[d].data();
  for (int s = 0; s < 3; ++s) c[s] = x.cnt[s].data();
  __m512d bm[7], bu[6], bc[3];
  for (int d = 0; d < 7; ++d) bm[d] = _mm512_set1_pd(m[d][b]);
  for (int d = 0; d < 6; ++d) bu[d] = _mm512_set1_pd(u[d][b]);
  for (int s = 0; s < 3; ++s) bc[s] = _mm512_set1_pd(c[s][b]);
  const __m512d ep2 = _mm512_set1_pd(eps_p2), er2 = _mm512_set1_pd(eps_r2);
  const __m512d egp = _mm512_set1_pd(eps_g), egm = _mm512_set1_pd(-eps_g);
  const __m512d va = _mm512_set1_pd(alpha), vb = _mm512_set1_pd(beta);
  const __m512d half = _mm512_set1_pd(0.5), three_half = _mm512_set1_pd(1.5);
  for (int a = a0; a < a1; a += 8) {
    const int n = a1 - a;
    const __mmask8 k = n >= 8 ? static_cast<__mmask8>(0xFF) : static_cast<__mmask8>((1u << n) - 1u);
    const LoadPd lm{m, a, k}, lu{u, a, k}, lc{c, a, k};
    const Motion<Pd> q = motion<Pd>(bm, bu, lm, lu);
    const __m512d tp = _mm512_maskz_mul_pd(Pd::gt(q.np2, ep2), q.dp, inv_sqrt(q.np2, half, three_half));
    const __m512d tr = _mm512_maskz_mul_pd(Pd::gt(q.nr2, er2), q.dr, inv_sqrt(q.nr2, half, three_half));
    const __m512d g = _mm512_sub_pd(bm[6], lm(6));
    const __m512d v = value<Pd>(_mm512_maskz_loadu_pd(k, f + a), tp, tr, g, egp, egm, bc, lc, va, vb);
    _mm512_mask_storeu_pd(out + a, k, v);
  }
}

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

GAP_AVX512_INLINE FloatOperands float_operands(const Prefix& x, const FloatTiles& ft, size_t k, int r, int b,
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
GAP_AVX512_INLINE __m512 float_lanes(const FloatOperands& o, const FloatTiles& ft, int a, int b) {
  const __m512 half = o.half, three_half = o.three_half;
  const size_t sa = static_cast<size_t>(a);
  const LoadPs lm{ft.m, sa}, lu{ft.u, sa}, lc{ft.c, sa};
  const Motion<Ps> q = motion<Ps>(o.bm, o.bu, lm, lu);
  const __m512 np2 = q.np2, nr2 = q.nr2;
  // One Newton step (float precision), and 0 outside the dead bands before the error bound uses it.
  const __mmask16 okp = Ps::gt(np2, o.vep2), okr = Ps::gt(nr2, o.ver2);
  __m512 ip = _mm512_maskz_rsqrt14_ps(okp, np2);
  ip = _mm512_mul_ps(ip, _mm512_fnmadd_ps(_mm512_mul_ps(_mm512_mul_ps(half, np2), ip), ip, three_half));
  __m512 ir = _mm512_maskz_rsqrt14_ps(okr, nr2);
  ir = _mm512_mul_ps(ir, _mm512_fnmadd_ps(_mm512_mul_ps(_mm512_mul_ps(half, nr2), ir), ir, three_half));
  ip = _mm512_maskz_mov_ps(okp, ip);
  ir = _mm512_maskz_mov_ps(okr, ir);
  const __m512 tp = _mm512_mul_ps(q.dp, ip), tr = _mm512_mul_ps(q.dr, ir);
  const __m512 g = _mm512_sub_ps(o.bm[6], lm(6));
  const __m512 v = value<Ps>(_mm512_loadu_ps(ft.f.data() + sa), tp, tr, g, o.veg,
                             _mm512_sub_ps(_mm512_setzero_ps(), o.veg), o.bc, lc, o.va, o.vb);
  const __m512 len = _mm512_sub_ps(_mm512_set1_ps(static_cast<float>(b - a)), o.lane);  // exact below 2^24
  const __m512 tol =
      _mm512_fmadd_ps(len, _mm512_fmadd_ps(o.cp16, ip, _mm512_fmadd_ps(o.cr16, ir, o.a1)), o.a0);
  const __m512 lb = _mm512_sub_ps(v, tol);
  // Undecidable dead bands and non-finite lanes: -inf (the tile goes to the double kernel).
  const __m512 absg = _mm512_abs_ps(g);
  __mmask16 amb = _mm512_cmp_ps_mask(_mm512_abs_ps(_mm512_sub_ps(np2, o.vep2)), o.bandp, _CMP_LE_OQ);
  amb |= _mm512_cmp_ps_mask(_mm512_abs_ps(_mm512_sub_ps(nr2, o.ver2)), o.bandr, _CMP_LE_OQ);
  amb |= _mm512_cmp_ps_mask(_mm512_abs_ps(_mm512_sub_ps(absg, o.veg)), _mm512_fmadd_ps(o.bandg1, absg, o.bandg0),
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

#undef GAP_AVX512_INLINE

}  // namespace

const Avx512Kernels* avx512_kernels() {
  static const Avx512Kernels kernels{&eval_gap_avx512, &float_tile_bound};
  static const bool yes = __builtin_cpu_supports("avx512f") != 0;
  return yes ? &kernels : nullptr;
}

}  // namespace gap::trainer::cpd_detail
