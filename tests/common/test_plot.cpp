// gap::plot: where data lands in pixels, tick values and labels, a layout whose labels never
// overlap and whose legend stays outside the data, and a clear error for an unwritable file.
#include <catch2/catch.hpp>

#include <filesystem>
#include <random>
#include <set>

#include "gap/common/plot.hpp"

using namespace gap::plot;

namespace {

// Every check a reader's eye makes, on one layout.
void check_readable(const PanelLayout& L, const Panel& p) {
  INFO("cell " << L.cell.x << "," << L.cell.y << " " << L.cell.w << "x" << L.cell.h << ", plot " << L.plot.x << ","
               << L.plot.y << " " << L.plot.w << "x" << L.plot.h);
  CHECK(L.cell.contains(L.plot));
  // No two labels (title, axis labels, tick labels, legend texts) share a pixel, and none
  // covers the plot area.
  std::vector<Label> all = L.labels;
  for (const auto& e : L.entries) all.push_back(e.label);
  for (size_t i = 0; i < all.size(); ++i) {
    INFO("label '" << all[i].text << "' at " << all[i].box.x << "," << all[i].box.y << " " << all[i].box.w << "x"
                   << all[i].box.h);
    CHECK(L.cell.contains(all[i].box));
    CHECK_FALSE(all[i].box.overlaps(L.plot));
    for (size_t j = i + 1; j < all.size(); ++j) {
      INFO("and '" << all[j].text << "' at " << all[j].box.x << "," << all[j].box.y << " " << all[j].box.w << "x"
                   << all[j].box.h);
      CHECK_FALSE(all[i].box.overlaps(all[j].box));
    }
  }
  // Ticks are on the plot area, in order; each axis reads with at least two labelled ticks.
  int x_labelled = 0, y_labelled = 0;
  for (size_t i = 0; i < L.x_ticks.size(); ++i) {
    CHECK(L.x_ticks[i].px >= L.plot.x);
    CHECK(L.x_ticks[i].px < L.plot.right());
    if (i > 0) CHECK(L.x_ticks[i].px > L.x_ticks[i - 1].px);
  }
  for (size_t i = 0; i < L.y_ticks.size(); ++i) {
    CHECK(L.y_ticks[i].px >= L.plot.y);
    CHECK(L.y_ticks[i].px < L.plot.bottom());
    if (i > 0) CHECK(L.y_ticks[i].px < L.y_ticks[i - 1].px);  // values rise, pixels go up
  }
  for (const auto& l : L.labels) {
    // An x tick label sits under the plot, spanning its tick; a y tick label left of it, level with its tick.
    if (l.box.y >= L.plot.bottom() && l.box.right() > L.plot.x)
      for (const auto& t : L.x_ticks)
        if (l.box.x <= t.px && t.px <= l.box.right() && l.box.y < L.plot.bottom() + 30) ++x_labelled;
    if (l.box.right() <= L.plot.x)
      for (const auto& t : L.y_ticks)
        if (l.box.y <= t.px && t.px <= l.box.bottom()) ++y_labelled;
  }
  CHECK(x_labelled >= 2);
  CHECK(y_labelled >= 2);
  // The legend is outside the plot area, inside the cell, and holds its entries.
  bool named = false;
  for (const auto& s : p.series) named = named || !s.name.empty();
  if (named && p.legend != LegendAt::none) {
    REQUIRE_FALSE(L.legend.empty());
    CHECK_FALSE(L.legend.overlaps(L.plot));
    CHECK(L.cell.contains(L.legend));
    for (const auto& e : L.entries) {
      CHECK(L.legend.contains(e.swatch));
      CHECK(L.legend.contains(e.label.box));
    }
  }
}

Panel loss_panel(double lo, double hi, int epochs, LegendAt where) {
  Panel p;
  p.title = "BC loss (log)";
  p.x_label = "epoch";
  p.x_integer = true;
  p.log_y = true;
  p.legend = where;
  Series a, b;
  a.name = "train loss";
  b.name = "val loss";
  a.markers = b.markers = true;
  a.color = {0, 80, 200};
  b.color = {255, 120, 0};
  for (int e = 1; e <= epochs; ++e) {
    const double t = epochs > 1 ? (e - 1.0) / (epochs - 1.0) : 0.0;
    a.x.push_back(e);
    b.x.push_back(e);
    a.y.push_back(hi * std::pow(lo / hi, t));
    b.y.push_back(1.3 * hi * std::pow(lo / hi, t));
  }
  p.series = {a, b};
  return p;
}

}  // namespace

TEST_CASE("plot: the mapping puts the data range on the panel's pixels and log axes by decade") {
  Figure fig(400, 300);
  Panel p;
  p.x_min = 0;
  p.x_max = 10;
  p.y_min = 0;
  p.y_max = 1;
  Series s;
  s.y = {0.0, 0.5, 1.0};
  s.x = {0.0, 5.0, 10.0};
  p.series = {s};
  const Mapping m = fig.draw(p, {0, 0, 400, 300}).mapping;
  CHECK(m.px(0) == m.left);
  CHECK(m.px(10) == m.left + m.width - 1);
  CHECK(std::abs(m.px(5) - (m.left + (m.width - 1) / 2)) <= 1);
  CHECK(m.py(1) == m.top);
  CHECK(m.py(0) == m.top + m.height - 1);
  CHECK(m.py(2) == m.top);  // clamped to the panel
  CHECK(m.py(-1) == m.top + m.height - 1);

  Panel lg;
  lg.log_y = true;
  lg.y_min = 1e-3;
  lg.y_max = 1e1;
  Series l;
  l.y = {1e-3, -1.0, NAN, 1e1};  // -1 and NaN: gaps on a log axis, not errors
  lg.series = {l};
  const Mapping ml = fig.draw(lg, {0, 0, 400, 300}).mapping;
  CHECK(ml.py(1e1) == ml.top);
  CHECK(ml.py(1e-3) == ml.top + ml.height - 1);
  CHECK(std::abs(ml.py(1e-1) - (ml.top + (ml.height - 1) / 2)) <= 1);  // the middle decade in the middle
}

TEST_CASE("plot: ticks at 1-2-5 steps inside the range and labels with the decimals the step needs") {
  CHECK(nice_ticks(0, 1, 6) == std::vector<double>{0, 0.2, 0.4, 0.6, 0.8, 1});
  const auto t = nice_ticks(0.13, 0.87, 5);
  REQUIRE(t.size() >= 3);
  CHECK(t.front() >= 0.13);
  CHECK(t.back() <= 0.87);
  for (size_t i = 2; i < t.size(); ++i) CHECK(t[i] - t[i - 1] == Approx(t[1] - t[0]));
  // Integer axes (epochs): whole steps even for a short range, never more than asked.
  for (int n : {1, 2, 3, 7, 30, 97, 1000}) {
    const auto e = nice_ticks(1, n, 8, true);
    INFO(n);
    CHECK(e.size() <= 8);
    for (double v : e) CHECK(v == std::round(v));
    if (n >= 2) CHECK(e.size() >= 2);
  }
  CHECK(nice_ticks(-3, 3, 7) == std::vector<double>{-3, -2, -1, 0, 1, 2, 3});
  CHECK(tick_text(0.25, 0.25) == "0.25");
  CHECK(tick_text(10, 5) == "10");
  CHECK(tick_text(0.6000000000000001, 0.2) == "0.6");
  CHECK(tick_text(nice_ticks(-1, 1, 3)[1], 1) == "0");  // never "-0"

  // Log axes: decades; with few decades, 2 and 5 between; a narrow range still gets ticks.
  const auto loss = log_ticks(0.00644, 0.359, 8);
  CHECK(loss == std::vector<double>{0.01, 0.02, 0.05, 0.1, 0.2});
  const auto wide = log_ticks(1e-7, 1e3, 6);
  CHECK(wide.size() <= 6);
  CHECK(wide.size() >= 3);
  const auto narrow = log_ticks(0.31, 0.45, 5);
  CHECK(narrow.size() >= 2);
  for (double v : narrow) CHECK((v >= 0.31 && v <= 0.45));
}

TEST_CASE("plot: loss curves' layout reads at every size (no overlapping labels and the legend off the data)") {
  // The figure gap-train policy writes (three 480 x 420 panels), and panels from small to wide,
  // over loss ranges from a fraction of a decade to many decades.
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> lo_exp(-6, -0.5), span(0.05, 5);
  int cases = 0;
  for (LegendAt where : {LegendAt::below, LegendAt::right})
    for (const Box cell : {Box{0, 0, 480, 420}, Box{480, 0, 480, 420}, Box{0, 0, 320, 260}, Box{10, 20, 900, 500}})
      for (int k = 0; k < 8; ++k) {
        const double lo = std::pow(10.0, lo_exp(rng)), hi = lo * std::pow(10.0, span(rng));
        const int epochs = 1 + static_cast<int>(rng() % 200);
        const Panel p = loss_panel(lo, hi, epochs, where);
        INFO("range " << lo << " .. " << hi << ", " << epochs << " epochs, legend "
                      << (where == LegendAt::below ? "below" : "right"));
        check_readable(layout_panel(p, cell), p);
        ++cases;
      }
  CHECK(cases == 64);
}

TEST_CASE("plot: crowded given ticks are thinned and categorical two-line names stay apart") {
  // gap-eval intervention passes every window start as a tick: labels that would collide go.
  Panel p;
  p.title = "intervention";
  p.x_label = "window start (policy step)";
  p.y_ticks = {0, 25, 50, 75, 100};
  p.y_min = 0;
  p.y_max = 100;
  p.hlines.push_back({40, {200, 0, 0}, 1, false, "base alone"});
  Series s;
  s.name = "switched for the window";
  for (int w = 0; w <= 400; w += 2) {
    p.x_ticks.push_back(w);
    s.x.push_back(w);
    s.y.push_back(50 + 40 * std::sin(w / 30.0));
  }
  p.series = {s};
  const PanelLayout L = layout_panel(p, {0, 0, 640, 400});
  check_readable(L, p);
  CHECK(L.x_ticks.size() == p.x_ticks.size());  // every tick mark stays
  int x_labels = 0;
  for (const auto& l : L.labels)
    if (l.box.y > L.plot.bottom() && l.text.find_first_not_of("0123456789") == std::string::npos) ++x_labels;
  CHECK(x_labels >= 4);
  CHECK(x_labels < static_cast<int>(p.x_ticks.size()));
  // The reference line's label is a legend entry, once.
  int base = 0;
  for (const auto& e : L.entries) base += e.label.text == "base alone";
  CHECK(base == 1);

  // gap-study's table: a task / setting name per column, on two lines.
  Panel q;
  q.title = "main-pick_place: success %, mean +- std over seeds";
  q.y_label = "success %";
  q.x_min = -0.5;
  q.x_max = 3.5;
  q.y_min = 0;
  q.y_max = 105;
  q.y_ticks = {0, 20, 40, 60, 80, 100};
  for (int c = 0; c < 4; ++c) {
    q.x_ticks.push_back(c);
    q.x_tick_names.push_back(std::string(c < 2 ? "pick_place" : "stack_blocks") + "\n" + (c % 2 ? "ood" : "id"));
  }
  for (const char* m : {"vision", "concat", "gap", "gap-eq5"}) {
    Series one;
    one.name = m;
    one.x = {1.0};
    one.y = {90.0};
    one.markers = true;
    q.series.push_back(one);
  }
  const PanelLayout Q = layout_panel(q, {0, 0, 780, 520});
  check_readable(Q, q);
  std::set<std::string> names;
  for (const auto& l : Q.labels) names.insert(l.text);
  for (const auto& n : q.x_tick_names) CHECK(names.count(n) == 1);  // none thinned away
  CHECK(Q.legend.x >= Q.plot.right());                               // to the right of the data
}

TEST_CASE("plot: the drawn figure follows its layout (legend pixels outside the plot area and white beyond the cell)") {
  Figure fig(700, 300);
  const Panel p = loss_panel(0.0064, 0.36, 30, LegendAt::right);
  const PanelLayout L = fig.draw(p, {0, 0, 480, 300});
  REQUIRE_FALSE(L.legend.empty());
  // The first entry's swatch is the train loss colour, drawn in the legend, not over the curves.
  const auto& e = L.entries.front();
  const Color c = fig.at(e.swatch.x + e.swatch.w / 2, e.swatch.y + 1);
  CHECK(c.b > c.r);
  CHECK(e.swatch.x >= L.plot.right());
  // Every label left ink inside its box.
  for (const auto& l : L.labels) {
    INFO(l.text);
    bool ink = false;
    for (int y = l.box.y; y < l.box.bottom() && !ink; ++y)
      for (int x = l.box.x; x < l.box.right() && !ink; ++x) {
        const Color k = fig.at(x, y);
        ink = k.r < 200 && k.g < 200 && k.b < 200;
      }
    CHECK(ink);
  }
  // Nothing beyond the cell.
  for (int y = 0; y < 300; y += 3)
    for (int x = 482; x < 700; x += 3) {
      const Color k = fig.at(x, y);
      CHECK((k.r == 255 && k.g == 255 && k.b == 255));
    }
}

TEST_CASE("plot: a figure is written as a PNG and an unwritable path is an error naming it") {
  const auto dir = std::filesystem::temp_directory_path() / "gap-test-plot";
  std::filesystem::create_directories(dir);
  Figure fig(64, 48);
  Panel empty;  // no data at all still draws axes
  fig.draw(empty, {0, 0, 64, 48});
  fig.text("x", 2, 10);
  const uint8_t rgb[2 * 2 * 3] = {255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255};
  fig.image_rgb(rgb, 2, 2, 40, 30, 8, 8, {0, 0, 0});
  fig.image_rgb(rgb, 2, 2, 60, 40, 8, 8, {0, 0, 0});  // partly outside: skipped, no crash
  const auto png = (dir / "f.png").string();
  fig.save_png(png);
  CHECK(std::filesystem::file_size(png) > 100);
  try {
    fig.save_png((dir / "missing" / "f.png").string());
    FAIL("no exception");
  } catch (const std::runtime_error& e) {
    CHECK(std::string(e.what()).find("missing/f.png") != std::string::npos);
  }
}
