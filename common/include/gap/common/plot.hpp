#pragma once
/// @file plot.hpp
/// PNG figures for people (training curves, the phase plot, evaluation sweeps): panels of
/// line series with axes, grid, reference lines and a legend, text and image thumbnails.
/// One drawing code for every plot in the stack; OpenCV stays inside (library gap::plot,
/// which the real-time components do not link).

#include <cmath>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace gap::plot {

struct Color {
  uint8_t r = 30, g = 30, b = 30;
};

/// One line of a panel. Values that are not finite (or <= 0 on a log axis) leave a gap.
struct Series {
  std::string name;       ///< legend entry; empty: not in the legend
  Color color;
  std::vector<double> y;
  std::vector<double> x;  ///< empty: 0, 1, 2, ...
  int width = 2;
  bool markers = false;   ///< a dot at every point
};

/// A horizontal (at = y) or vertical (at = x) reference line across the panel.
struct RefLine {
  double at = 0.0;
  Color color;
  int width = 1;
  bool dashed = false;
  std::string label;  ///< drawn beside the line; empty: none
};

/// A plot area. Axis ranges NaN: from the data (log axes: over the positive values).
struct Panel {
  std::string title, x_label;
  bool log_y = false;
  double x_min = NAN, x_max = NAN, y_min = NAN, y_max = NAN;
  std::vector<double> x_ticks;  ///< labelled; empty: none
  std::vector<double> y_ticks;  ///< labelled grid lines (linear axes); log axes label their decades
  std::vector<RefLine> hlines, vlines;  ///< vlines are drawn first, under the series
  std::vector<Series> series;
  bool legend = true;           ///< top right, the named series
};

/// Where a drawn panel put its data: pixel coordinates of data coordinates.
struct Mapping {
  double x0 = 0, x1 = 1, y0 = 0, y1 = 1;  ///< data range
  int left = 0, top = 0, width = 1, height = 1;
  bool log_y = false;
  int px(double x) const;
  int py(double y) const;
};

class Figure {
 public:
  Figure(int width, int height);  ///< white
  ~Figure();
  Figure(Figure&&) noexcept;
  Figure& operator=(Figure&&) noexcept;

  /// Draws `p` with its plot area at (left, top, width, height) in pixels.
  Mapping draw(const Panel& p, int left, int top, int width, int height);
  void text(const std::string& s, int x, int y, double scale = 0.45, Color c = {}, int thickness = 1);
  void line(int x0, int y0, int x1, int y1, Color c, int width = 1, bool dashed = false);
  void rect(int x, int y, int w, int h, Color c, int width = 1);
  /// An RGB image [h][w][3], resized (area) into (x, y, out_w, out_h), with a border.
  void image_rgb(const uint8_t* rgb, int w, int h, int x, int y, int out_w, int out_h, Color border);
  /// @throws std::runtime_error if the file cannot be written.
  void save_png(const std::string& path) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace gap::plot
