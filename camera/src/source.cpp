// Source parsing and the two sources that need no hardware: synthetic patterns and files
// (a video or an image folder, decoded into memory at open so a frame costs no decoding).
#include "gap/camera/source.hpp"

#include <gap/camera_status_t.hpp>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <vector>

#include "gap/camera/camera_config.hpp"
#include "gap/common/config.hpp"
#include "source_impl.hpp"

namespace gap::camera {

namespace fs = std::filesystem;

namespace {

constexpr const char* kPatterns[] = {"bars", "checker", nullptr};

bool starts_with(const std::string& s, const char* prefix) {
  return s.rfind(prefix, 0) == 0;
}

bool is_image_file(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".bmp" || ext == ".ppm" || ext == ".pgm" ||
         ext == ".tif" || ext == ".tiff";
}

/// A source that makes its own frames at rate_hz on the timebase (file, synthetic): the
/// frame's stamp is its slot in that schedule, so the age measured at publication is the
/// pipeline's own delay.
class PacedSource : public FrameSource {
 public:
  PacedSource(std::string description, double rate_hz, Timebase& timebase)
      : description_(std::move(description)),
        period_us_(std::max<int64_t>(1, std::llround(1e6 / rate_hz))),
        timebase_(timebase) {}
  const std::string& description() const noexcept override { return description_; }

 protected:
  /// Waits for the next slot; returns its time and the frame index.
  int64_t wait_for_slot(int64_t* index) noexcept {
    if (next_due_us_ == 0) next_due_us_ = timebase_.now_us();
    timebase_.sleep_until_us(next_due_us_);
    const int64_t slot = next_due_us_;
    *index = index_++;
    next_due_us_ += period_us_;
    // Far behind (the process was stopped, the machine is overloaded): skip the missed slots
    // as a camera would, instead of bursting to catch up.
    const int64_t now = timebase_.now_us();
    if (now - next_due_us_ > period_us_) next_due_us_ = now;
    return slot;
  }
  void restart_schedule() noexcept {
    next_due_us_ = 0;
  }

  std::string description_;
  int64_t period_us_;
  Timebase& timebase_;
  int64_t next_due_us_ = 0;
  int64_t index_ = 0;
};

class SyntheticSource final : public PacedSource {
 public:
  SyntheticSource(const std::string& pattern, int width, int height, double rate_hz, Timebase& timebase)
      : PacedSource("synthetic:" + pattern, rate_hz, timebase), checker_(pattern == "checker"),
        width_(width), height_(height) {}

  bool open(std::string* /*error*/) noexcept override {
    try {
      image_.create(height_, width_, CV_8UC3);
      row_a_.resize(static_cast<size_t>(3 * width_));
      row_b_.resize(static_cast<size_t>(3 * width_));
    } catch (const std::exception&) {
      return false;
    }
    restart_schedule();
    return true;
  }
  void close() noexcept override {}

  ReadStatus read(CapturedFrame* frame, std::string* /*error*/) noexcept override {
    int64_t k = 0;
    frame->capture_us = wait_for_slot(&k);
    frame->stamp_source = camera_status_t::STAMP_SOURCE;
    if (checker_) draw_checker(k); else draw_bars(k);
    frame->image = image_;  // shares the buffer: no copy, no allocation
    return ReadStatus::kFrame;
  }

 private:
  // Eight colour bars (BGR) scrolling right by 1/64 of the width per frame.
  void draw_bars(int64_t k) noexcept {
    static constexpr uint8_t kColours[8][3] = {{255, 255, 255}, {0, 255, 255}, {255, 255, 0}, {0, 255, 0},
                                               {255, 0, 255},   {0, 0, 255},   {255, 0, 0},   {16, 16, 16}};
    const int64_t shift = (k * std::max(1, width_ / 64)) % width_;
    for (int x = 0; x < width_; ++x) {
      const int64_t xs = (x + width_ - shift) % width_;
      const uint8_t* c = kColours[(xs * 8) / width_];
      std::memcpy(&row_a_[static_cast<size_t>(3 * x)], c, 3);
    }
    for (int y = 0; y < height_; ++y) std::memcpy(image_.ptr(y), row_a_.data(), row_a_.size());
  }
  // A grey checkerboard (squares of 1/8 of the height) moving diagonally 2 px per frame.
  void draw_checker(int64_t k) noexcept {
    const int square = std::max(2, height_ / 8);
    const int64_t offset = (2 * k) % (2 * square);
    for (int x = 0; x < width_; ++x) {
      const bool odd = (((x + offset) / square) & 1) != 0;
      const uint8_t a = odd ? 220 : 40, b = odd ? 40 : 220;
      std::memset(&row_a_[static_cast<size_t>(3 * x)], a, 3);
      std::memset(&row_b_[static_cast<size_t>(3 * x)], b, 3);
    }
    for (int y = 0; y < height_; ++y) {
      const bool odd_row = (((y + offset) / square) & 1) != 0;
      std::memcpy(image_.ptr(y), odd_row ? row_b_.data() : row_a_.data(), row_a_.size());
    }
  }

  bool checker_;
  int width_, height_;
  cv::Mat image_;
  std::vector<uint8_t> row_a_, row_b_;
};

class FileSource final : public PacedSource {
 public:
  FileSource(std::string path, double rate_hz, double max_mb, Timebase& timebase)
      : PacedSource("file:" + path, rate_hz, timebase), path_(std::move(path)), max_bytes_(max_mb * 1e6) {}

  bool open(std::string* error) noexcept override {
    frames_.clear();
    error->clear();
    try {
      std::error_code ec;
      if (fs::is_directory(path_, ec)) {
        load_folder(error);
      } else if (!fs::exists(path_, ec)) {
        *error = "file source: " + path_ + " does not exist";
      } else if (is_image_file(path_)) {
        add(cv::imread(path_, cv::IMREAD_COLOR), path_, error);
      } else {
        load_video(error);
      }
    } catch (const std::exception& e) {
      *error = "file source: " + path_ + ": " + e.what();
    }
    if (frames_.empty() && error->empty()) *error = "file source: no frames in " + path_;
    if (!error->empty()) {
      frames_.clear();
      return false;
    }
    restart_schedule();
    return true;
  }
  void close() noexcept override { frames_.clear(); }

  ReadStatus read(CapturedFrame* frame, std::string* error) noexcept override {
    if (frames_.empty()) {
      *error = "file source: read before open";
      return ReadStatus::kFailed;
    }
    int64_t k = 0;
    frame->capture_us = wait_for_slot(&k);
    frame->stamp_source = camera_status_t::STAMP_SOURCE;
    frame->image = frames_[static_cast<size_t>(k % static_cast<int64_t>(frames_.size()))];  // loops
    return ReadStatus::kFrame;
  }

 private:
  void load_folder(std::string* error) {
    std::vector<fs::path> files;
    for (const auto& e : fs::directory_iterator(path_))
      if (e.is_regular_file() && is_image_file(e.path())) files.push_back(e.path());
    std::sort(files.begin(), files.end());
    if (files.empty()) {
      *error = "file source: no images (.png .jpg .bmp .ppm .tif) in folder " + path_;
      return;
    }
    for (const auto& f : files)
      if (!add(cv::imread(f.string(), cv::IMREAD_COLOR), f.string(), error)) return;
  }
  void load_video(std::string* error) {
    cv::VideoCapture cap(path_);
    if (!cap.isOpened()) {
      *error = "file source: cannot open " + path_ + " as a video or image";
      return;
    }
    cv::Mat m;
    while (cap.read(m))
      if (!add(m.clone(), path_, error)) return;
  }
  bool add(const cv::Mat& image, const std::string& name, std::string* error) {
    if (image.empty()) {
      *error = "file source: cannot decode " + name;
      return false;
    }
    if (!frames_.empty() && image.size() != frames_.front().size()) {
      *error = "file source: " + name + " is " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
               ", the first frame " + std::to_string(frames_.front().cols) + "x" + std::to_string(frames_.front().rows);
      return false;
    }
    bytes_ = (frames_.empty() ? 0.0 : bytes_) + static_cast<double>(image.total() * image.elemSize());
    if (bytes_ > max_bytes_) {
      *error = "file source: " + path_ + " decodes to more than capture.file_max_mb (" +
               std::to_string(static_cast<int64_t>(max_bytes_ / 1e6)) + " MB); shorten it or raise the limit";
      return false;
    }
    frames_.push_back(image);
    return true;
  }

  std::string path_;
  double max_bytes_;
  double bytes_ = 0.0;
  std::vector<cv::Mat> frames_;
};

}  // namespace

const char* const* synthetic_patterns() noexcept { return kPatterns; }

SourceSpec parse_source(const std::string& source) {
  SourceSpec spec;
  if (starts_with(source, "v4l2:")) {
    spec.kind = SourceKind::kV4l2;
    spec.target = source.substr(5);
  } else if (starts_with(source, "/dev/")) {
    spec.kind = SourceKind::kV4l2;
    spec.target = source;
  } else if (starts_with(source, "file:")) {
    spec.kind = SourceKind::kFile;
    spec.target = source.substr(5);
  } else if (starts_with(source, "synthetic:")) {
    spec.kind = SourceKind::kSynthetic;
    spec.target = source.substr(10);
    bool known = false;
    for (const char* const* p = kPatterns; *p != nullptr; ++p) known = known || spec.target == *p;
    if (!known) throw std::invalid_argument("unknown synthetic pattern '" + spec.target + "' (bars, checker)");
  } else {
    throw std::invalid_argument("source '" + source +
                                "' is none of v4l2:/dev/..., /dev/..., file:PATH, synthetic:bars|checker");
  }
  if (spec.target.empty()) throw std::invalid_argument("source '" + source + "' names nothing after the ':'");
  return spec;
}

std::unique_ptr<FrameSource> make_source(const CameraConfig& config, Timebase& timebase, const std::string& base_dir) {
  const SourceSpec spec = parse_source(config.source);
  switch (spec.kind) {
    case SourceKind::kV4l2: return make_v4l2_source(spec.target, config, timebase);
    case SourceKind::kFile:
      return std::make_unique<FileSource>(gap::resolve_path(base_dir, spec.target), config.rate_hz, config.file_max_mb,
                                          timebase);
    case SourceKind::kSynthetic:
      return std::make_unique<SyntheticSource>(spec.target, config.capture_width, config.capture_height, config.rate_hz,
                                               timebase);
  }
  throw std::invalid_argument("unreachable source kind");
}

}  // namespace gap::camera
