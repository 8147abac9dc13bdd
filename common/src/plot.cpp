// gap::plot (plot.hpp): a pure layout of each panel, then OpenCV drawing of exactly that layout.
#include "gap/common/plot.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>
#include <sstream>
#include <stdexcept>

namespace gap::plot {
namespace {

cv::Scalar bgr(Color c) { return cv::Scalar(c.b, c.g, c.r); }
constexpr Color kBlack{30, 30, 30}, kGrid{228, 228, 228}, kLabel{80, 80, 80}, kFrame{200, 200, 200};
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kTickScale = 0.4, kTitleScale = 0.5, kAxisScale = 0.45, kLegendScale = 0.4;
constexpr int kPad = 6;         // around the cell's edge
constexpr int kTickLen = 5;     // tick marks under the x axis
constexpr int kSwatch = 22;     // legend line length
constexpr int kLabelGap = 6;    // between an axis and its tick labels

// Height above the baseline and depth below it of a line of text at `scale` (the same for
// every line, so multi-line labels and rows line up).
struct Metrics {
  int ascent, descent, pitch;
};
Metrics metrics(double scale) {
  int base = 0;
  const cv::Size s = cv::getTextSize("Ag", kFont, scale, 1, &base);
  return {s.height, base, s.height + base + 4};
}

std::vector<std::string> lines_of(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string line;
  while (std::getline(ss, line, '\n')) out.push_back(line);
  if (out.empty()) out.emplace_back();
  return out;
}

bool usable(double v, bool log_y) { return std::isfinite(v) && (!log_y || v > 0); }
double axis_y(double v, bool log_y) { return log_y ? std::log10(v) : v; }

// The data range of one axis: the given ends, else the values', padded when empty or flat.
void range(double given_lo, double given_hi, const std::vector<double>& vals, double& lo, double& hi, bool pad) {
  lo = 1e300;
  hi = -1e300;
  for (double v : vals) {
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  if (lo > hi) lo = 0, hi = 1;
  if (std::isfinite(given_lo)) lo = given_lo;
  if (std::isfinite(given_hi)) hi = given_hi;
  if (hi - lo < 1e-12) lo -= 0.5, hi += 0.5;
  if (pad) {
    const double m = 0.05 * (hi - lo);
    if (!std::isfinite(given_lo)) lo -= m;
    if (!std::isfinite(given_hi)) hi += m;
  }
}

// The smallest gap between consecutive ticks (what their labels must resolve).
double min_step(const std::vector<double>& ticks) {
  double step = 0;
  for (size_t i = 1; i < ticks.size(); ++i) {
    const double d = std::abs(ticks[i] - ticks[i - 1]);
    if (d > 0 && (step == 0 || d < step)) step = d;
  }
  return step;
}

std::string log_text(double v) {
  if (v >= 1e-3 && v < 1e4) {
    char b[32];
    std::snprintf(b, sizeof b, "%g", v);
    return b;
  }
  const int d = static_cast<int>(std::floor(std::log10(v) + 1e-9));
  const double m = v / std::pow(10.0, d);
  char b[32];
  if (std::abs(m - 1) < 1e-6)
    std::snprintf(b, sizeof b, "1e%d", d);
  else
    std::snprintf(b, sizeof b, "%ge%d", m, d);
  return b;
}

Label make_label(const std::string& text, int x, int baseline, double scale, Color c) {
  return {text, text_box(text, x, baseline, scale), scale, c};
}

// Keeps the labels (in axis order) whose box, grown by `gap` pixels, overlaps no kept one.
std::vector<Label> thin(const std::vector<Label>& in, int gap) {
  std::vector<Label> kept;
  for (const auto& l : in) {
    Box grown{l.box.x - gap, l.box.y - gap, l.box.w + 2 * gap, l.box.h + 2 * gap};
    bool clear = true;
    for (const auto& k : kept) clear = clear && !grown.overlaps(k.box);
    if (clear) kept.push_back(l);
  }
  return kept;
}

}  // namespace

int Mapping::px(double x) const {
  return left + static_cast<int>(std::lround((x - x0) / (x1 - x0) * (width - 1)));
}
int Mapping::py(double y) const {
  const double a = log_y ? std::log10(y) : y;
  const double t = std::clamp((a - y0) / (y1 - y0), 0.0, 1.0);
  return top + static_cast<int>(std::lround((1.0 - t) * (height - 1)));
}

std::vector<double> nice_ticks(double lo, double hi, int max_ticks, bool integer) {
  std::vector<double> out;
  if (!std::isfinite(lo) || !std::isfinite(hi)) return out;
  if (lo > hi) std::swap(lo, hi);
  max_ticks = std::max(2, max_ticks);
  const double span = hi - lo;
  if (span <= 0) return {lo};
  const double raw = span / (max_ticks - 1);
  double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = 0;
  // The smallest 1-2-5 step that keeps the count within max_ticks.
  for (int k = 0; k < 4 && step == 0; ++k, mag *= 10)
    for (double f : {1.0, 2.0, 5.0}) {
      const double s = f * mag;
      if (integer && s < 1) continue;
      if (std::floor(hi / s + 1e-9) - std::ceil(lo / s - 1e-9) + 1 <= max_ticks) {
        step = s;
        break;
      }
    }
  if (step == 0) step = integer ? std::max(1.0, raw) : raw;
  // n / (1 / step) where that is a whole number: 3 / 5 is 0.6, 3 * 0.2 is not.
  const double inv = std::round(1.0 / step);
  const bool by_inverse = step < 1 && std::abs(inv * step - 1.0) < 1e-9;
  const double first = std::ceil(lo / step - 1e-9);
  for (int i = 0;; ++i) {
    double v = by_inverse ? (first + i) / inv : (first + i) * step;
    if (v > hi + 1e-9 * step) break;
    if (std::abs(v) < 1e-12 * step) v = 0;  // no "-0"
    out.push_back(v);
  }
  return out;
}

std::vector<double> log_ticks(double lo, double hi, int max_ticks) {
  std::vector<double> out;
  if (!(lo > 0) || !(hi > 0) || !std::isfinite(lo) || !std::isfinite(hi)) return out;
  if (lo > hi) std::swap(lo, hi);
  max_ticks = std::max(2, max_ticks);
  const int d0 = static_cast<int>(std::ceil(std::log10(lo) - 1e-9));
  const int d1 = static_cast<int>(std::floor(std::log10(hi) + 1e-9));
  const int decades = d1 - d0 + 1;
  if (decades >= 3) {
    const int every = (decades + max_ticks - 1) / max_ticks;
    for (int d = d0; d <= d1; d += every) out.push_back(std::pow(10.0, d));
    return out;
  }
  // Few decades: 1, 2 and 5 of every decade the range touches.
  for (int d = d0 - 1; d <= d1; ++d)
    for (double f : {1.0, 2.0, 5.0}) {
      const double v = f * std::pow(10.0, d);
      if (v >= lo * (1 - 1e-9) && v <= hi * (1 + 1e-9)) out.push_back(v);
    }
  if (static_cast<int>(out.size()) > max_ticks) {  // keep the decades
    std::vector<double> decs;
    for (double v : out)
      if (std::abs(std::log10(v) - std::round(std::log10(v))) < 1e-9) decs.push_back(v);
    out = decs;
  }
  if (out.size() < 2) out = nice_ticks(lo, hi, std::min(max_ticks, 5));
  return out;
}

std::string tick_text(double v, double step) {
  char b[32];
  const double a = std::abs(v);
  if (v != 0 && (a < 1e-4 || a >= 1e6)) {
    std::snprintf(b, sizeof b, "%.3g", v);
    return b;
  }
  int decimals = 0;
  if (step > 0)
    while (decimals < 6 && std::abs(step * std::pow(10.0, decimals) - std::round(step * std::pow(10.0, decimals))) > 1e-6)
      ++decimals;
  std::snprintf(b, sizeof b, "%.*f", decimals, v);
  return b;
}

Box text_box(const std::string& text, int x, int baseline, double scale) {
  const Metrics m = metrics(scale);
  int w = 0;
  const auto lines = lines_of(text);
  for (const auto& l : lines) {
    int base = 0;
    w = std::max(w, cv::getTextSize(l, kFont, scale, 1, &base).width);
  }
  const int n = static_cast<int>(lines.size());
  return {x, baseline - m.ascent, w, (n - 1) * m.pitch + m.ascent + m.descent};
}

PanelLayout layout_panel(const Panel& p, const Box& cell) {
  PanelLayout L;
  L.cell = cell;
  Mapping& m = L.mapping;
  m.log_y = p.log_y;

  // Data ranges.
  std::vector<double> xs, ys;
  for (const auto& s : p.series)
    for (size_t i = 0; i < s.y.size(); ++i) {
      if (!usable(s.y[i], p.log_y) || (!s.x.empty() && (i >= s.x.size() || !std::isfinite(s.x[i])))) continue;
      xs.push_back(s.x.empty() ? static_cast<double>(i) : s.x[i]);
      ys.push_back(axis_y(s.y[i], p.log_y));
    }
  for (const auto& h : p.hlines)
    if (usable(h.at, p.log_y)) ys.push_back(axis_y(h.at, p.log_y));
  range(p.x_min, p.x_max, xs, m.x0, m.x1, false);
  const double ylo = usable(p.y_min, p.log_y) ? axis_y(p.y_min, p.log_y) : NAN;
  const double yhi = usable(p.y_max, p.log_y) ? axis_y(p.y_max, p.log_y) : NAN;
  range(ylo, yhi, ys, m.y0, m.y1, true);

  // Legend entries: named series that have data, labelled reference lines (once per label).
  struct Pending {
    std::string text;
    Color color;
    int width;
    bool dashed, vertical, marker;
  };
  std::vector<Pending> pending;
  if (p.legend != LegendAt::none) {
    for (const auto& s : p.series) {
      bool any = false;
      for (double v : s.y) any = any || usable(v, p.log_y);
      if (any && !s.name.empty()) pending.push_back({s.name, s.color, std::max(2, s.width), false, false, s.markers});
    }
    auto add_ref = [&](const RefLine& r, bool vertical) {
      if (r.label.empty()) return;
      for (const auto& e : pending)
        if (e.text == r.label) return;
      pending.push_back({r.label, r.color, std::max(2, std::min(r.width, 7)), r.dashed, vertical, false});
    };
    for (const auto& r : p.vlines) add_ref(r, true);
    for (const auto& r : p.hlines) add_ref(r, false);
  }
  const Metrics lm = metrics(kLegendScale), tm = metrics(kTickScale), am = metrics(kAxisScale), hm = metrics(kTitleScale);
  const int row_h = std::max(lm.pitch, 14) + 2;
  auto entry_w = [&](const Pending& e) { return kSwatch + 6 + text_box(e.text, 0, 0, kLegendScale).w; };

  // Legend size: a column (right) or rows wrapped to the cell (below).
  int legend_w = 0, legend_h = 0, rows = 0;
  std::vector<int> row_of(pending.size()), col_x(pending.size());
  if (!pending.empty()) {
    if (p.legend == LegendAt::right) {
      for (const auto& e : pending) legend_w = std::max(legend_w, entry_w(e));
      for (size_t i = 0; i < pending.size(); ++i) row_of[i] = static_cast<int>(i), col_x[i] = 0;
      rows = static_cast<int>(pending.size());
      legend_w += 16;
    } else {
      const int avail = cell.w - 2 * kPad - 16;
      int x = 0, row = 0;
      for (size_t i = 0; i < pending.size(); ++i) {
        const int w = entry_w(pending[i]);
        if (x > 0 && x + w > avail) x = 0, ++row;
        row_of[i] = row, col_x[i] = x;
        x += w + 18;
        legend_w = std::max(legend_w, x - 18);
      }
      rows = row + 1;
      legend_w += 16;
    }
    legend_h = rows * row_h + 8;
  }

  // x tick texts before the margins (their height and width set the bottom and right margins).
  int x_lines = 1;
  for (const auto& n : p.x_tick_names) x_lines = std::max(x_lines, static_cast<int>(lines_of(n).size()));
  const int xtick_h = (x_lines - 1) * tm.pitch + tm.ascent + tm.descent;

  const int title_h = p.title.empty() ? 0 : hm.ascent + hm.descent + 6;
  const int ylab_h = p.y_label.empty() ? 0 : am.ascent + am.descent + 4;
  const int tick_half = (tm.ascent + 1) / 2 + 2;  // the top y label sticks out above the plot
  const int top = kPad + title_h + ylab_h + tick_half;
  const int xlab_h = p.x_label.empty() ? 0 : 6 + am.ascent + am.descent;
  const int below_h = (p.legend == LegendAt::below && legend_h > 0) ? 8 + legend_h : 0;
  const int bottom = kTickLen + 4 + xtick_h + xlab_h + below_h + kPad;
  const int plot_h = std::max(20, cell.h - top - bottom);

  // y ticks: chosen for the plot's height (about one per 36 px), or as given.
  m.top = cell.y + top;
  m.height = plot_h;
  std::vector<double> yv;
  const int max_y = std::max(2, plot_h / 36);
  if (!p.y_ticks.empty())
    yv = p.y_ticks;
  else if (p.log_y)
    yv = log_ticks(std::pow(10.0, m.y0), std::pow(10.0, m.y1), max_y);
  else
    yv = nice_ticks(m.y0, m.y1, max_y);
  {
    std::vector<double> in;
    for (double v : yv)
      if (usable(v, p.log_y) && axis_y(v, p.log_y) >= m.y0 - 1e-9 && axis_y(v, p.log_y) <= m.y1 + 1e-9) in.push_back(v);
    yv = in;
  }
  const double ystep = min_step(yv);
  std::vector<std::string> ytext;
  int ylab_w = 0;
  for (double v : yv) {
    ytext.push_back(p.log_y ? log_text(v) : tick_text(v, ystep));
    ylab_w = std::max(ylab_w, text_box(ytext.back(), 0, 0, kTickScale).w);
  }
  const int left = kPad + ylab_w + kLabelGap + 2;

  // x ticks: as given (with their names), or chosen for the width (about one per 70 px).
  std::vector<double> xv = p.x_ticks;
  const int max_x_guess = std::max(2, (cell.w - left) / 70);
  if (xv.empty()) xv = nice_ticks(m.x0, m.x1, max_x_guess, p.x_integer);
  std::vector<std::string> xtext(xv.size());
  const double xstep = min_step(xv);
  int xlab_w = 0;
  for (size_t i = 0; i < xv.size(); ++i) {
    xtext[i] = i < p.x_tick_names.size() ? p.x_tick_names[i] : tick_text(xv[i], xstep);
    xlab_w = std::max(xlab_w, text_box(xtext[i], 0, 0, kTickScale).w);
  }
  const int right = (p.legend == LegendAt::right && legend_w > 0) ? 12 + legend_w + kPad : kPad + xlab_w / 2 + 2;
  const int plot_w = std::max(20, cell.w - left - right);
  m.left = cell.x + left;
  m.width = plot_w;
  L.plot = {m.left, m.top, plot_w, plot_h};

  // Tick positions and their labels, thinned so none overlap.
  std::vector<Label> ylabels;
  for (size_t i = 0; i < yv.size(); ++i) {
    const int y = m.py(yv[i]);
    L.y_ticks.push_back({yv[i], y});
    const Box b = text_box(ytext[i], 0, 0, kTickScale);
    ylabels.push_back(make_label(ytext[i], L.plot.x - kLabelGap - b.w, y + tm.ascent / 2, kTickScale, kLabel));
  }
  std::vector<Label> xlabels;
  const int xlab_top = L.plot.bottom() + kTickLen + 4;
  for (size_t i = 0; i < xv.size(); ++i) {
    if (!std::isfinite(xv[i]) || xv[i] < std::min(m.x0, m.x1) - 1e-9 || xv[i] > std::max(m.x0, m.x1) + 1e-9) continue;
    const int x = m.px(xv[i]);
    L.x_ticks.push_back({xv[i], x});
    const Box b = text_box(xtext[i], 0, 0, kTickScale);
    // Centred under the tick, shifted inside the cell at its edges.
    const int lx = std::clamp(x - b.w / 2, cell.x, std::max(cell.x, cell.right() - b.w));
    xlabels.push_back(make_label(xtext[i], lx, xlab_top + tm.ascent, kTickScale, kLabel));
  }
  for (const auto& l : thin(ylabels, 1)) L.labels.push_back(l);
  for (const auto& l : thin(xlabels, 4)) L.labels.push_back(l);

  // Title and axis labels.
  if (!p.title.empty()) L.labels.push_back(make_label(p.title, L.plot.x, cell.y + kPad + hm.ascent, kTitleScale, kBlack));
  if (!p.y_label.empty())
    L.labels.push_back(make_label(p.y_label, cell.x + kPad, cell.y + kPad + title_h + am.ascent, kAxisScale, kLabel));
  int below_top = xlab_top + xtick_h;
  if (!p.x_label.empty()) {
    const Box b = text_box(p.x_label, 0, 0, kAxisScale);
    const int lx = std::clamp(L.plot.x + L.plot.w / 2 - b.w / 2, cell.x, std::max(cell.x, cell.right() - b.w));
    L.labels.push_back(make_label(p.x_label, lx, below_top + 6 + am.ascent, kAxisScale, kLabel));
    below_top += xlab_h;
  }

  // The legend's frame and entries.
  if (!pending.empty()) {
    L.legend = p.legend == LegendAt::right ? Box{L.plot.right() + 12, L.plot.y, legend_w, legend_h}
                                           : Box{L.plot.x, below_top + 8, legend_w, legend_h};
    for (size_t i = 0; i < pending.size(); ++i) {
      const auto& e = pending[i];
      const int x = L.legend.x + 8 + col_x[i], ry = L.legend.y + 4 + row_of[i] * row_h;
      LegendEntry le;
      le.color = e.color;
      le.width = e.width;
      le.dashed = e.dashed;
      le.vertical = e.vertical;
      le.marker = e.marker;
      le.swatch = e.vertical ? Box{x + kSwatch / 2 - e.width / 2, ry + 1, e.width, row_h - 2}
                             : Box{x, ry + row_h / 2 - 1, kSwatch, 3};
      le.label = make_label(e.text, x + kSwatch + 6, ry + (row_h + lm.ascent) / 2 - 1, kLegendScale, kBlack);
      L.entries.push_back(le);
    }
  }
  return L;
}

struct Figure::Impl {
  cv::Mat img;
};

Figure::Figure(int width, int height) : impl_(std::make_unique<Impl>()) {
  impl_->img = cv::Mat(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
}
Figure::~Figure() = default;
Figure::Figure(Figure&&) noexcept = default;
Figure& Figure::operator=(Figure&&) noexcept = default;

void Figure::text(const std::string& s, int x, int y, double scale, Color c, int thickness) {
  const int pitch = metrics(scale).pitch;
  for (const auto& l : lines_of(s)) {
    cv::putText(impl_->img, l, {x, y}, kFont, scale, bgr(c), thickness, cv::LINE_AA);
    y += pitch;
  }
}

void Figure::line(int x0, int y0, int x1, int y1, Color c, int width, bool dashed) {
  if (!dashed) {
    cv::line(impl_->img, {x0, y0}, {x1, y1}, bgr(c), width, cv::LINE_AA);
    return;
  }
  const double len = std::hypot(x1 - x0, y1 - y0);
  for (double s = 0; s < len; s += 10) {
    const double e = std::min(s + 6, len);
    cv::line(impl_->img, {x0 + static_cast<int>((x1 - x0) * s / len), y0 + static_cast<int>((y1 - y0) * s / len)},
             {x0 + static_cast<int>((x1 - x0) * e / len), y0 + static_cast<int>((y1 - y0) * e / len)}, bgr(c), width,
             cv::LINE_AA);
  }
}

void Figure::rect(int x, int y, int w, int h, Color c, int width) {
  cv::rectangle(impl_->img, cv::Rect(x, y, w, h), bgr(c), width);
}

void Figure::image_rgb(const uint8_t* rgb, int w, int h, int x, int y, int out_w, int out_h, Color border) {
  const cv::Mat in(h, w, CV_8UC3, const_cast<uint8_t*>(rgb));
  cv::Mat b, small;
  cv::cvtColor(in, b, cv::COLOR_RGB2BGR);
  cv::resize(b, small, cv::Size(out_w, out_h), 0, 0, cv::INTER_AREA);
  const cv::Rect r = cv::Rect(x, y, out_w, out_h) & cv::Rect(0, 0, impl_->img.cols, impl_->img.rows);
  if (r.width != out_w || r.height != out_h) return;  // outside the figure: skipped
  small.copyTo(impl_->img(r));
  rect(x, y, out_w, out_h, border, 1);
}

Color Figure::at(int x, int y) const {
  if (x < 0 || y < 0 || x >= impl_->img.cols || y >= impl_->img.rows) return {255, 255, 255};
  const auto& v = impl_->img.at<cv::Vec3b>(y, x);
  return {v[2], v[1], v[0]};
}

PanelLayout Figure::draw(const Panel& p, const Box& cell) {
  const PanelLayout L = layout_panel(p, cell);
  const Mapping& m = L.mapping;
  const Box& a = L.plot;
  for (const auto& t : L.y_ticks) line(a.x, t.px, a.right() - 1, t.px, kGrid);
  for (const auto& t : L.x_ticks) {
    line(t.px, a.y, t.px, a.bottom() - 1, kGrid);
    line(t.px, a.bottom(), t.px, a.bottom() + kTickLen, kBlack);
  }
  rect(a.x, a.y, a.w, a.h, kBlack);
  for (const auto& l : L.labels) text(l.text, l.box.x, l.box.y + metrics(l.scale).ascent, l.scale, l.color);

  // Data inside the plot area only (explicit x ranges may cut series).
  const cv::Rect clip(a.x, a.y, a.w, a.h);
  auto segment = [&](cv::Point p0, cv::Point p1, Color c, int width) {
    if (cv::clipLine(clip, p0, p1)) cv::line(impl_->img, p0, p1, bgr(c), width, cv::LINE_AA);
  };
  for (const auto& v : p.vlines) {
    if (!std::isfinite(v.at)) continue;
    const int x = m.px(v.at);
    if (x >= a.x && x < a.right()) line(x, a.y, x, a.bottom() - 1, v.color, v.width, v.dashed);
  }
  for (const auto& h : p.hlines)
    if (usable(h.at, p.log_y)) line(a.x, m.py(h.at), a.right() - 1, m.py(h.at), h.color, h.width, h.dashed);
  for (const auto& s : p.series) {
    bool has_prev = false;
    cv::Point prev;
    for (size_t i = 0; i < s.y.size(); ++i) {
      const bool bad_x = !s.x.empty() && (i >= s.x.size() || !std::isfinite(s.x[i]));
      if (bad_x || !usable(s.y[i], p.log_y)) {
        has_prev = false;
        continue;
      }
      const cv::Point q(m.px(s.x.empty() ? static_cast<double>(i) : s.x[i]), m.py(s.y[i]));
      if (has_prev) segment(prev, q, s.color, s.width);
      if (s.markers && clip.contains(q)) cv::circle(impl_->img, q, s.width + 1, bgr(s.color), cv::FILLED, cv::LINE_AA);
      prev = q;
      has_prev = true;
    }
  }

  if (!L.legend.empty()) {
    rect(L.legend.x, L.legend.y, L.legend.w, L.legend.h, kFrame);
    for (const auto& e : L.entries) {
      const Box& s = e.swatch;
      if (e.vertical)
        line(s.x + s.w / 2, s.y, s.x + s.w / 2, s.bottom(), e.color, e.width, e.dashed);
      else
        line(s.x, s.y + 1, s.right(), s.y + 1, e.color, e.width, e.dashed);
      if (e.marker) cv::circle(impl_->img, {s.x + s.w / 2, s.y + 1}, e.width + 1, bgr(e.color), cv::FILLED, cv::LINE_AA);
      text(e.label.text, e.label.box.x, e.label.box.y + metrics(e.label.scale).ascent, e.label.scale, e.label.color);
    }
  }
  return L;
}

void Figure::save_png(const std::string& path) const {
  bool ok = false;
  try {
    ok = cv::imwrite(path, impl_->img);
  } catch (const cv::Exception&) {
    ok = false;
  }
  if (!ok) throw std::runtime_error("cannot write " + path);
}

}  // namespace gap::plot
