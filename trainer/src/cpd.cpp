// Change point detection: the exact O(n^2) DP over candidates from the kernels
// (cpd_kernels.hpp), its backtrack, and the O(n^3) reference DP.
//
// Why the O(1) cost holds: the segment motion M = sum of step vectors telescopes into a
// prefix-sum difference, and sum_i cos(M, v_i) = M . (U_b - U_a) / |M| where U is the prefix
// sum of the unit step vectors (0 for steps without direction). The gripper term counts the
// steps whose sign equals sgn(M_g): prefix counts per sign class.
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <thread>

#include "cpd_kernels.hpp"

namespace gap::trainer {
namespace {

using namespace cpd_detail;

constexpr int kFineTile = 128;  // a multiple of 16 (the float filter's width)
constexpr int kBlockB = 32;
constexpr int64_t kSplitWork = int64_t{1} << 17;  // candidates (~0.2 ms): a thread start is ~0.05 ms

void check_params(const CpdParams& p) {
  if (p.min_segment < 1) throw std::invalid_argument("cpd: min_segment must be >= 1");
  if (!std::isfinite(p.alpha) || !std::isfinite(p.beta) || !std::isfinite(p.penalty))
    throw std::invalid_argument("cpd: alpha, beta and penalty must be finite");
}

// buf[a] = f[a] + c(a, b) for a in [lo, hi), with the kGap kernel gap.
void eval_candidates(const Prefix& x, const CpdParams& p, GapKernel gap, const double* f, int lo, int hi, int b,
                     double* buf) {
  const double ep2 = p.eps_position * p.eps_position;
  if (p.cost == CpdCost::kGap)
    gap(x, f, lo, hi, b, p.alpha, p.beta, ep2, p.eps_rotation * p.eps_rotation, p.eps_gripper, buf);
  else
    eval_cosine(x, f, lo, hi, b, ep2, buf);
}

// c(a, b) through the portable hot loop, so that both CPD paths share one formula.
double prefix_cost(const Prefix& x, const CpdParams& p, int a, int b) {
  std::vector<double> zeros(static_cast<size_t>(a) + 1, 0.0), out(static_cast<size_t>(a) + 1, 0.0);
  eval_candidates(x, p, &eval_gap, zeros.data(), a, a + 1, b, out.data());
  return out[static_cast<size_t>(a)];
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

// Candidates evaluated by one thread: in double, and bounded by the float filter.
struct Counts {
  int64_t dbl = 0, flt = 0;
};

// The exact DP, F[b] = min_a F[a] + c(a, b) + penalty, for n >= 2 min_segment.
//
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
class ExactDp {
 public:
  ExactDp(const Prefix& x, const CpdParams& p, FloatBoundCheck check, void* ctx);
  CpdResult run();

 private:
  void eval_into(double* buf, int lo, int hi, int b) const {
    eval_candidates(x_, p_, gap_kernel_, f_.data(), lo, hi, b, buf);
  }
  double threshold(int b) const {
    const double bb = best_[b - b0_];
    return bb + margin_ + 1e-12 * std::fabs(bb);
  }
  // lb_[k kBlockB + (b - b0)] = LB(end of tile k, b).
  bool pruned(int k, int b) const {
    return p_.prune && tile_h_[static_cast<size_t>(k)] + lb_[static_cast<size_t>(k * kBlockB + (b - b0_))] > threshold(b);
  }
  void start_block(int b1);
  bool float_rejects(int k, int b, double* buf, Counts* c) const;
  void scan_tiles(int k_lo, int k_hi, int e0, int e1, double* buf, Counts* c);
  void scan_final_tiles(int b1);
  void finish_block(int b1);

  const Prefix& x_;
  const CpdParams& p_;
  const FloatBoundCheck check_;
  void* const check_ctx_;
  const int n_, mseg_;
  GapKernel gap_kernel_ = &eval_gap;
  const Avx512Kernels* simd_ = nullptr;  // non-null: the float filter is on
  FloatTiles ft_;
  double slack_m_ = 0, slack_u_ = 0;
  int tile_ = kFineTile;
  double abs_alpha_ = 0, margin_ = 0;
  std::vector<double> f_, tmp_, tmp2_, tile_h_, lb_;  // tile_h_: H_T of the final tiles
  std::vector<int> prev_;
  int b0_ = 0, tiles_ = 0;  // the block's first end and its number of final tiles
  double best_[kBlockB];
  int arg_[kBlockB];
  Counts main_, helper_;
};

ExactDp::ExactDp(const Prefix& x, const CpdParams& p, FloatBoundCheck check, void* ctx)
    : x_(x), p_(p), check_(check), check_ctx_(ctx), n_(x.n), mseg_(p.min_segment) {
  const Avx512Kernels* avx = p.simd ? avx512_kernels() : nullptr;
  if (avx) gap_kernel_ = avx->eval_gap;
  // The float32 filter: kGap, AVX-512, positive dead bands (its error bound divides by them),
  // counts and lengths exact in float.
  if (avx && p.float_filter && p.cost == CpdCost::kGap && p.eps_position > 0 && p.eps_rotation > 0 &&
      p.eps_gripper >= 0 && n_ < (1 << 23)) {
    simd_ = avx;
    init_float_tiles(x, &ft_, &slack_m_, &slack_u_);
  }
  const size_t len = static_cast<size_t>(n_) + 1;
  f_.assign(len, kInf);
  tmp_.assign(len, kInf);
  prev_.assign(len, 0);
  f_[0] = 0.0;
  if (p.threads > 1 && n_ >= 2000) tmp2_.resize(len);
  tile_ = p.prune || simd_ ? kFineTile : 1024;
  abs_alpha_ = std::fabs(p.alpha);
  // Rounding of either side is ~1e-16 relative to the prefix sums (<= n) and to F: the margin
  // (with 1e-12 |best| in threshold) is orders of magnitude above it and far below a useful bound gap.
  margin_ = 1e-9 * (1.0 + n_) * (1.0 + abs_alpha_ + std::fabs(p.beta));
  tile_h_.reserve(static_cast<size_t>(n_ / tile_) + 1);
  lb_.resize(p.prune ? (static_cast<size_t>(n_ / tile_) + 1) * kBlockB : 0);
}

CpdResult ExactDp::run() {
  for (b0_ = mseg_; b0_ <= n_; b0_ += kBlockB) {
    const int b1 = std::min(b0_ + kBlockB, n_ + 1);
    start_block(b1);
    scan_final_tiles(b1);
    finish_block(b1);
  }
  CpdResult r = backtrack(prev_, n_, f_[static_cast<size_t>(n_)]);
  r.candidates = main_.dbl + helper_.dbl;
  r.candidates_float = main_.flt + helper_.flt;
  return r;
}

// a = 0 for every end of the block; the tiles that became final, with their bounds.
void ExactDp::start_block(int b1) {
  for (int b = b0_; b < b1; ++b) {
    eval_into(tmp_.data(), 0, 1, b);
    best_[b - b0_] = tmp_[0];
    arg_[b - b0_] = 0;
  }
  main_.dbl += b1 - b0_;
  const int final_hi = b0_ - mseg_ + 1;
  while (mseg_ + (static_cast<int>(tile_h_.size()) + 1) * tile_ <= final_hi) {
    const int t0 = mseg_ + static_cast<int>(tile_h_.size()) * tile_;
    tile_h_.push_back(tile_bound(x_, p_, f_.data(), t0, t0 + tile_, abs_alpha_));
    if (simd_) add_float_tile(x_, f_.data(), t0, t0 + tile_, slack_m_, slack_u_, &ft_);
  }
  tiles_ = static_cast<int>(tile_h_.size());
  if (p_.prune)
    for (int k = 0; k < tiles_; ++k)
      end_bounds(x_, p_, mseg_ + (k + 1) * tile_, b0_, b1, abs_alpha_, lb_.data() + static_cast<size_t>(k) * kBlockB);
}

// The float filter on tile k for end b (not the nearest tile, which usually holds the
// minimum: straight to double): true where its bound proves no start of it can win.
bool ExactDp::float_rejects(int k, int b, double* buf, Counts* c) const {
  if (!simd_ || k == tiles_ - 1) return false;
  const int t0 = mseg_ + k * tile_, t1 = t0 + tile_;
  c->flt += tile_;
  const double fb = f_[static_cast<size_t>(t0)] +
                    static_cast<double>(simd_->float_tile_bound(x_, ft_, static_cast<size_t>(k), t0, t1, b, p_));
  if (check_) {  // tests: the bound must hold for every tile, not only the chosen
    eval_into(buf, t0, t1, b);
    check_(check_ctx_, fb, buf + t0, t0, t1, b);
  }
  return fb > threshold(b);
}

// Final tiles k in [k_lo, k_hi) for ends [e0, e1) into buffer buf, nearest tile first; ends
// are independent, so two threads can split them without changing any result.
void ExactDp::scan_tiles(int k_lo, int k_hi, int e0, int e1, double* buf, Counts* c) {
  for (int k = k_hi - 1; k >= k_lo; --k) {
    const int t0 = mseg_ + k * tile_, t1 = t0 + tile_;
    for (int b = e0; b < e1; ++b) {
      if (pruned(k, b) || float_rejects(k, b, buf, c)) continue;
      eval_into(buf, t0, t1, b);
      c->dbl += tile_;
      int ia = 0;
      const double v = min_first(buf, t0, t1, &ia);
      // Tiles go from near to far: on a tie the earlier (smaller) a wins.
      double& bb = best_[b - b0_];
      if (v < bb || (v == bb && ia < arg_[b - b0_])) {
        bb = v;
        arg_[b - b0_] = ia;
      }
    }
  }
}

void ExactDp::scan_final_tiles(int b1) {
  int k_split = tiles_;
  bool split = false;
  if (!tmp2_.empty() && tiles_ > 1) {
    // The nearest tile first (it usually holds the minimum, and then the bound prunes most
    // others); the rest is split between two threads only when what survives the bound so
    // far is worth starting a thread for.
    scan_tiles(tiles_ - 1, tiles_, b0_, b1, tmp_.data(), &main_);
    k_split = tiles_ - 1;
    int64_t work = 0;
    for (int k = 0; k < k_split; ++k)
      for (int b = b0_; b < b1; ++b)
        if (!pruned(k, b)) work += tile_;
    split = work >= kSplitWork;
  }
  if (split) {
    const int mid = b0_ + (b1 - b0_) / 2;
    std::thread helper(&ExactDp::scan_tiles, this, 0, k_split, mid, b1, tmp2_.data(), &helper_);
    scan_tiles(0, k_split, b0_, mid, tmp_.data(), &main_);
    helper.join();
  } else {
    scan_tiles(0, k_split, b0_, b1, tmp_.data(), &main_);
  }
}

// The starts near the diagonal that no final tile holds, then F[b] and its start.
void ExactDp::finish_block(int b1) {
  const int full_hi = mseg_ + tiles_ * tile_;
  for (int b = b0_; b < b1; ++b) {
    const int lo = full_hi, hi = b - mseg_ + 1;
    if (hi > lo) {
      eval_into(tmp_.data(), lo, hi, b);
      main_.dbl += hi - lo;
      int ia = 0;
      const double v = min_first(tmp_.data(), lo, hi, &ia);
      if (v < best_[b - b0_]) {
        best_[b - b0_] = v;
        arg_[b - b0_] = ia;
      }
    }
    f_[static_cast<size_t>(b)] = best_[b - b0_] + p_.penalty;
    prev_[static_cast<size_t>(b)] = arg_[b - b0_];
  }
}

}  // namespace

CpdResult cpd_detail::cpd_exact_checked(const std::vector<Step7>& steps, const CpdParams& p, FloatBoundCheck check,
                                        void* ctx) {
  check_params(p);
  const int n = static_cast<int>(steps.size());
  const Prefix x = build_prefix(steps, p);
  if (n == 0) return {};
  if (int64_t{n} < 2 * int64_t{p.min_segment}) {  // one segment (64-bit: min_segment may be INT_MAX)
    CpdResult r{{}, prefix_cost(x, p, 0, n) + p.penalty};
    r.candidates = 1;
    return r;
  }
  return ExactDp(x, p, check, ctx).run();
}

CpdResult cpd_exact(const std::vector<Step7>& steps, const CpdParams& p) {
  return cpd_detail::cpd_exact_checked(steps, p, nullptr, nullptr);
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

}  // namespace gap::trainer
