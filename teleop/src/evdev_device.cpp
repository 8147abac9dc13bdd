#include "gap/teleop/evdev_device.hpp"

#include <fcntl.h>
#include <sys/ioctl.h>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdint>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace gap::teleop {
namespace {

struct NamedCode {
  const char* name;
  uint16_t type;
  uint16_t code;
};

#define GAP_ABS(x) {#x, EV_ABS, x}
#define GAP_REL(x) {#x, EV_REL, x}
#define GAP_KEY(x) {#x, EV_KEY, x}
// The codes gamepads, SpaceMice and keyboards report; others are written "TYPE:NUMBER".
constexpr NamedCode kCodes[] = {
    GAP_ABS(ABS_X), GAP_ABS(ABS_Y), GAP_ABS(ABS_Z), GAP_ABS(ABS_RX), GAP_ABS(ABS_RY), GAP_ABS(ABS_RZ),
    GAP_ABS(ABS_THROTTLE), GAP_ABS(ABS_RUDDER), GAP_ABS(ABS_WHEEL), GAP_ABS(ABS_GAS), GAP_ABS(ABS_BRAKE),
    GAP_ABS(ABS_HAT0X), GAP_ABS(ABS_HAT0Y), GAP_ABS(ABS_HAT1X), GAP_ABS(ABS_HAT1Y), GAP_ABS(ABS_HAT2X),
    GAP_ABS(ABS_HAT2Y), GAP_ABS(ABS_HAT3X), GAP_ABS(ABS_HAT3Y),
    GAP_REL(REL_X), GAP_REL(REL_Y), GAP_REL(REL_Z), GAP_REL(REL_RX), GAP_REL(REL_RY), GAP_REL(REL_RZ),
    GAP_REL(REL_HWHEEL), GAP_REL(REL_DIAL), GAP_REL(REL_WHEEL),
    GAP_KEY(BTN_0), GAP_KEY(BTN_1), GAP_KEY(BTN_2), GAP_KEY(BTN_3), GAP_KEY(BTN_4), GAP_KEY(BTN_5),
    GAP_KEY(BTN_6), GAP_KEY(BTN_7), GAP_KEY(BTN_8), GAP_KEY(BTN_9),
    GAP_KEY(BTN_LEFT), GAP_KEY(BTN_RIGHT), GAP_KEY(BTN_MIDDLE), GAP_KEY(BTN_SIDE), GAP_KEY(BTN_EXTRA),
    GAP_KEY(BTN_TRIGGER), GAP_KEY(BTN_THUMB), GAP_KEY(BTN_THUMB2), GAP_KEY(BTN_TOP), GAP_KEY(BTN_TOP2),
    GAP_KEY(BTN_PINKIE), GAP_KEY(BTN_BASE), GAP_KEY(BTN_BASE2), GAP_KEY(BTN_BASE3), GAP_KEY(BTN_BASE4),
    GAP_KEY(BTN_BASE5), GAP_KEY(BTN_BASE6),
    GAP_KEY(BTN_SOUTH), GAP_KEY(BTN_EAST), GAP_KEY(BTN_C), GAP_KEY(BTN_NORTH), GAP_KEY(BTN_WEST),
    GAP_KEY(BTN_Z), GAP_KEY(BTN_A), GAP_KEY(BTN_B), GAP_KEY(BTN_X), GAP_KEY(BTN_Y),
    GAP_KEY(BTN_TL), GAP_KEY(BTN_TR), GAP_KEY(BTN_TL2), GAP_KEY(BTN_TR2), GAP_KEY(BTN_SELECT),
    GAP_KEY(BTN_START), GAP_KEY(BTN_MODE), GAP_KEY(BTN_THUMBL), GAP_KEY(BTN_THUMBR),
    GAP_KEY(BTN_DPAD_UP), GAP_KEY(BTN_DPAD_DOWN), GAP_KEY(BTN_DPAD_LEFT), GAP_KEY(BTN_DPAD_RIGHT),
    GAP_KEY(KEY_SPACE), GAP_KEY(KEY_ENTER), GAP_KEY(KEY_ESC), GAP_KEY(KEY_BACKSPACE),
    {"SYN_REPORT", EV_SYN, SYN_REPORT},  // scripts: a record that only marks time (the end)
};
#undef GAP_ABS
#undef GAP_REL
#undef GAP_KEY

bool is_hat(uint16_t code) { return code >= ABS_HAT0X && code <= ABS_HAT3Y; }

double apply_deadzone(double v, double deadzone) {
  v = std::clamp(v, -1.0, 1.0);
  const double a = std::fabs(v);
  if (a <= deadzone) return 0.0;
  return std::copysign((a - deadzone) / (1.0 - deadzone), v);
}

}  // namespace

void EvdevConfig::bind(gap::ConfigSchema& s, const std::string& p) {
  s.add(p + "device", &device, {},
        "/dev/input/eventN (better /dev/input/by-id/...-event-joystick), a pty / FIFO, or a recorded input_event file");
  s.add(p + "mode", &mode, {"auto", "live", "replay", "script"},
        "auto: *.txt is a text script, another regular file a recording (both replayed at their pace), anything else live");
  s.add(p + "grab", &grab, "EVIOCGRAB: the desktop does not also act on the device");
  s.add(p + "reopen_s", &reopen_s, 0.05, 60.0, "retry period after the device is lost [s]");
  s.add(p + "abs_range", &abs_range, 2, 2, -1e9, 1e9,
        "ABS axis range where the device cannot be asked (files, ptys); hats are -1..1");
  s.add(p + "deadzone", &deadzone, 0.0, 0.9, "fraction of an axis' half range read as 0");
  s.add(p + "rel_full_scale", &rel_full_scale, 1.0, 1e6, "REL value read as full deflection (SpaceMouse ~350)");
  s.add(p + "rel_timeout_s", &rel_timeout_s, 0.01, 5.0, "a REL axis silent this long is at rest [s]");
  s.add(p + "long_press_s", &long_press_s, 0.1, 10.0, "episode_toggle held this long: discard [s]");
  const char* axis_help = "axis code ([-]ABS_*/REL_* name or TYPE:NUMBER; \"\": unmapped)";
  s.add(p + "axis.vx", &vx, {}, axis_help);
  s.add(p + "axis.vy", &vy, {}, axis_help);
  s.add(p + "axis.vz", &vz, {}, axis_help);
  s.add(p + "axis.wx", &wx, {}, axis_help);
  s.add(p + "axis.wy", &wy, {}, axis_help);
  s.add(p + "axis.wz", &wz, {}, axis_help);
  s.add(p + "axis.gripper", &gripper_axis, {}, "gripper velocity axis (positive opens)");
  const char* button_help = "button code (BTN_*/KEY_* name or KEY:NUMBER; \"\": unmapped)";
  s.add(p + "button.deadman", &deadman, {}, "held: chunks flow (\"\": activity alone is the deadman)");
  s.add(p + "button.gripper_open", &gripper_open, {}, button_help);
  s.add(p + "button.gripper_close", &gripper_close, {}, button_help);
  s.add(p + "button.gripper_toggle", &gripper_toggle, {}, button_help);
  s.add(p + "button.episode_start", &episode_start, {}, button_help);
  s.add(p + "button.episode_success", &episode_success, {}, button_help);
  s.add(p + "button.episode_failure", &episode_failure, {}, button_help);
  s.add(p + "button.episode_discard", &episode_discard, {}, button_help);
  s.add(p + "button.episode_toggle", &episode_toggle, {},
        "start / stop as success; held long_press_s: discard (two-button devices)");
  s.add(p + "button.quit", &quit, {}, button_help);
}

EventCode parse_event_code(const std::string& text, const std::string& key, const std::string& source) {
  EventCode c;
  if (text.empty()) return c;
  std::string t = text;
  if (t[0] == '-') {
    c.invert = true;
    t.erase(0, 1);
  }
  for (const NamedCode& n : kCodes) {
    if (t == n.name) {
      c.type = n.type;
      c.code = n.code;
      c.valid = true;
      return c;
    }
  }
  const size_t colon = t.find(':');
  if (colon != std::string::npos) {
    const std::string type = t.substr(0, colon), num = t.substr(colon + 1);
    char* end = nullptr;
    const long v = std::strtol(num.c_str(), &end, 0);
    const bool number_ok = !num.empty() && end != nullptr && *end == '\0' && v >= 0;
    if (number_ok && type == "ABS" && v < ABS_CNT) c.type = EV_ABS;
    else if (number_ok && type == "REL" && v < REL_CNT) c.type = EV_REL;
    else if (number_ok && (type == "KEY" || type == "BTN") && v < KEY_CNT) c.type = EV_KEY;
    if (c.type != 0) {
      c.code = static_cast<uint16_t>(v);
      c.valid = true;
      return c;
    }
  }
  throw gap::ConfigError(source, key, "unknown input code \"" + text + "\" (kernel names such as ABS_X, REL_RZ, BTN_TL, or TYPE:NUMBER)");
}

input_event make_input_event(double t_s, uint16_t type, uint16_t code, int32_t value) {
  input_event ev{};
  const double sec = std::floor(t_s);
  ev.input_event_sec = static_cast<decltype(ev.input_event_sec)>(sec);
  ev.input_event_usec = static_cast<decltype(ev.input_event_usec)>(std::llround((t_s - sec) * 1e6));
  ev.type = type;
  ev.code = code;
  ev.value = value;
  return ev;
}

std::vector<input_event> parse_input_script(const std::string& text, const std::string& source) {
  std::vector<input_event> out{make_input_event(0.0, EV_SYN, SYN_REPORT, 0)};
  std::istringstream in(text);
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    const size_t hash = line.find('#');
    if (hash != std::string::npos) line.erase(hash);
    std::istringstream fields(line);
    std::string code_text, rest;
    double t = 0.0;
    long long value = 0;
    if (!(fields >> t)) {
      if (line.find_first_not_of(" \t\r") == std::string::npos) continue;  // blank
      throw gap::ConfigError(source, "line " + std::to_string(number), "expected TIME_S CODE VALUE: \"" + line + "\"");
    }
    if (!(fields >> code_text >> value) || (fields >> rest) || !std::isfinite(t) || t < 0.0 ||
        value < INT32_MIN || value > INT32_MAX)
      throw gap::ConfigError(source, "line " + std::to_string(number), "expected TIME_S CODE VALUE: \"" + line + "\"");
    const EventCode c = parse_event_code(code_text, "line " + std::to_string(number), source);
    if (c.invert) throw gap::ConfigError(source, "line " + std::to_string(number), "no '-' in a script: give the value's sign");
    out.push_back(make_input_event(t, c.type, c.code, static_cast<int32_t>(value)));
    out.push_back(make_input_event(t, EV_SYN, SYN_REPORT, 0));
  }
  return out;
}

bool write_input_events(const std::string& path, const std::vector<input_event>& events) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  if (!f) return false;
  f.write(reinterpret_cast<const char*>(events.data()), static_cast<std::streamsize>(events.size() * sizeof(input_event)));
  return static_cast<bool>(f);
}

namespace {
int64_t event_time_us(const input_event& ev) {
  return static_cast<int64_t>(ev.input_event_sec) * 1000000 + static_cast<int64_t>(ev.input_event_usec);
}
}  // namespace

namespace {
struct ParsedMapping {
  std::array<EventCode, 7> axes{};
  std::array<EventCode, 10> buttons{};
};

ParsedMapping parse_mapping(const EvdevConfig& c, const std::string& source) {
  const std::string p = "teleop.evdev.";
  ParsedMapping m;
  const std::string* axis_text[7] = {&c.vx, &c.vy, &c.vz, &c.wx, &c.wy, &c.wz, &c.gripper_axis};
  const char* axis_key[7] = {"vx", "vy", "vz", "wx", "wy", "wz", "gripper"};
  for (size_t a = 0; a < 7; ++a) {
    const std::string key = p + "axis." + axis_key[a];
    m.axes[a] = parse_event_code(*axis_text[a], key, source);
    if (m.axes[a].valid && m.axes[a].type != EV_ABS && m.axes[a].type != EV_REL)
      throw gap::ConfigError(source, key, "an axis must be ABS_* or REL_*, not \"" + *axis_text[a] + "\"");
  }
  const std::string* button_text[10] = {&c.deadman, &c.gripper_open, &c.gripper_close, &c.gripper_toggle,
                                        &c.episode_start, &c.episode_success, &c.episode_failure,
                                        &c.episode_discard, &c.episode_toggle, &c.quit};
  const char* button_key[10] = {"deadman", "gripper_open", "gripper_close", "gripper_toggle", "episode_start",
                                "episode_success", "episode_failure", "episode_discard", "episode_toggle", "quit"};
  for (size_t b = 0; b < 10; ++b) {
    const std::string key = p + "button." + button_key[b];
    m.buttons[b] = parse_event_code(*button_text[b], key, source);
    if (m.buttons[b].valid && (m.buttons[b].type != EV_KEY || m.buttons[b].invert))
      throw gap::ConfigError(source, key, "a button must be BTN_* or KEY_*, not \"" + *button_text[b] + "\"");
  }
  if (c.abs_range.size() != 2 || c.abs_range[0] >= c.abs_range[1])
    throw gap::ConfigError(source, p + "abs_range", "needs [min, max] with min < max");
  return m;
}
}  // namespace

void EvdevConfig::validate(const std::string& source) const { parse_mapping(*this, source); }

EvdevDevice::EvdevDevice(const EvdevConfig& config) : config_(config) {
  const ParsedMapping m = parse_mapping(config_, "teleop.evdev");
  static_assert(kNumAxes == 7 && kNumButtons == 10, "parse_mapping's tables follow Axis and Button");
  axes_ = m.axes;
  buttons_ = m.buttons;
  for (size_t c = 0; c < abs_range_.size(); ++c) {
    abs_range_[c] = is_hat(static_cast<uint16_t>(c))
                        ? std::array<int32_t, 2>{-1, 1}
                        : std::array<int32_t, 2>{static_cast<int32_t>(config_.abs_range[0]),
                                                 static_cast<int32_t>(config_.abs_range[1])};
  }
  const std::string p = "teleop.evdev.";
  if (config_.device.empty()) throw gap::ConfigError("teleop.evdev", p + "device", "no evdev device given (--device or teleop.evdev.device)");
  struct stat st {};
  const bool regular = ::stat(config_.device.c_str(), &st) == 0 && S_ISREG(st.st_mode);
  const bool txt = config_.device.size() > 4 && config_.device.compare(config_.device.size() - 4, 4, ".txt") == 0;
  const bool script = config_.mode == "script" || (config_.mode == "auto" && regular && txt);
  replay_ = script || config_.mode == "replay" || (config_.mode == "auto" && regular);
  if (script) {
    std::ifstream f(config_.device);
    if (!f) throw std::runtime_error("cannot read input script " + config_.device);
    const std::string text((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    replay_events_ = parse_input_script(text, config_.device);
    name_ = "script " + config_.device;
  } else if (replay_) {
    std::ifstream f(config_.device, std::ios::binary);
    if (!f) throw std::runtime_error("cannot read recorded input " + config_.device);
    const std::string bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    const size_t n = bytes.size() / sizeof(input_event);
    replay_events_.resize(n);
    if (n > 0) std::memcpy(replay_events_.data(), bytes.data(), n * sizeof(input_event));
    if (bytes.size() % sizeof(input_event) != 0) ++counters_.truncated;
    name_ = "replay of " + config_.device;
  } else {
    open_live();
  }
}

EvdevDevice::~EvdevDevice() { close_fd(); }

void EvdevDevice::open_live() {
  fd_ = ::open(config_.device.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
  if (fd_ < 0) throw std::runtime_error("cannot open " + config_.device + ": " + std::strerror(errno));
  if (::isatty(fd_) == 1) {  // a pty carrying recorded records: no line discipline on the bytes
    termios t{};
    if (::tcgetattr(fd_, &t) == 0) {
      ::cfmakeraw(&t);
      ::tcsetattr(fd_, TCSANOW, &t);
    }
  }
  std::array<char, 256> name{};
  if (::ioctl(fd_, EVIOCGNAME(name.size() - 1), name.data()) >= 0) {  // a real evdev device
    name_ = name.data();
    for (const EventCode& a : axes_) {
      input_absinfo info{};
      if (a.valid && a.type == EV_ABS && ::ioctl(fd_, EVIOCGABS(a.code), &info) == 0 && info.maximum > info.minimum) {
        abs_range_[a.code] = {info.minimum, info.maximum};
      }
    }
    if (config_.grab) ::ioctl(fd_, EVIOCGRAB, 1);
  } else {
    name_ = config_.device;
  }
  buffered_ = 0;
}

void EvdevDevice::close_fd() noexcept {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

double EvdevDevice::normalize_abs(uint16_t code, int32_t value) const noexcept {
  const auto& r = abs_range_[code];
  const double center = 0.5 * (static_cast<double>(r[0]) + static_cast<double>(r[1]));
  const double half = 0.5 * (static_cast<double>(r[1]) - static_cast<double>(r[0]));
  return apply_deadzone((static_cast<double>(value) - center) / half, is_hat(code) ? 0.0 : config_.deadzone);
}

void EvdevDevice::handle(const input_event& ev, int64_t now_us, OperatorCommand* cmd) noexcept {
  ++counters_.events;
  if (ev.type == EV_SYN) {
    if (ev.code == SYN_DROPPED) {  // the kernel lost events: start from rest, the operator re-presses
      ++counters_.sync_dropped;
      axis_value_.fill(0.0);
      held_.fill(false);
    }
    return;
  }
  bool accepted = false;
  if (ev.type == EV_ABS || ev.type == EV_REL) {
    for (size_t a = 0; a < axes_.size(); ++a) {
      const EventCode& c = axes_[a];
      if (!c.valid || c.type != ev.type || c.code != ev.code) continue;
      double v = ev.type == EV_ABS ? normalize_abs(ev.code, ev.value)
                                   : apply_deadzone(static_cast<double>(ev.value) / config_.rel_full_scale, config_.deadzone);
      axis_value_[a] = c.invert ? -v : v;
      axis_rel_us_[a] = now_us;
      accepted = true;
    }
  } else if (ev.type == EV_KEY && ev.value >= 0 && ev.value <= 2) {
    for (size_t b = 0; b < buttons_.size(); ++b) {
      const EventCode& c = buttons_[b];
      if (!c.valid || c.code != ev.code) continue;
      accepted = true;
      if (ev.value == 2) continue;  // auto-repeat: activity, no edge
      const bool pressed = ev.value == 1;
      const bool edge_down = pressed && !held_[b];
      const bool edge_up = !pressed && held_[b];
      held_[b] = pressed;
      if (edge_down) {
        switch (static_cast<Button>(b)) {
          case kGripperOpen: cmd->gripper_request = GripperRequest::kOpen; break;
          case kGripperClose: cmd->gripper_request = GripperRequest::kClose; break;
          case kGripperToggle: cmd->gripper_request = GripperRequest::kToggle; break;
          case kEpisodeStart: cmd->push_episode(EpisodeRequest::kStart); break;
          case kEpisodeSuccess: cmd->push_episode(EpisodeRequest::kStopSuccess); break;
          case kEpisodeFailure: cmd->push_episode(EpisodeRequest::kStopFailure); break;
          case kEpisodeDiscard: cmd->push_episode(EpisodeRequest::kDiscard); break;
          case kEpisodeToggle: toggle_pressed_us_ = now_us; break;
          case kQuit: cmd->quit = true; break;
          default: break;
        }
      } else if (edge_up && b == kEpisodeToggle) {
        const bool long_press = static_cast<double>(now_us - toggle_pressed_us_) >= config_.long_press_s * 1e6;
        cmd->push_episode(long_press ? EpisodeRequest::kDiscard : EpisodeRequest::kToggle);
      }
    }
  }
  if (accepted) {
    ++counters_.accepted;
    cmd->last_event_us = now_us;
  } else {
    ++counters_.ignored;
  }
}

void EvdevDevice::read_live(int64_t now_us, OperatorCommand* cmd) noexcept {
  if (fd_ < 0) {
    if (!lost_ || now_us < retry_us_) return;
    try {
      open_live();
      lost_ = false;
      ++counters_.reopens;
    } catch (...) {
      retry_us_ = now_us + static_cast<int64_t>(config_.reopen_s * 1e6);
      return;
    }
  }
  for (;;) {
    const ssize_t n = ::read(fd_, buffer_.data() + buffered_, buffer_.size() - buffered_);
    if (n > 0) {
      buffered_ += static_cast<size_t>(n);
      const size_t whole = buffered_ / sizeof(input_event);
      for (size_t i = 0; i < whole; ++i) {
        input_event ev;
        std::memcpy(&ev, buffer_.data() + i * sizeof(input_event), sizeof ev);
        handle(ev, now_us, cmd);
      }
      const size_t used = whole * sizeof(input_event);
      std::memmove(buffer_.data(), buffer_.data() + used, buffered_ - used);
      buffered_ -= used;
      continue;
    }
    if (n < 0 && (errno == EAGAIN || errno == EINTR)) return;
    if (n == 0 || errno == EIO) {  // the writer closed the stream (FIFO, pty master): the end
      if (buffered_ > 0) ++counters_.truncated;
      buffered_ = 0;
      close_fd();
      finished_ = true;
      axis_value_.fill(0.0);
      held_.fill(false);
      return;
    }
    ++counters_.read_errors;  // ENODEV: unplugged; reopen with backoff
    close_fd();
    lost_ = true;
    retry_us_ = now_us + static_cast<int64_t>(config_.reopen_s * 1e6);
    axis_value_.fill(0.0);
    held_.fill(false);
    return;
  }
}

void EvdevDevice::apply_axes(OperatorCommand* cmd) const noexcept {
  cmd->linear = Eigen::Vector3d(axis_value_[kVx], axis_value_[kVy], axis_value_[kVz]);
  cmd->angular = Eigen::Vector3d(axis_value_[kWx], axis_value_[kWy], axis_value_[kWz]);
  cmd->gripper_velocity = axis_value_[kGripper];
  const bool has_deadman = buttons_[kDeadman].valid;
  cmd->deadman_is_button = has_deadman;
  cmd->deadman = has_deadman ? held_[kDeadman] : true;
  cmd->device_ok = !lost_;
  if (lost_) cmd->deadman = false;
}

void EvdevDevice::poll(int64_t now_us, OperatorCommand* cmd) noexcept {
  if (replay_) {
    if (!replay_started_) {
      replay_started_ = true;
      replay_start_us_ = now_us;
    }
    const int64_t t0 = replay_events_.empty() ? 0 : event_time_us(replay_events_.front());
    while (replay_next_ < replay_events_.size() &&
           event_time_us(replay_events_[replay_next_]) - t0 <= now_us - replay_start_us_) {
      handle(replay_events_[replay_next_++], now_us, cmd);
    }
    finished_ = replay_next_ >= replay_events_.size();
  } else if (!finished_) {
    read_live(now_us, cmd);
  }
  for (size_t a = 0; a < axes_.size(); ++a)  // evdev drops zero REL values: silence is rest
    if (axes_[a].valid && axes_[a].type == EV_REL && now_us - axis_rel_us_[a] > static_cast<int64_t>(config_.rel_timeout_s * 1e6))
      axis_value_[a] = 0.0;
  apply_axes(cmd);
}

}  // namespace gap::teleop
