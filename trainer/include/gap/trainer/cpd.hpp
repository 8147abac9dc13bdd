#pragma once
/// @file cpd.hpp
/// Change point detection (CPD) on a motion trajectory, exactly as GAP defines it
/// (docs/trainer.md, ../shared/design/GAP-METHOD.md).
///
/// The input is a sequence of n step vectors v_i in R^7 (i = 0..n-1), laid out as
/// [dp(3), dtheta(3), dg(1)]: for proprioception, v_i = s_{i+1} - s_i (see motion_steps()).
/// A segment [a, b) of steps has the overall motion M_ab = sum_{i=a}^{b-1} v_i (for states:
/// s_b - s_a, the paper's m_{a:b}). Its cost is
///
///   c(a,b) = sum_{i=a}^{b-1} d_i,  d_i = -cos(M_p, v_p,i) - alpha cos(M_theta, v_theta,i)
///                                      - beta [sgn(M_g) == sgn(v_g,i)]
///
/// with cos = 0 where either vector is (near) zero and sgn() three-valued with a dead band.
/// The change points minimise  sum_segments c + penalty * (number of segments), with every
/// segment at least min_segment steps long (the whole trajectory is one segment when
/// n < 2 * min_segment). The result is exact: cpd_exact() is the O(n^2) dynamic programme
/// with O(1) segment costs from prefix sums of unit step vectors; cpd_brute_force() is the
/// O(n^3) version that evaluates every d_i directly, kept as the reference for tests.

#include <array>
#include <cstdint>
#include <vector>

namespace gap::trainer {

/// One step vector [dp(3), dtheta(3), dg].
using Step7 = std::array<double, 7>;

/// Which per-step distance the segment cost uses.
enum class CpdCost : uint8_t {
  kGap = 0,     ///< the paper's d: position cosine + alpha * rotation cosine + beta * gripper sign
  kCosine = 1,  ///< CoTPC-style ablation: one cosine distance over all 7 dimensions (alpha, beta unused)
};

/// CPD parameters. Defaults: the paper's alpha and beta; penalty and min_segment are
/// this project's choices (the paper leaves them open), see docs/trainer.md.
struct CpdParams {
  double alpha = 1.0;         ///< weight of the rotation cosine
  double beta = 2e-3;         ///< weight of the gripper-sign agreement
  double penalty = 1.0;       ///< cost added per segment (> 0 stops single-step segments)
  int min_segment = 5;        ///< minimum segment length in steps (>= 1)
  /// Dead bands (per step at the 10 Hz tick, and for segment motions): a vector shorter
  /// than this has no direction (cosine 0), so sensor noise on a still axis is not fitted.
  double eps_position = 2e-4;  ///< [m] (2 mm/s at 10 Hz)
  double eps_rotation = 2e-3;  ///< [rad] (0.02 rad/s at 10 Hz)
  double eps_gripper = 1e-3;   ///< |dg| <= this counts as sgn 0
  CpdCost cost = CpdCost::kGap;
  /// Use the AVX-512 kernel (reciprocal square root + 2 Newton steps, ~1e-16 relative)
  /// when the CPU has it; false forces the portable loop (tests compare both).
  bool simd = true;
  /// Threads for cpd_exact on long inputs (n >= 2000): the candidates of a block of ends are
  /// split between two threads where what survives the bounds is worth a thread start
  /// (values > 2 act as 2). Results do not depend on it.
  int threads = 1;
  /// Skip tiles of candidate starts whose lower bound (see cpd.cpp) proves they cannot hold
  /// the minimum. Exact: the result is the same as without (tests compare); false evaluates
  /// every candidate (O(n^2) always).
  bool prune = true;
  /// With the AVX-512 kernel (kGap): a float32 pass (16 candidates per instruction) bounds
  /// each tile from below, with a worst-case rounding error bound, and only tiles that may
  /// hold the minimum are evaluated in double. Exact too (same result as false, tested);
  /// false: the double kernel only.
  bool float_filter = true;
};

/// Result of a CPD run.
struct CpdResult {
  std::vector<int> change_points;  ///< segment starts a (0 < a < n), ascending; step / state index
  double cost = 0.0;               ///< optimal total cost, penalty included
  int64_t candidates = 0;          ///< cpd_exact: (start, end) candidates evaluated in double (diagnostic)
  int64_t candidates_float = 0;    ///< cpd_exact: candidates bounded by the float32 filter (diagnostic)
};

/// Step vectors v_i = s_{i+1} - s_i of a state sequence s (each [p(3), theta(3), g]).
/// Orientation must already be continuous (ProprioTracker gives that).
std::vector<Step7> motion_steps(const std::vector<std::array<float, 7>>& states);

/// Cost c(a, b) of steps [a, b) evaluated directly from its definition (O(b - a)).
/// @pre 0 <= a < b <= steps.size()
double segment_cost_direct(const std::vector<Step7>& steps, int a, int b, const CpdParams& params);

/// The lower bound of c(a, b) that cpd_exact() prunes with, evaluated directly:
///   LB(a, b) = -|W_p| - |alpha| |W_theta| + min_s(-beta cnt_s)
/// with W the sums of the unit step vectors over [a, b) (0 for steps without direction) and
/// cnt_s the number of steps of gripper sign s in {+, 0, -} (kCosine: -|W| of the 7-d unit
/// vectors). It is the minimum of the segment's cost over every choice of direction and
/// sign, where c uses the segment motion's own, so LB(a, b) <= c(a, b), and a minimum of a
/// sum is at least the sum of minima, so LB(a, b) >= LB(a, t) + LB(t, b) for a <= t <= b.
/// @pre 0 <= a <= b <= steps.size()
double segment_lower_bound(const std::vector<Step7>& steps, int a, int b, const CpdParams& params);

/// Exact optimal segmentation in O(n^2) time, O(n) memory. Ties pick the earliest
/// previous change point. Throws std::invalid_argument on min_segment < 1 or a
/// non-finite input. With params.prune, tiles of 128 candidate starts are skipped where
/// min_{a in tile}(F[a] + LB(a, t1)) + LB(t1, b) (t1 the tile's end) exceeds the best
/// candidate of b found so far: by the two properties of LB no start in the tile can reach
/// or tie it, so the result is the one without pruning (same change points, same cost to
/// the bit). Typical motion (direction changes every few dozen steps) leaves a few hundred
/// candidates per end; motion built against the bound (gap-bench cpd's zigzag) prunes nothing.
/// With params.float_filter the remaining tiles are bounded in float32 first (see CpdParams):
/// again exact. Worst case O(n^2) either way.
CpdResult cpd_exact(const std::vector<Step7>& steps, const CpdParams& params);

/// The same optimum by an O(n^3) DP over segment_cost_direct(); for tests (n <= a few hundred).
CpdResult cpd_brute_force(const std::vector<Step7>& steps, const CpdParams& params);

/// Total cost of a given segmentation (change points as in CpdResult), with penalties.
double segmentation_cost(const std::vector<Step7>& steps, const std::vector<int>& change_points,
                         const CpdParams& params);

}  // namespace gap::trainer
