#include "gap/trainer/plot.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "gap/common/plot.hpp"

namespace gap::trainer {
namespace {

constexpr plot::Color kGrey{190, 190, 190}, kRho{20, 90, 180}, kCpd{220, 40, 40}, kExpert{120, 210, 120};

// Key moments: start, the CPD indices (evenly thinned to fit `max_keys`), end.
std::vector<int> key_ticks(const std::vector<int>& cpd, int T, int max_keys) {
  std::vector<int> inner = cpd;
  while (static_cast<int>(inner.size()) > max_keys - 2) {
    std::vector<int> thin;
    for (size_t i = 0; i < inner.size(); i += 2) thin.push_back(inner[i]);
    inner = thin;
  }
  std::vector<int> keys = {0};
  keys.insert(keys.end(), inner.begin(), inner.end());
  if (T > 1) keys.push_back(T - 1);
  return keys;
}

}  // namespace

void plot_episode(const Dataset& ds, size_t e, const std::vector<float>& rho, const std::vector<int>& cpd,
                  const std::vector<int>& expert, const std::string& path, const std::string& title) {
  const auto& ep = ds.episodes().at(e);
  const int T = static_cast<int>(ep.length);
  const int W = 1280, ml = 60, mr = 30, thumb = 110;
  const size_t ncam = std::min<size_t>(ds.cameras().size(), 2);
  const int strip_top = 40, strip_h = static_cast<int>(ncam) * (thumb + 4) + 20;
  const int cell_top = strip_top + strip_h + 24, H = cell_top + 420;
  plot::Figure fig(W, H);

  char head[256];
  std::snprintf(head, sizeof head, "%s  |  task %s, episode %lld, seed %lld, %d ticks", title.c_str(), ep.task.c_str(),
                static_cast<long long>(ep.episode), static_cast<long long>(ep.seed), T);
  fig.text(head, ml, 24, 0.6);

  // rho over the episode; expert switches wide and pale underneath, CPD indices dashed on
  // top, so both stay visible where they coincide. The legend goes below the axis.
  plot::Panel p;
  p.x_label = "tick (10 Hz)";
  p.y_label = "rho";
  p.x_min = 0;
  p.x_max = std::max(1, T - 1);
  p.x_integer = true;
  p.y_min = 0;
  p.y_max = 1;
  p.y_ticks = {0, 0.25, 0.5, 0.75, 1};
  p.legend = plot::LegendAt::below;
  for (int x : expert) p.vlines.push_back({static_cast<double>(x), kExpert, 7, false, "expert phase switch"});
  if (expert.empty()) p.vlines.push_back({NAN, kExpert, 7, false, "expert phase switch (none)"});
  for (int x : cpd) p.vlines.push_back({static_cast<double>(x), kCpd, 2, true, "CPD index"});
  plot::Series r;
  r.name = "rho (transition probability)";
  r.color = kRho;
  r.y.assign(rho.begin(), rho.end());
  p.series = {r};
  const plot::PanelLayout lay = fig.draw(p, {0, cell_top, W, H - cell_top});
  const plot::Mapping& m = lay.mapping;

  // Thumbnails of the key moments laid out evenly, each linked to its tick on the time axis.
  const std::vector<int> keys = key_ticks(cpd, T, (W - ml - mr) / (thumb + 8));
  const int slots = static_cast<int>(keys.size());
  const int slot_w = (W - ml - mr) / std::max(1, slots);
  for (int k = 0; k < slots; ++k) {
    const int tick = keys[static_cast<size_t>(k)];
    const int x0 = ml + k * slot_w + (slot_w - thumb) / 2;
    for (size_t c = 0; c < ncam; ++c) {
      const auto& cam = ds.cameras()[c];
      const size_t bytes = static_cast<size_t>(cam.width) * static_cast<size_t>(cam.height) * 3;
      const int y0 = strip_top + static_cast<int>(c) * (thumb + 4);
      fig.image_rgb(ds.images(c) + static_cast<size_t>(ep.start + tick) * bytes, cam.width, cam.height, x0, y0, thumb,
                    thumb, tick == 0 || tick == T - 1 ? kGrey : kCpd);
      if (k == 0) fig.text(cam.name, 4, y0 + thumb / 2, 0.4);
    }
    fig.text("t=" + std::to_string(tick), x0, strip_top + static_cast<int>(ncam) * (thumb + 4) + 12, 0.4);
    fig.line(x0 + thumb / 2, strip_top + strip_h, m.px(tick), lay.plot.y, kGrey);
  }

  fig.save_png(path);
}

}  // namespace gap::trainer
