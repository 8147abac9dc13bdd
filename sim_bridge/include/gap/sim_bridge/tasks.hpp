#pragma once
/// @file tasks.hpp
/// The five manipulation tasks of gap-sim (re-creations of the paper's simulated tasks):
/// their scenes, time limits, reported bodies, expert phase names, and the placement
/// regions objects are drawn from. Pure data plus a deterministic sampler; no MuJoCo here.

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace gap::sim_bridge {

/// Where initial object placements are drawn from.
enum class Placement {
  kInDistribution,     ///< "id": the training region
  kOutOfDistribution,  ///< "ood": a ring around the training region, disjoint from it
};

/// Visual perturbations for out-of-distribution tests (rendering only; physics unchanged).
enum class Perturbation {
  kNone,         ///< ""
  kTableColor,   ///< "table-color"
  kObjectColor,  ///< "object-color"
  kLighting,     ///< "lighting": coloured light
};

/// Parses "id" / "ood"; nullopt on anything else.
std::optional<Placement> parse_placement(std::string_view text) noexcept;
/// "id" or "ood".
const char* placement_name(Placement placement) noexcept;
/// Parses "", "none", "table-color", "object-color", "lighting"; nullopt on anything else.
std::optional<Perturbation> parse_perturbation(std::string_view text) noexcept;
/// "", "table-color", "object-color" or "lighting".
const char* perturbation_name(Perturbation perturbation) noexcept;

/// An axis-aligned rectangle on the table (base frame) plus a yaw interval.
struct Region {
  double x_min = 0, x_max = 0, y_min = 0, y_max = 0;  ///< [m]
  double yaw_min = 0, yaw_max = 0;                    ///< [rad]
  /// True if (x, y) lies inside the rectangle (boundary included).
  bool contains(double x, double y) const noexcept {
    return x >= x_min && x <= x_max && y >= y_min && y <= y_max;
  }
};

/// A body whose pose is randomized at reset.
struct PlacedBody {
  std::string body;        ///< MJCF body name
  bool free = true;        ///< free joint (an object) or a fixed body moved in the model (a fixture)
  Region id;               ///< in-distribution region
  Region ood_outer;        ///< OOD samples lie inside this and outside `id`
};

/// One task.
struct TaskSpec {
  std::string name;                          ///< "pick_place", ...
  std::string scene_file;                    ///< MJCF file in the models directory
  double time_limit_s = 20.0;                ///< maximum episode duration
  std::vector<std::string> reported_bodies;  ///< SIM_TASK objects, in this order
  std::vector<std::string> object_bodies;    ///< bodies recoloured by Perturbation::kObjectColor
  std::vector<PlacedBody> placed;            ///< randomized at reset
  double min_separation = 0.1;               ///< [m] between placed bodies' origins
  std::vector<std::string> phases;           ///< the scripted expert's phases, in order
  /// [m] gap-collect's default execution noise for this task (ExpertConfig::dart_std):
  /// the largest measured to keep the scripted expert's success >= 95% (docs/sim_bridge.md).
  double dart_std = 0.01;
};

/// All tasks, in the order `gap-sim --list-tasks` prints them.
const std::vector<TaskSpec>& task_specs();
/// The task called `name`, or nullptr.
const TaskSpec* find_task(std::string_view name) noexcept;

/// Initial planar pose of one placed body.
struct PlanarPose {
  double x = 0, y = 0, yaw = 0;
};

/// Draws one placement for every entry of `task.placed` (same order) from `seed`:
/// deterministic across runs and machines (own generator, no std distributions), with
/// pairwise separation at least task.min_separation (rejection sampling).
std::vector<PlanarPose> sample_placement(const TaskSpec& task, uint64_t seed, Placement placement);

}  // namespace gap::sim_bridge
