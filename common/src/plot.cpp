// gap::plot (plot.hpp): OpenCV drawing behind a small API.
#include "gap/common/plot.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>
#include <stdexcept>

namespace gap::plot {
namespace {

cv::Scalar bgr(Color c) { return cv::Scalar(c.b, c.g, c.r); }
constexpr Color kBlack{30, 30, 30}, kGrid{228, 228, 228}, kLabel{80, 80, 80};

std::string fmt(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3g", v);
  return b;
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

}  // namespace

int Mapping::px(double x) const {
  return left + static_cast<int>(std::lround((x - x0) / (x1 - x0) * (width - 1)));
}
int Mapping::py(double y) const {
  const double a = log_y ? std::log10(y) : y;
  const double t = std::clamp((a - y0) / (y1 - y0), 0.0, 1.0);
  return top + static_cast<int>(std::lround((1.0 - t) * (height - 1)));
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
  cv::putText(impl_->img, s, {x, y}, cv::FONT_HERSHEY_SIMPLEX, scale, bgr(c), thickness, cv::LINE_AA);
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

Mapping Figure::draw(const Panel& p, int left, int top, int width, int height) {
  Mapping m;
  m.left = left, m.top = top, m.width = width, m.height = height, m.log_y = p.log_y;
  std::vector<double> xs, ys;
  for (const auto& s : p.series)
    for (size_t i = 0; i < s.y.size(); ++i) {
      if (!usable(s.y[i], p.log_y)) continue;
      xs.push_back(s.x.empty() ? static_cast<double>(i) : s.x[i]);
      ys.push_back(axis_y(s.y[i], p.log_y));
    }
  for (const auto& h : p.hlines)
    if (usable(h.at, p.log_y)) ys.push_back(axis_y(h.at, p.log_y));
  range(p.x_min, p.x_max, xs, m.x0, m.x1, false);
  const double ylo = std::isfinite(p.y_min) ? axis_y(p.y_min, p.log_y) : NAN;
  const double yhi = std::isfinite(p.y_max) ? axis_y(p.y_max, p.log_y) : NAN;
  range(ylo, yhi, ys, m.y0, m.y1, true);

  rect(left, top, width, height, kBlack);
  if (!p.title.empty()) text(p.title, left + 4, top - 8, 0.5, kBlack);
  if (!p.x_label.empty()) text(p.x_label, left + width / 2 - 4 * static_cast<int>(p.x_label.size()), top + height + 34, 0.45, kLabel);
  if (p.log_y) {
    text(fmt(std::pow(10.0, m.y1)), left - 56, top + 10, 0.35, kLabel);
    text(fmt(std::pow(10.0, m.y0)), left - 56, top + height, 0.35, kLabel);
    for (int d = static_cast<int>(std::ceil(m.y0)); d <= static_cast<int>(std::floor(m.y1)); ++d) {
      const int y = m.py(std::pow(10.0, d));
      line(left, y, left + width, y, kGrid);
      text("1e" + std::to_string(d), left - 42, y + 4, 0.4, kLabel);
    }
  } else {
    for (double v : p.y_ticks) {
      line(left, m.py(v), left + width, m.py(v), kGrid);
      text(fmt(v), left - 48, m.py(v) + 4, 0.4, kLabel);
    }
  }
  for (double v : p.x_ticks) {
    line(m.px(v), top + height, m.px(v), top + height + 5, kBlack);
    text(fmt(v), m.px(v) - 8, top + height + 20, 0.4, kLabel);
  }
  for (const auto& v : p.vlines) line(m.px(v.at), top, m.px(v.at), top + height, v.color, v.width, v.dashed);
  for (const auto& h : p.hlines) {
    if (!usable(h.at, p.log_y)) continue;
    line(left, m.py(h.at), left + width, m.py(h.at), h.color, h.width, h.dashed);
    if (!h.label.empty()) text(h.label, left + width - 8 * static_cast<int>(h.label.size()) - 8, m.py(h.at) - 5, 0.4, h.color);
  }
  int legend_y = top + 16;
  for (const auto& s : p.series) {
    bool any = false, has_prev = false;
    cv::Point prev;
    for (size_t i = 0; i < s.y.size(); ++i) {
      if (!usable(s.y[i], p.log_y)) {
        has_prev = false;
        continue;
      }
      const cv::Point q(m.px(s.x.empty() ? static_cast<double>(i) : s.x[i]), m.py(s.y[i]));
      if (has_prev) cv::line(impl_->img, prev, q, bgr(s.color), s.width, cv::LINE_AA);
      if (s.markers) cv::circle(impl_->img, q, s.width + 1, bgr(s.color), cv::FILLED, cv::LINE_AA);
      prev = q;
      has_prev = any = true;
    }
    if (!any || s.name.empty() || !p.legend) continue;
    line(left + width - 150, legend_y - 4, left + width - 130, legend_y - 4, s.color, 2);
    text(s.name, left + width - 125, legend_y, 0.4, kBlack);
    legend_y += 16;
  }
  return m;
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
