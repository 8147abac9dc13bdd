#pragma once
/// @file source.hpp
/// Where gap-camera's frames come from: a V4L2 device through OpenCV, a video file or an
/// image folder, or a synthetic moving pattern. Sources stamp each frame with its capture
/// time on CLOCK_MONOTONIC, the clock the arm drivers stamp ARM_STATE with (docs/camera.md).

#include <opencv2/core.hpp>

#include <cstdint>
#include <memory>
#include <string>

#include "gap/common/clock.hpp"

namespace gap::camera {

struct CameraConfig;

/// "Now" plus waiting. gap-camera runs on MonotonicTimebase; tests use ManualTimebase, whose
/// sleeps jump virtual time forward, so pacing, ages and backoff are exact and instant.
class Timebase : public gap::Clock {
 public:
  /// Wait until the timebase reads at least t_us (returns at once if it already does).
  virtual void sleep_until_us(int64_t t_us) noexcept = 0;
};

/// CLOCK_MONOTONIC (gap::monotonic_us): the drivers' ARM_STATE clock.
class MonotonicTimebase final : public Timebase {
 public:
  int64_t now_us() const noexcept override { return gap::monotonic_us(); }
  void sleep_until_us(int64_t t_us) noexcept override { gap::sleep_until_monotonic_us(t_us); }
};

/// Virtual time for tests: sleep_until_us() sets now to max(now, t).
class ManualTimebase final : public Timebase {
 public:
  explicit ManualTimebase(int64_t start_us = 1'000'000) noexcept : clock_(start_us) {}
  int64_t now_us() const noexcept override { return clock_.now_us(); }
  void sleep_until_us(int64_t t_us) noexcept override {
    if (t_us > clock_.now_us()) clock_.set_us(t_us);
  }
  void advance_us(int64_t dt_us) noexcept { clock_.advance_us(dt_us); }

 private:
  gap::ManualClock clock_;
};

/// One frame as a source delivers it.
struct CapturedFrame {
  cv::Mat image;            ///< CV_8UC3 (BGR) or CV_8UC1; owned by the source, valid until its next read
  int64_t capture_us = 0;   ///< capture time [us] on the timebase (CLOCK_MONOTONIC)
  int8_t stamp_source = 0;  ///< camera_status_t::STAMP_*
};

enum class ReadStatus {
  kFrame,    ///< *frame holds a new frame
  kNoFrame,  ///< nothing this time (timeout, empty frame): counted; repeated, the source is re-opened
  kFailed,   ///< the source broke (unplugged, I/O error): it is closed and re-opened with backoff
};

/// A camera. open() / read() never throw: problems come back as a status and a message.
/// After open() succeeded, read() of a frame the same size as before allocates nothing
/// (for the file and synthetic sources; a V4L2 device's decoding is OpenCV's).
class FrameSource {
 public:
  virtual ~FrameSource() = default;
  /// Open (or re-open after close()). On failure: false and *error says why.
  virtual bool open(std::string* error) noexcept = 0;
  virtual void close() noexcept = 0;
  /// Wait for the next frame (at most about the configured read timeout) and deliver it.
  virtual ReadStatus read(CapturedFrame* frame, std::string* error) noexcept = 0;
  /// "v4l2:/dev/video0", "file:/data/run.avi", "synthetic:bars".
  virtual const std::string& description() const noexcept = 0;
};

/// The kinds of `source` string (docs/camera.md).
enum class SourceKind { kV4l2, kFile, kSynthetic };

/// A parsed `source`: "v4l2:PATH" or a bare "/dev/..." path, "file:PATH", "synthetic:PATTERN".
struct SourceSpec {
  SourceKind kind = SourceKind::kSynthetic;
  std::string target;  ///< device path, file / folder path, or pattern name
};

/// The synthetic patterns: "bars" (colour bars scrolling right), "checker" (a checkerboard
/// moving diagonally). Both change every frame and are a pure function of the frame index.
const char* const* synthetic_patterns() noexcept;

/// Parse a source string. @throws std::invalid_argument with the reason.
SourceSpec parse_source(const std::string& source);

/// Build the source `config.source` names (relative file paths resolved against base_dir).
/// Nothing is opened yet. @throws std::invalid_argument for an unparsable source.
std::unique_ptr<FrameSource> make_source(const CameraConfig& config, Timebase& timebase,
                                         const std::string& base_dir = "");

}  // namespace gap::camera
