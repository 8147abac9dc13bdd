#include "area_resize.hpp"

#include <algorithm>
#include <cmath>

namespace gap::camera {

void AreaResizer::plan(int src_len, int dst_len, std::vector<int>* first, std::vector<Tap>* taps) {
  first->assign(static_cast<size_t>(dst_len) + 1, 0);
  taps->clear();
  const double scale = static_cast<double>(src_len) / dst_len;
  for (int i = 0; i < dst_len; ++i) {
    (*first)[static_cast<size_t>(i)] = static_cast<int>(taps->size());
    const double lo = i * scale, hi = (i + 1) * scale;
    for (int s = static_cast<int>(std::floor(lo)); s < std::min<double>(src_len, std::ceil(hi)); ++s) {
      const double overlap = std::min<double>(hi, s + 1) - std::max<double>(lo, s);
      if (overlap > 1e-9) taps->push_back({s, static_cast<float>(overlap / scale)});
    }
  }
  (*first)[static_cast<size_t>(dst_len)] = static_cast<int>(taps->size());
}

namespace {

// One output row from its source rows, for a channel count known at compile time (the
// inner loops unroll; about twice as fast as a run-time count).
template <int CH>
void area_row(const cv::Mat& src, const int* y_first, const AreaResizer::Tap* y_taps, const int* x_first,
              const AreaResizer::Tap* x_taps, int dst_w, float* row, float* acc, uint8_t* out) {
  const int n = dst_w * CH;
  std::fill(acc, acc + n, 0.0f);
  for (int ty = y_first[0]; ty < y_first[1]; ++ty) {
    const AreaResizer::Tap& vy = y_taps[ty];
    const uint8_t* in = src.ptr<uint8_t>(vy.index);
    for (int x = 0; x < dst_w; ++x) {
      float sum[CH] = {};
      for (int tx = x_first[x]; tx < x_first[x + 1]; ++tx) {
        const uint8_t* p = in + static_cast<ptrdiff_t>(x_taps[tx].index) * CH;
        const float w = x_taps[tx].weight;
        for (int c = 0; c < CH; ++c) sum[c] += w * static_cast<float>(p[c]);
      }
      for (int c = 0; c < CH; ++c) row[x * CH + c] = sum[c];
    }
    const float w = vy.weight;
    for (int i = 0; i < n; ++i) acc[i] += w * row[i];
  }
  for (int i = 0; i < n; ++i) out[i] = cv::saturate_cast<uint8_t>(acc[i]);
}

}  // namespace

void AreaResizer::resize(const cv::Mat& src, cv::Mat& dst) {
  const int ch = src.channels();
  if (src.cols != src_w_ || src.rows != src_h_ || dst.cols != dst_w_ || dst.rows != dst_h_ || ch != channels_) {
    src_w_ = src.cols;
    src_h_ = src.rows;
    dst_w_ = dst.cols;
    dst_h_ = dst.rows;
    channels_ = ch;
    plan(src_w_, dst_w_, &x_first_, &x_taps_);
    plan(src_h_, dst_h_, &y_first_, &y_taps_);
    row_.assign(static_cast<size_t>(dst_w_ * ch), 0.0f);
    acc_.assign(static_cast<size_t>(dst_w_ * ch), 0.0f);
  }
  for (int y = 0; y < dst_h_; ++y) {
    const int* yf = y_first_.data() + y;
    uint8_t* out = dst.ptr<uint8_t>(y);
    if (ch == 3)
      area_row<3>(src, yf, y_taps_.data(), x_first_.data(), x_taps_.data(), dst_w_, row_.data(), acc_.data(), out);
    else
      area_row<1>(src, yf, y_taps_.data(), x_first_.data(), x_taps_.data(), dst_w_, row_.data(), acc_.data(), out);
  }
}

}  // namespace gap::camera
