#pragma once
// Internal: area-averaging resize (each output pixel is the mean of the source area it
// covers, cv::INTER_AREA's result for downscaling) with tables computed once per size, so a
// frame allocates nothing. cv::resize allocates its tables on every call (1-2 mallocs).
#include <opencv2/core.hpp>

#include <vector>

namespace gap::camera {

class AreaResizer {
 public:
  /// src: CV_8UC1 or CV_8UC3 (a ROI is fine); dst: allocated, same type, the output size.
  /// Allocates only when the source or output size changes.
  void resize(const cv::Mat& src, cv::Mat& dst);

  struct Tap {
    int index;     ///< source pixel
    float weight;  ///< its share of the output pixel
  };

 private:
  static void plan(int src_len, int dst_len, std::vector<int>* first, std::vector<Tap>* taps);

  int src_w_ = -1, src_h_ = -1, dst_w_ = -1, dst_h_ = -1, channels_ = -1;
  std::vector<int> x_first_, y_first_;  // taps of output pixel i: [first[i], first[i + 1])
  std::vector<Tap> x_taps_, y_taps_;
  std::vector<float> row_, acc_;
};

}  // namespace gap::camera
