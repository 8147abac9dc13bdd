// Loss and gradient-norm curves as a PNG (gap::plot; torch-free).
#include <string>
#include <vector>

#include "gap/common/plot.hpp"
#include "gap/trainer_policy/train.hpp"

namespace gap::trainer_policy {

void write_curves_png(const std::vector<EpochRecord>& records, const std::string& path) {
  // Values <= 0 are "absent" (-1 where a phase group is empty): the log axes skip them.
  auto series = [](const char* name, plot::Color c) {
    plot::Series s;
    s.name = name;
    s.color = c;
    s.markers = true;
    return s;
  };
  plot::Series tl = series("train loss", {0, 80, 200}), vl = series("val loss", {255, 120, 0});
  plot::Series vh = series("vision rho>0.5", {0, 160, 0}), vlo = series("vision rho<=0.5", {120, 220, 120});
  plot::Series ph = series("proprio rho>0.5", {220, 0, 0}), plo = series("proprio rho<=0.5", {255, 140, 140});
  plot::Series avh = vh, avlo = vlo, aph = ph, aplo = plo;  // the same four for the Adam update
  for (const auto& r : records) {
    for (plot::Series* s : {&tl, &vl, &vh, &vlo, &ph, &plo, &avh, &avlo, &aph, &aplo})
      s->x.push_back(static_cast<double>(s->x.size() + 1));  // epochs count from 1
    tl.y.push_back(r.train_loss);
    vl.y.push_back(r.val_loss);
    vh.y.push_back(r.grad_vision_hi);
    vlo.y.push_back(r.grad_vision_lo);
    ph.y.push_back(r.grad_proprio_hi);
    plo.y.push_back(r.grad_proprio_lo);
    avh.y.push_back(r.adam_vision_hi);
    avlo.y.push_back(r.adam_vision_lo);
    aph.y.push_back(r.adam_proprio_hi);
    aplo.y.push_back(r.adam_proprio_lo);
  }
  plot::Panel loss, grads, updates;
  loss.title = "BC loss (log)";
  grads.title = "gradient norm per chunk and phase (log)";
  updates.title = "part of the Adam step due to each group (log)";
  for (plot::Panel* p : {&loss, &grads, &updates}) {
    p->x_label = "epoch";
    p->x_integer = true;
    p->log_y = true;
    p->legend = plot::LegendAt::below;  // under the axis: the curves stay uncovered
  }
  loss.series = {tl, vl};
  grads.series = {vh, vlo, ph, plo};
  updates.series = {avh, avlo, aph, aplo};
  plot::Figure fig(1440, 420);
  fig.draw(loss, {0, 0, 480, 420});
  fig.draw(grads, {480, 0, 480, 420});
  fig.draw(updates, {960, 0, 480, 420});
  fig.save_png(path);
}

}  // namespace gap::trainer_policy
