#pragma once
/// @file plot.hpp
/// PNG figures for people (training curves, the phase plot, evaluation sweeps, the study's
/// table): panels of line series with ticked axes, grid, reference lines and a legend outside
/// the data, text and image thumbnails. One drawing code for every plot in the stack; OpenCV
/// stays inside (library gap::plot, which the real-time components do not link).
///
/// A panel is laid out by a pure function (layout_panel) before anything is drawn: tick values
/// at 1-2-5 steps (log axes: decades, with 2 and 5 between when there are few), labels thinned
/// so that no two overlap, margins sized to the labels, the legend beside or below the plot
/// area. Figure::draw draws exactly that layout, and tests check it without looking at pixels.

#include <cmath>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace gap::plot {

struct Color {
  uint8_t r = 30, g = 30, b = 30;
};

/// A rectangle in pixels: x, y the top left corner.
struct Box {
  int x = 0, y = 0, w = 0, h = 0;
  int right() const { return x + w; }
  int bottom() const { return y + h; }
  bool empty() const { return w <= 0 || h <= 0; }
  /// They share at least one pixel.
  bool overlaps(const Box& o) const {
    return !empty() && !o.empty() && x < o.right() && o.x < right() && y < o.bottom() && o.y < bottom();
  }
  bool contains(const Box& o) const { return o.x >= x && o.y >= y && o.right() <= right() && o.bottom() <= bottom(); }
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

/// A horizontal (at = y) or vertical (at = x) reference line across the panel; at NaN only its
/// legend entry (e.g. "expert phase switch (none)").
struct RefLine {
  double at = 0.0;
  Color color;
  int width = 1;
  bool dashed = false;
  std::string label;  ///< a legend entry (once per label); empty: none
};

enum class LegendAt {
  right,  ///< a column to the right of the plot area
  below,  ///< rows under the x axis label, wrapped to the panel's width
  none,
};

/// A panel: its plot area plus everything around it. Axis ranges NaN: from the data (log axes:
/// over the positive values), padded by 5 % on y.
struct Panel {
  std::string title, x_label;
  std::string y_label;  ///< above the y tick labels
  bool log_y = false;
  double x_min = NAN, x_max = NAN, y_min = NAN, y_max = NAN;
  std::vector<double> x_ticks;            ///< empty: chosen at 1-2-5 steps
  std::vector<std::string> x_tick_names;  ///< empty: the values; else one per x tick (lines split at '\n')
  bool x_integer = false;                 ///< chosen x ticks at whole numbers (epochs, steps)
  std::vector<double> y_ticks;            ///< empty: chosen (linear: 1-2-5 steps; log: decades, 2 and 5 between)
  std::vector<RefLine> hlines, vlines;    ///< vlines are drawn first, under the series
  std::vector<Series> series;
  LegendAt legend = LegendAt::right;      ///< the named series and labelled reference lines
};

/// Where a drawn panel put its data: pixel coordinates of data coordinates.
struct Mapping {
  double x0 = 0, x1 = 1, y0 = 0, y1 = 1;  ///< data range (log axes: log10 of it)
  int left = 0, top = 0, width = 1, height = 1;
  bool log_y = false;
  int px(double x) const;
  int py(double y) const;  ///< clamped to the plot area
};

/// A piece of text and the pixels it covers. Lines are split at '\n'.
struct Label {
  std::string text;
  Box box;
  double scale = 0.4;
  Color color;
};

/// A tick: its value and pixel (x for the x axis, y for the y axis).
struct Tick {
  double value = 0;
  int px = 0;
};

/// One legend entry: a swatch (a line, vertical for a vertical reference line) and its text.
struct LegendEntry {
  Box swatch;
  Label label;
  Color color;
  int width = 2;
  bool dashed = false, vertical = false, marker = false;
};

/// Where everything of a panel goes (layout_panel).
struct PanelLayout {
  Box cell;    ///< the panel's whole area, as given
  Box plot;    ///< the plot area (inside the axes)
  Box legend;  ///< the legend's frame; empty: no legend
  Mapping mapping;
  std::vector<Tick> x_ticks, y_ticks;  ///< grid lines / tick marks, every one in the plot area
  std::vector<Label> labels;           ///< title, axis labels, the tick labels that fit (none overlap)
  std::vector<LegendEntry> entries;
};

/// Tick values at a 1-2-5 step (x 10^k) inside [lo, hi], at most `max_ticks` of them (at least
/// 2 when the range allows). `integer`: the step is a whole number.
std::vector<double> nice_ticks(double lo, double hi, int max_ticks, bool integer = false);
/// Ticks for a log axis over [lo, hi] (values, lo > 0): the decades, with 2x and 5x between when
/// fewer than 3 decades fit, every k-th decade when more than `max_ticks`; inside one decade
/// without any of those, nice linear ticks.
std::vector<double> log_ticks(double lo, double hi, int max_ticks);
/// A tick's text: as many decimals as `step` needs ("0.25", "10", "1e-05" for tiny values).
std::string tick_text(double v, double step);
/// The box `text` covers drawn at scale `scale` with its first line's baseline at (x, baseline).
Box text_box(const std::string& text, int x, int baseline, double scale);
/// Lays `p` out in `cell`: margins from the labels' sizes, the plot area, ticks, labels, legend.
PanelLayout layout_panel(const Panel& p, const Box& cell);

class Figure {
 public:
  Figure(int width, int height);  ///< white
  ~Figure();
  Figure(Figure&&) noexcept;
  Figure& operator=(Figure&&) noexcept;

  /// Draws `p` laid out in `cell` (layout_panel) and returns the layout (its `mapping` places
  /// data coordinates for drawing on top, e.g. error bars).
  PanelLayout draw(const Panel& p, const Box& cell);
  /// Text with its first line's baseline at (x, y); lines split at '\n'.
  void text(const std::string& s, int x, int y, double scale = 0.45, Color c = {}, int thickness = 1);
  void line(int x0, int y0, int x1, int y1, Color c, int width = 1, bool dashed = false);
  void rect(int x, int y, int w, int h, Color c, int width = 1);
  /// An RGB image [h][w][3], resized (area) into (x, y, out_w, out_h), with a border.
  void image_rgb(const uint8_t* rgb, int w, int h, int x, int y, int out_w, int out_h, Color border);
  /// The pixel at (x, y); white outside the figure.
  Color at(int x, int y) const;
  /// @throws std::runtime_error if the file cannot be written.
  void save_png(const std::string& path) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace gap::plot
