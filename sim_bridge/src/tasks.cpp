#include "gap/sim_bridge/tasks.hpp"

#include <cmath>
#include <stdexcept>

namespace gap::sim_bridge {

std::optional<Placement> parse_placement(std::string_view text) noexcept {
  if (text == "id") return Placement::kInDistribution;
  if (text == "ood") return Placement::kOutOfDistribution;
  return std::nullopt;
}

const char* placement_name(Placement placement) noexcept {
  return placement == Placement::kInDistribution ? "id" : "ood";
}

std::optional<Perturbation> parse_perturbation(std::string_view text) noexcept {
  if (text.empty() || text == "none") return Perturbation::kNone;
  if (text == "table-color") return Perturbation::kTableColor;
  if (text == "object-color") return Perturbation::kObjectColor;
  if (text == "lighting") return Perturbation::kLighting;
  return std::nullopt;
}

const char* perturbation_name(Perturbation perturbation) noexcept {
  switch (perturbation) {
    case Perturbation::kTableColor: return "table-color";
    case Perturbation::kObjectColor: return "object-color";
    case Perturbation::kLighting: return "lighting";
    case Perturbation::kNone: break;
  }
  return "";
}

namespace {

// Regions keep every grasp point within ~0.55 m of the base axis: the arm reaches ~0.60 m
// with the tool vertical at table height (wrist centre 0.20 m above the tool centre point).
constexpr double kDeg = M_PI / 180.0;

Region box(double x0, double x1, double y0, double y1, double yaw0 = 0, double yaw1 = 0) {
  Region r;
  r.x_min = x0; r.x_max = x1; r.y_min = y0; r.y_max = y1; r.yaw_min = yaw0; r.yaw_max = yaw1;
  return r;
}

std::vector<TaskSpec> make_tasks() {
  std::vector<TaskSpec> t;
  // The two halves of the table: objects start at y < 0, targets lie at y > 0.
  const Region near_id = box(0.33, 0.43, -0.20, -0.07);
  const Region near_ood = box(0.27, 0.48, -0.26, -0.02);
  const Region far_id = box(0.33, 0.43, 0.07, 0.20);
  const Region far_ood = box(0.27, 0.48, 0.02, 0.26);
  {
    TaskSpec s;
    s.name = "pick_place";
    s.scene_file = "scene_pick_place.xml";
    s.time_limit_s = 20.0;
    s.reported_bodies = {"cylinder", "target"};
    s.object_bodies = {"cylinder"};
    s.placed = {{"cylinder", true, near_id, near_ood}, {"target", false, far_id, far_ood}};
    s.phases = {"locate", "approach", "grasp", "transport", "place"};
    t.push_back(s);
  }
  {
    TaskSpec s;
    s.name = "assembly";
    s.scene_file = "scene_assembly.xml";
    s.time_limit_s = 20.0;
    s.reported_bodies = {"nut", "peg"};
    s.object_bodies = {"nut"};
    s.placed = {{"nut", true, box(0.38, 0.46, -0.20, -0.08), box(0.32, 0.50, -0.26, -0.03)},
                {"peg", false, box(0.36, 0.44, 0.08, 0.20), box(0.30, 0.48, 0.03, 0.26)}};
    s.phases = {"locate", "approach", "grasp", "transport", "insert"};
    s.dart_std = 0.005;  // 1 cm gave 94% expert success over 50 seeds (docs/sim_bridge.md)
    t.push_back(s);
  }
  {
    TaskSpec s;
    s.name = "push_wall";
    s.scene_file = "scene_push_wall.xml";
    s.time_limit_s = 20.0;
    s.reported_bodies = {"puck", "wall", "target"};
    s.object_bodies = {"puck"};
    // The target is fixed (and invisible); only the puck moves.
    // OOD stays 6 cm from the wall: the open fingers (+-5 cm) must not land on it.
    s.placed = {{"puck", true, box(0.34, 0.46, -0.20, -0.09), box(0.28, 0.50, -0.26, -0.06)}};
    s.phases = {"locate", "approach", "grasp", "push", "place"};
    t.push_back(s);
  }
  {
    TaskSpec s;
    s.name = "stack";
    s.scene_file = "scene_stack.xml";
    s.time_limit_s = 20.0;
    s.reported_bodies = {"red_cube", "green_cube"};
    s.object_bodies = {"red_cube", "green_cube"};
    s.placed = {{"red_cube", true, near_id, near_ood}, {"green_cube", true, far_id, far_ood}};
    s.phases = {"locate", "approach", "grasp", "transport", "place"};
    t.push_back(s);
  }
  {
    TaskSpec s;
    s.name = "threading";
    s.scene_file = "scene_threading.xml";
    s.time_limit_s = 25.0;
    s.reported_bodies = {"pin", "hole"};
    s.object_bodies = {"pin"};
    s.placed = {
        {"pin", true, box(0.34, 0.44, -0.20, -0.08, -35 * kDeg, 35 * kDeg),
         box(0.28, 0.48, -0.26, -0.03, -70 * kDeg, 70 * kDeg)},
        {"hole", false, box(0.36, 0.44, 0.09, 0.19, -20 * kDeg, 20 * kDeg),
         box(0.30, 0.48, 0.04, 0.25, -40 * kDeg, 40 * kDeg)}};
    s.phases = {"locate", "approach", "grasp", "transport", "insert"};
    t.push_back(s);
  }
  return t;
}

// splitmix64: a tiny generator whose output is fixed by its definition (std distributions
// are implementation-defined, so placements would differ between standard libraries).
struct SplitMix64 {
  uint64_t state;
  uint64_t next() noexcept {
    uint64_t z = (state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double uniform(double lo, double hi) noexcept {
    const double u = static_cast<double>(next() >> 11) * (1.0 / 9007199254740992.0);
    return lo + (hi - lo) * u;
  }
};

PlanarPose draw(const PlacedBody& body, Placement placement, SplitMix64& rng) {
  PlanarPose p;
  if (placement == Placement::kInDistribution) {
    const Region& r = body.id;
    p.x = rng.uniform(r.x_min, r.x_max);
    p.y = rng.uniform(r.y_min, r.y_max);
    p.yaw = rng.uniform(r.yaw_min, r.yaw_max);
    return p;
  }
  const Region& r = body.ood_outer;
  for (int i = 0; i < 10000; ++i) {  // the ring is at least ~30% of the outer box
    p.x = rng.uniform(r.x_min, r.x_max);
    p.y = rng.uniform(r.y_min, r.y_max);
    if (!body.id.contains(p.x, p.y)) break;
  }
  p.yaw = rng.uniform(r.yaw_min, r.yaw_max);
  return p;
}

}  // namespace

const std::vector<TaskSpec>& task_specs() {
  static const std::vector<TaskSpec> tasks = make_tasks();
  return tasks;
}

const TaskSpec* find_task(std::string_view name) noexcept {
  for (const auto& t : task_specs()) {
    if (t.name == name) return &t;
  }
  return nullptr;
}

std::vector<PlanarPose> sample_placement(const TaskSpec& task, uint64_t seed, Placement placement) {
  SplitMix64 rng{seed * 0x2545F4914F6CDD1Dull + 0x1234567ull};
  std::vector<PlanarPose> poses(task.placed.size());
  for (int attempt = 0; attempt < 1000; ++attempt) {
    for (size_t i = 0; i < poses.size(); ++i) poses[i] = draw(task.placed[i], placement, rng);
    bool separated = true;
    for (size_t i = 0; i < poses.size() && separated; ++i) {
      for (size_t j = i + 1; j < poses.size(); ++j) {
        if (std::hypot(poses[i].x - poses[j].x, poses[i].y - poses[j].y) < task.min_separation) {
          separated = false;
          break;
        }
      }
    }
    if (separated) return poses;
  }
  throw std::logic_error("sample_placement: task " + task.name + " cannot separate its objects");
}

}  // namespace gap::sim_bridge
