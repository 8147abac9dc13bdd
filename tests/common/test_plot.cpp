// gap::plot: where data lands in pixels, gaps, and a clear error for an unwritable file.
#include <catch2/catch.hpp>

#include <filesystem>

#include "gap/common/plot.hpp"

using namespace gap::plot;

TEST_CASE("plot: the mapping puts the data range on the panel's pixels, log axes by decade") {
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
  const Mapping m = fig.draw(p, 50, 20, 301, 201);
  CHECK(m.px(0) == 50);
  CHECK(m.px(10) == 350);
  CHECK(m.px(5) == 200);
  CHECK(m.py(1) == 20);
  CHECK(m.py(0) == 220);
  CHECK(m.py(2) == 20);   // clamped to the panel
  CHECK(m.py(-1) == 220);

  Panel lg;
  lg.log_y = true;
  lg.y_min = 1e-3;
  lg.y_max = 1e1;
  Series l;
  l.y = {1e-3, -1.0, NAN, 1e1};  // -1 and NaN: gaps on a log axis, not errors
  lg.series = {l};
  const Mapping ml = fig.draw(lg, 50, 20, 301, 201);
  CHECK(ml.py(1e1) == 20);
  CHECK(ml.py(1e-3) == 220);
  CHECK(ml.py(1e-1) == 120);  // the middle decade in the middle
}

TEST_CASE("plot: a figure is written as a PNG, an unwritable path is an error naming it") {
  const auto dir = std::filesystem::temp_directory_path() / "gap-test-plot";
  std::filesystem::create_directories(dir);
  Figure fig(64, 48);
  Panel empty;  // no data at all still draws axes
  fig.draw(empty, 8, 8, 40, 30);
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
