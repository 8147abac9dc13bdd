#pragma once
/// @file live_eval.hpp
/// gap-eval --live: rollouts with the real processes instead of the in-process lockstep
/// harness. For each policy a launch file is generated (gap-sim in real time, gap-servo, and
/// gap-infer with the checkpoint, or gap-expert) on a private udpm:// URL (a free port,
/// ttl=0) and started with gap-launch, the same supervisor users run; the episodes are driven
/// through SIM_CONTROL / SIM_TASK / EPISODE (gap::sim_bridge::LiveEpisodes, shared with gap-collect
/// --live); success is the simulator's success predicate as reported in SIM_TASK (10 Hz);
/// the stack is stopped (SIGINT to gap-launch, which stops its children in reverse order)
/// before the next policy. Real time: results are not deterministic.
/// With $GAP_AUTH set (docs/auth.md), the generated launch file carries the same policy as
/// an [auth] table: each process signs as its name there (sim, servo, infer, expert) and
/// gap-eval's SIM_CONTROL as $GAP_AUTH_SENDER.

#include <functional>
#include <string>
#include <vector>

#include "gap/inference/eval_report.hpp"
#include "gap/inference/evaluator.hpp"

namespace gap::inference {

struct LiveOptions {
  std::string bin_dir;             ///< gap-launch and the gap-* processes; "" = this executable's directory
  std::string config_dir = "config";  ///< sim.toml, servo.toml, infer.toml, expert.toml (each used if present)
  std::string work_dir;            ///< generated launch files and logs (created)
  std::string lcm_url;             ///< "" = udpm://239.255.76.67:<free port>?ttl=0 per stack
  /// --set overrides for the processes, routed by key prefix: sim.*, drive.*, camera.* ->
  /// gap-sim; servo.* -> gap-servo; infer.* -> gap-infer; expert.* -> gap-expert.
  std::vector<std::string> overrides;
  double ready_timeout_s = 120.0;  ///< wall clock for the stack to come up
  double stop_timeout_s = 3.0;     ///< gap-launch's per-step escalation on shutdown
};

/// What one stack left behind, for reporting and tests.
struct LiveStack {
  std::string launch_file;
  std::string log_file;            ///< gap-launch's output (every child's lines, prefixed)
  std::string lcm_url;
  int launch_exit = -1;            ///< gap-launch's exit status (0: stopped cleanly)
};

/// Runs `plan` with the checkpoint `checkpoint` ("expert" for gap-expert) under `label`.
/// Placement seeds as in the lockstep evaluator (seed_base + 1000 s + e). `on_rollout` sees
/// each result as it finishes; `stack` (may be null) receives what was started.
/// @throws std::runtime_error when a process cannot be found or started, the stack does not
///         come up, a process of it dies, or gap-sim stops answering; the stack is stopped first.
std::vector<RolloutResult> run_live(const std::string& label, const std::string& checkpoint, const EvalPlan& plan,
                                    const LiveOptions& options,
                                    const std::function<void(const RolloutResult&)>& on_rollout = {},
                                    LiveStack* stack = nullptr);

/// A UDP port that nothing is bound to right now (the kernel's choice).
int free_udp_port();

}  // namespace gap::inference
