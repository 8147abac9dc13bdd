// gap-train-policy: behaviour cloning of the vision-proprioception policy (docs/policy.md).
// `gap-train policy ...` forwards here.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <exception>
#include <string>

#include "gap/trainer_policy/train.hpp"

int main(int argc, char** argv) {
  using namespace gap::trainer_policy;
  CLI::App app{"Train a vision-proprioception policy (methods vision|concat|gap|mask|aux)"};
  TrainOptions o;
  std::string method = "gap", fusion = "concat", preset = "cpu-small", frame = "relative";
  std::string formula = "linear", apply = "grad", reduce = "sample";
  double mask_prob = -1, aux_weight = -1;
  bool no_progress = false;
  app.add_option("--data", o.data, "dataset directory (gap-train dataset)")->required();
  app.add_option("--method", method, "vision | concat | gap | mask | aux")->capture_default_str();
  app.add_option("--fusion", fusion, "concat | sum | film")->capture_default_str();
  app.add_option("--preset", preset, "paper | cpu-small")->capture_default_str();
  app.add_option("--out", o.out, "checkpoint file (also OUT.jsonl, OUT.png)")->required();
  app.add_option("--epochs", o.epochs, "epochs")->capture_default_str();
  app.add_option("--batch", o.batch, "global batch size")->capture_default_str();
  app.add_option("--lr", o.lr, "Adam learning rate")->capture_default_str();
  app.add_option("--weight-decay", o.weight_decay, "Adam weight decay")->capture_default_str();
  app.add_option("--seed", o.seed, "seed (weights, shuffle, augmentation, mask)")->capture_default_str();
  app.add_option("--device", o.device, "cpu | cuda[:N]")->capture_default_str();
  app.add_flag("--resume", o.resume, "continue from OUT if it exists (bit-for-bit)");
  app.add_option("--world-size", o.world_size, "data-parallel ranks")->capture_default_str();
  app.add_option("--rank", o.rank, "this process's rank")->capture_default_str();
  app.add_option("--master", o.master, "rendezvous ADDR:PORT (TCPStore, served by rank 0)")->capture_default_str();
  app.add_option("--threads", o.threads, "intra-op threads (0: cores / local ranks)")->capture_default_str();
  app.add_option("--loader-threads", o.loader_threads, "background batch workers")->capture_default_str();
  app.add_option("--augment-shift", o.augment_shift, "random shift in network-input pixels (0: off; -1: 4 px per 96 px of input)")->capture_default_str();
  app.add_option("--action-frame", frame, "relative (position) | relative_pose (position and orientation) | absolute")->capture_default_str();
  app.add_option("--mask-prob", mask_prob, "method mask: drop probability (default 0.3)");
  app.add_option("--aux-weight", aux_weight, "method aux: weight of the auxiliary loss (default 0.1)");
  app.add_option("--gap-lambda", o.gap.lambda, "GAP lambda")->capture_default_str();
  app.add_option("--gap-fraction", o.gap.active_fraction, "fraction of training with GAP active")->capture_default_str();
  app.add_option("--gap-formula", formula, "eq5: lambda(1-rho) | linear: 1-lambda rho")->capture_default_str();
  app.add_option("--gap-apply", apply, "grad | lr | both")->capture_default_str();
  app.add_option("--gap-reduce", reduce, "sample | batch")->capture_default_str();
  app.add_option("--max-steps-per-epoch", o.max_steps_per_epoch, "cap on steps per epoch (0: all)")->capture_default_str();
  app.add_option("--stop-after", o.stop_after_epochs, "stop after this many epochs (checkpoint kept; --resume continues)");
  app.add_option("--phase-model", o.phase_model, "phase model file to store in the checkpoint");
  app.add_flag("--no-progress", no_progress, "no progress bar");
  int image_size = 0;
  app.add_option("--image-size", image_size, "network input side [px] (0: the preset's; cpu-small 32, paper 96)")
      ->check(CLI::Range(0, 512));
  CLI11_PARSE(app, argc, argv);
  try {
    o.model = preset_config(preset);
    o.model.method = parse_method(method);
    o.model.fusion = parse_fusion(fusion);
    o.model.action_frame = parse_action_frame(frame);
    if (image_size > 0) {
      if (image_size < 8) throw std::invalid_argument("--image-size must be 0 or at least 8");
      o.model.image_height = o.model.image_width = image_size;
    }
    if (mask_prob >= 0) o.model.mask_prob = mask_prob;
    if (aux_weight >= 0) o.model.aux_weight = aux_weight;
    o.gap.formula = parse_gap_formula(formula);
    o.gap.apply = parse_gap_apply(apply);
    o.gap.reduce = parse_gap_reduce(reduce);
    o.progress = !no_progress;
    const TrainSummary s = train_policy(o);
    if (o.rank == 0) {
      std::printf("{\"epochs_done\":%d,\"steps\":%lld,\"seconds\":%.3f,\"samples_per_s\":%.2f,\"final\":%s}\n",
                  s.epochs_done, static_cast<long long>(s.steps), s.seconds, s.samples_per_s,
                  s.records.empty() ? "null" : to_json(s.records.back()).c_str());
    }
    return 0;
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "gap-train-policy: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gap-train-policy: %s\n", e.what());
    return 1;
  }
}
