#pragma once
// Shared by the camera tests: a scripted FrameSource (failures on demand, stamps with a
// chosen lag) and helpers to build a stream over virtual time.
#include <gap/camera_status_t.hpp>

#include <opencv2/core.hpp>

#include <string>
#include <vector>

#include "gap/camera/source.hpp"

namespace gap::camera::testing {

/// What a ScriptedSource does; every read waits one period of the timebase first.
struct Script {
  int failing_opens = 0;          ///< the first N open() calls fail (then every later open succeeds)
  int failing_opens_after_failure = 0;  ///< after each read failure, this many opens fail
  int frames_per_open = -1;       ///< after N frames read() fails (the camera unplugs); -1: never
  std::vector<int64_t> lag_us;    ///< stamp = slot - lag_us[k % size] (empty: 0)
  int empty_reads_after = -1;     ///< after N frames every read is empty; -1: never
  int64_t period_us = 33'333;
  int width = 64, height = 48;
};

/// A fake camera driven by a Script, on the stream's timebase.
class ScriptedSource final : public FrameSource {
 public:
  ScriptedSource(Script script, Timebase& timebase) : s_(std::move(script)), tb_(timebase) {}
  bool open(std::string* error) noexcept override {
    ++opens;
    open_times.push_back(tb_.now_us());
    if (failing_left_ < 0) failing_left_ = s_.failing_opens;
    if (failing_left_ > 0) {
      --failing_left_;
      *error = "scripted open failure";
      return false;
    }
    image_.create(s_.height, s_.width, CV_8UC3);
    frames_this_open_ = 0;
    next_ = 0;
    return true;
  }
  void close() noexcept override { ++closes; }
  ReadStatus read(CapturedFrame* frame, std::string* error) noexcept override {
    if (next_ == 0) next_ = tb_.now_us();
    tb_.sleep_until_us(next_);
    const int64_t slot = next_;
    next_ += s_.period_us;
    if (s_.frames_per_open >= 0 && frames_this_open_ >= s_.frames_per_open) {
      *error = "scripted unplug";
      failing_left_ = s_.failing_opens_after_failure;
      return ReadStatus::kFailed;
    }
    if (s_.empty_reads_after >= 0 && total_frames >= s_.empty_reads_after) {
      *error = "scripted empty frame";
      return ReadStatus::kNoFrame;
    }
    image_.setTo(cv::Scalar::all(static_cast<double>(total_frames % 250)));
    const int64_t lag = s_.lag_us.empty() ? 0 : s_.lag_us[static_cast<size_t>(total_frames) % s_.lag_us.size()];
    frame->image = image_;
    frame->capture_us = slot - lag;
    frame->stamp_source = camera_status_t::STAMP_DRIVER;
    ++frames_this_open_;
    ++total_frames;
    return ReadStatus::kFrame;
  }
  const std::string& description() const noexcept override { return name_; }

  int opens = 0, closes = 0;
  int64_t total_frames = 0;
  std::vector<int64_t> open_times;

 private:
  Script s_;
  Timebase& tb_;
  cv::Mat image_;
  std::string name_ = "scripted";
  int failing_left_ = -1;
  int frames_this_open_ = 0;
  int64_t next_ = 0;
};

}  // namespace gap::camera::testing
