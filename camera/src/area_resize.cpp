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
  const size_t n = acc_.size();
  for (int y = 0; y < dst_h_; ++y) {
    std::fill(acc_.begin(), acc_.end(), 0.0f);
    for (int ty = y_first_[static_cast<size_t>(y)]; ty < y_first_[static_cast<size_t>(y) + 1]; ++ty) {
      const Tap& vy = y_taps_[static_cast<size_t>(ty)];
      const uint8_t* in = src.ptr<uint8_t>(vy.index);
      // Horizontal pass of one source row into row_, then weighted into the accumulator.
      for (int x = 0; x < dst_w_; ++x) {
        float sum[3] = {0.0f, 0.0f, 0.0f};
        for (int tx = x_first_[static_cast<size_t>(x)]; tx < x_first_[static_cast<size_t>(x) + 1]; ++tx) {
          const Tap& vx = x_taps_[static_cast<size_t>(tx)];
          const uint8_t* p = in + static_cast<ptrdiff_t>(vx.index) * ch;
          for (int c = 0; c < ch; ++c) sum[c] += vx.weight * static_cast<float>(p[c]);
        }
        for (int c = 0; c < ch; ++c) row_[static_cast<size_t>(x * ch + c)] = sum[c];
      }
      for (size_t i = 0; i < n; ++i) acc_[i] += vy.weight * row_[i];
    }
    uint8_t* out = dst.ptr<uint8_t>(y);
    for (size_t i = 0; i < n; ++i) out[i] = cv::saturate_cast<uint8_t>(acc_[i]);
  }
}

}  // namespace gap::camera
