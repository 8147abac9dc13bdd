// The portable CPD kernels: candidates F[a] + c(a, b) of one end b over a range of starts, their
// first minimum, and the pruning bound. Cloned for x86-64-v4 (AVX-512), x86-64-v3 (AVX2 + FMA)
// and a portable default, chosen at load time by the CPU; this file is built with -O3,
// -fno-math-errno (so that sqrt vectorizes) and -fopenmp-simd (trainer/CMakeLists.txt).
#include <algorithm>
#include <cmath>

#include "cpd_kernels.hpp"

namespace gap::trainer::cpd_detail {
namespace {

// LB of one segment from its sums of unit vectors (position w, rotation r) and its gripper
// sign counts times -beta: -|W_p| - |alpha| |W_r| + min_s(-beta cnt_s).
inline double gap_lb(double wx, double wy, double wz, double rx, double ry, double rz, double g0, double g1,
                     double g2, double abs_alpha) {
  const double g = std::min(g0, std::min(g1, g2));
  return g - std::sqrt(wx * wx + wy * wy + wz * wz) - abs_alpha * std::sqrt(rx * rx + ry * ry + rz * rz);
}

}  // namespace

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
    for (int b = e0; b < e1; ++b)
      out[b - e0] = gap_lb(u[0][b] - tu[0], u[1][b] - tu[1], u[2][b] - tu[2], u[3][b] - tu[3], u[4][b] - tu[4],
                           u[5][b] - tu[5], -beta * (cp[b] - tcp), -beta * (cz[b] - tcz), -beta * (cm[b] - tcm),
                           abs_alpha);
  } else {
    for (int b = e0; b < e1; ++b) {
      double w2 = 0;
      for (int d = 0; d < 7; ++d) w2 += (u[d][b] - tu[d]) * (u[d][b] - tu[d]);
      out[b - e0] = -std::sqrt(w2);
    }
  }
}

// H_T = min over a in [t0, t1) of F[a] + LB(a, t1). Once per tile: not cloned.
double tile_bound(const Prefix& x, const CpdParams& p, const double* f, int t0, int t1, double abs_alpha) {
  const double* u[7];
  const double* c[3];
  for (int d = 0; d < 7; ++d) u[d] = x.u[d].data();
  for (int k = 0; k < 3; ++k) c[k] = x.cnt[k].data();
  double h = kInf;
  for (int a = t0; a < t1; ++a) {
    double lb;
    if (p.cost == CpdCost::kGap) {
      lb = gap_lb(u[0][t1] - u[0][a], u[1][t1] - u[1][a], u[2][t1] - u[2][a], u[3][t1] - u[3][a],
                  u[4][t1] - u[4][a], u[5][t1] - u[5][a], -p.beta * (c[0][t1] - c[0][a]),
                  -p.beta * (c[1][t1] - c[1][a]), -p.beta * (c[2][t1] - c[2][a]), abs_alpha);
    } else {
      double w2 = 0;
      for (int d = 0; d < 7; ++d) w2 += (u[d][t1] - u[d][a]) * (u[d][t1] - u[d][a]);
      lb = -std::sqrt(w2);
    }
    h = std::min(h, f[a] + lb);
  }
  return h;
}

}  // namespace gap::trainer::cpd_detail
