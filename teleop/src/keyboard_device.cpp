#include "gap/teleop/keyboard_device.hpp"

#include <fcntl.h>
#include <poll.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <stdexcept>

namespace gap::teleop {

void KeyboardConfig::bind(gap::ConfigSchema& s, const std::string& p) {
  s.add(p + "device", &device, {}, "\"\": the controlling terminal; or a tty / pty path");
  s.add(p + "hold_s", &hold_s, 0.05, 5.0,
        "a motion key acts this long after its last press or auto-repeat [s] (above the terminal's repeat delay)");
}

const char* keyboard_help() noexcept {
  return "gap-teleop keyboard: w/s +x/-x  a/d +y/-y  r/f +z/-z  z/x roll  t/g pitch  c/v yaw\n"
         "  space gripper toggle, o open, p close | b begin episode, y success, n failure, u discard\n"
         "  (after a stop, until the next b: y / n relabel that episode, u discards it)\n"
         "  h help, q quit (Ctrl-C too). Hold a key to move; release it and the arm holds.\n";
}

KeyboardDevice::KeyboardDevice(const KeyboardConfig& config) : config_(config) {
  if (config_.device.empty()) {
    if (::isatty(STDIN_FILENO) == 1) {
      fd_ = STDIN_FILENO;
    } else {
      fd_ = ::open("/dev/tty", O_RDWR | O_NOCTTY | O_CLOEXEC);
      own_fd_ = fd_ >= 0;
    }
  } else {
    fd_ = ::open(config_.device.c_str(), O_RDWR | O_NOCTTY | O_CLOEXEC);
    own_fd_ = fd_ >= 0;
  }
  if (fd_ < 0 || ::isatty(fd_) != 1) {
    if (own_fd_) ::close(fd_);
    throw std::runtime_error("the keyboard needs a terminal (" +
                             (config_.device.empty() ? std::string("stdin / /dev/tty") : config_.device) +
                             " is none); run gap-teleop in a terminal or over ssh -t");
  }
  if (::tcgetattr(fd_, &saved_) != 0) throw std::runtime_error(std::string("tcgetattr: ") + std::strerror(errno));
  termios raw = saved_;
  // No line buffering, no echo, no flow control; ISIG stays on so Ctrl-C is SIGINT (the
  // stop handler ends the loop and the destructor restores the terminal).
  raw.c_lflag &= static_cast<tcflag_t>(~(ICANON | ECHO));
  raw.c_iflag &= static_cast<tcflag_t>(~(IXON | ICRNL));
  raw.c_cc[VMIN] = 0;  // read() returns at once with what is there: non-blocking without O_NONBLOCK on a shared stdin
  raw.c_cc[VTIME] = 0;
  if (::tcsetattr(fd_, TCSANOW, &raw) != 0) throw std::runtime_error(std::string("tcsetattr: ") + std::strerror(errno));
  raw_ = true;
}

KeyboardDevice::~KeyboardDevice() {
  restore();
  if (own_fd_ && fd_ >= 0) ::close(fd_);
}

void KeyboardDevice::restore() noexcept {
  if (raw_ && fd_ >= 0) ::tcsetattr(fd_, TCSANOW, &saved_);
  raw_ = false;
}

void KeyboardDevice::handle_key(unsigned char key, int64_t now_us, OperatorCommand* cmd) noexcept {
  ++counters_.events;
  if (escape_state_ == 1) {  // ESC seen: '[' or 'O' starts a sequence (arrows, function keys)
    escape_state_ = (key == '[' || key == 'O') ? 2 : 0;
    if (escape_state_ == 2) return;
  } else if (escape_state_ == 2) {
    if (key >= 0x40 && key <= 0x7e) escape_state_ = 0;  // the final byte
    return;
  }
  if (key == 0x1b) {
    escape_state_ = 1;
    ++counters_.ignored;
    return;
  }
  const unsigned char k = (key >= 'A' && key <= 'Z') ? static_cast<unsigned char>(key - 'A' + 'a') : key;
  static constexpr char kAxisKeys[6][2] = {{'w', 's'}, {'a', 'd'}, {'r', 'f'}, {'z', 'x'}, {'t', 'g'}, {'c', 'v'}};
  for (size_t a = 0; a < 6; ++a) {
    if (k == kAxisKeys[a][0] || k == kAxisKeys[a][1]) {
      axis_value_[a] = k == kAxisKeys[a][0] ? 1.0 : -1.0;
      axis_until_us_[a] = now_us + static_cast<int64_t>(config_.hold_s * 1e6);
      ++counters_.accepted;
      cmd->last_event_us = now_us;
      return;
    }
  }
  bool known = true;
  switch (k) {
    case ' ': cmd->gripper_request = GripperRequest::kToggle; break;
    case 'o': cmd->gripper_request = GripperRequest::kOpen; break;
    case 'p': cmd->gripper_request = GripperRequest::kClose; break;
    case 'b': cmd->push_episode(EpisodeRequest::kStart); break;
    case 'y': cmd->push_episode(EpisodeRequest::kStopSuccess); break;
    case 'n': cmd->push_episode(EpisodeRequest::kStopFailure); break;
    case 'u': cmd->push_episode(EpisodeRequest::kDiscard); break;
    case 'q':
    case 0x03:  // Ctrl-C where the terminal does not signal
    case 0x04:  // Ctrl-D
      cmd->quit = true;
      break;
    case 'h': std::fputs(keyboard_help(), stderr); break;
    default: known = false;
  }
  if (known) {
    ++counters_.accepted;
    cmd->last_event_us = now_us;
  } else {
    ++counters_.ignored;
  }
}

void KeyboardDevice::poll(int64_t now_us, OperatorCommand* cmd) noexcept {
  if (!finished_) {
    unsigned char buf[64];
    for (;;) {
      const ssize_t n = ::read(fd_, buf, sizeof buf);
      if (n > 0) {
        for (ssize_t i = 0; i < n; ++i) handle_key(buf[i], now_us, cmd);
        continue;
      }
      if (n < 0 && (errno == EAGAIN || errno == EINTR)) break;
      if (n < 0) {  // EIO: the terminal went away (ssh closed, pty master closed)
        ++counters_.read_errors;
        finished_ = true;
        axis_value_.fill(0.0);
        cmd->device_ok = false;
      }
      break;  // n == 0: nothing pending (VMIN = 0), or a hang-up: poll() tells
    }
    pollfd pfd{fd_, POLLIN, 0};
    if (!finished_ && ::poll(&pfd, 1, 0) > 0 && (pfd.revents & (POLLHUP | POLLERR | POLLNVAL)) != 0) {
      ++counters_.read_errors;  // the terminal hung up (ssh closed, pty master closed)
      finished_ = true;
      axis_value_.fill(0.0);
      cmd->device_ok = false;
    }
  }
  for (size_t a = 0; a < 6; ++a)
    if (now_us > axis_until_us_[a]) axis_value_[a] = 0.0;
  cmd->linear = Eigen::Vector3d(axis_value_[0], axis_value_[1], axis_value_[2]);
  cmd->angular = Eigen::Vector3d(axis_value_[3], axis_value_[4], axis_value_[5]);
  cmd->gripper_velocity = 0.0;
  cmd->deadman = !finished_;
  cmd->deadman_is_button = false;
}

}  // namespace gap::teleop
