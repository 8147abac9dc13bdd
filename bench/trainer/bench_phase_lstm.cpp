// gap-bench phase_lstm: training time of the phase LSTM on 100 episodes x 200 steps with
// 2 torch threads (default options: hidden 64, 2 layers), against a 60 s budget.
// Optional argument: number of epochs (default 0: from LstmTrainOptions::steps).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdlib>
#include <ctime>
#include <iostream>
#include <random>

#include "gap/common/app.hpp"
#include "gap/trainer/cpd.hpp"
#include "gap/trainer/phase_lstm.hpp"

using namespace gap::trainer;

namespace {

// 100 episodes of 200 steps: a new random velocity every 15-45 steps, with noise; labelled by
// the exact CPD, as gap-train phases labels them.
std::vector<PhaseSequence> synthetic_sequences() {
  std::mt19937 rng(11);
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_int_distribution<int> seglen(15, 45);
  std::vector<PhaseSequence> seqs;
  for (int e = 0; e < 100; ++e) {
    PhaseSequence s;
    double p[3] = {0, 0, 0}, v[3] = {0, 0, 0};
    int next = 0;
    for (int t = 0; t < 200; ++t) {
      if (t == next) {
        for (auto& c : v) c = 0.005 * g(rng);
        next += seglen(rng);
      }
      s.states.push_back({float(p[0]), float(p[1]), float(p[2]), 0, 0, 0, 1});
      for (int d = 0; d < 3; ++d) p[d] += v[d] + 0.0003 * g(rng);
    }
    s.change_points = cpd_exact(motion_steps(s.states), CpdParams{}).change_points;
    seqs.push_back(std::move(s));
  }
  return seqs;
}

int run_bench(int epochs) {
  const std::vector<PhaseSequence> seqs = synthetic_sequences();
  NormStats st;
  st.mean.assign(7, 0.0f);
  st.std.assign(7, 0.005f);
  LstmTrainOptions o;
  o.threads = 2;
  if (epochs > 0) o.epochs = epochs;
  LstmTrainLog log;
  const std::clock_t c0 = std::clock();
  train_phase_lstm(seqs, st, o, &log);
  nlohmann::json j = {{"bench", "phase_lstm"},
                      {"episodes", 100},
                      {"steps", 200},
                      {"threads", o.threads},
                      {"hidden", o.hidden},
                      {"layers", o.layers},
                      {"epochs", log.loss.size()},
                      {"steps", o.steps},
                      {"window", o.window},
                      {"train_s", log.seconds},
                      {"s_per_epoch", log.seconds / std::max<double>(1.0, static_cast<double>(log.loss.size()))},
                      {"cpu_s", static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC},
                      {"limit_s", 60.0},
                      {"ok", log.seconds <= 60.0},
                      {"final_loss", log.loss.empty() ? 0.0 : log.loss.back()}};
  std::cout << j.dump() << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-bench phase_lstm: training time and accuracy of the rho LSTM on 100 synthetic episodes (JSON on stdout)", "gap-bench phase_lstm"};
  int epochs = 0;
  app.add_option("epochs", epochs, "training epochs (0: the trainer's default)")->capture_default_str()->check(CLI::Range(0, 100000));
  return gap::run_main(app, argc, argv, [&] { return run_bench(epochs); });
}
