#include "mit_bus_emulator.hpp"

#include <linux/can/error.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace gap::drivers::emu {

namespace {
/// Send one frame; if the socket buffer is full, wait for room (a real bus does not lose
/// frames because the host is slow, so neither does the emulator).
void send_frame(int fd, const can_frame& f) {
  for (int attempt = 0; attempt < 100; ++attempt) {
    if (::send(fd, &f, sizeof f, MSG_NOSIGNAL | MSG_DONTWAIT) >= 0) return;
    if (errno != EAGAIN && errno != EINTR) return;
    pollfd p{fd, POLLOUT, 0};
    ::poll(&p, 1, 10);
  }
}
}  // namespace

MitBusEmulator::MitBusEmulator(std::vector<EmuActuator> actuators, double dt_s) : dt_(dt_s) {
  for (auto& a : actuators) {
    State s;
    s.spec = a;
    s.v.q = a.q0;
    act_.push_back(s);
  }
}

MitBusEmulator::~MitBusEmulator() {
  if (fd_ >= 0) ::close(fd_);
}

void MitBusEmulator::attach(int fd) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (fd_ >= 0) ::close(fd_);
  fd_ = fd;
}

double MitBusEmulator::gravity_on(const State& s) const {
  if (dyn_ == nullptr) return 0.0;
  const auto i = static_cast<int>(&s - act_.data());
  if (i >= dyn_->num_joints()) return 0.0;
  gap::JointVector q(dyn_->num_joints()), g;
  for (int k = 0; k < dyn_->num_joints(); ++k) q[k] = act_[static_cast<size_t>(k)].v.q;
  dyn_->gravity(q, &g);
  return g[i];
}

void MitBusEmulator::step(State& s, const mit::Command& c) {
  const mit::ActuatorModel& m = s.spec.model;
  double tau = 0.0;
  if (s.v.enabled) {
    tau = c.kp * (c.p - s.v.q) + c.kd * (c.v - s.v.dq) + c.tau;
    tau = std::clamp(tau, -m.t_max, m.t_max);
  }
  s.v.tau = tau;
  const double g = gravity_on(s);  // the other joints move little within one step
  s.v.gravity = g;
  if (s.stuck || (brakes_ && !s.v.enabled)) {
    s.v.dq = 0.0;
    return;
  }
  // Semi-implicit Euler in substeps: stable for the stiffest gains the codec can carry.
  constexpr int kSub = 10;
  const double h = dt_ / kSub;
  for (int k = 0; k < kSub; ++k) {
    double t = 0.0;
    if (s.v.enabled) t = std::clamp(c.kp * (c.p - s.v.q) + c.kd * (c.v - s.v.dq) + c.tau, -m.t_max, m.t_max);
    const double acc = (t - g - s.spec.friction * s.v.dq) / s.spec.inertia;
    s.v.dq += acc * h;
    s.v.q += s.v.dq * h;
    if (s.v.q <= s.spec.lower || s.v.q >= s.spec.upper) {  // resting on a hard stop
      s.v.q = std::clamp(s.v.q, s.spec.lower, s.spec.upper);
      s.v.dq = 0.0;
    }
  }
}

void MitBusEmulator::set_gravity(const gap::Dynamics& dyn) {
  std::lock_guard<std::mutex> lock(mutex_);
  dyn_ = std::make_unique<gap::Dynamics>(dyn);
}

void MitBusEmulator::set_brakes(bool on) {
  std::lock_guard<std::mutex> lock(mutex_);
  brakes_ = on;
}

void MitBusEmulator::advance(double seconds) {
  std::lock_guard<std::mutex> lock(mutex_);
  const mit::Command limp{};
  const auto steps = static_cast<int>(std::lround(seconds / dt_));
  for (int k = 0; k < steps; ++k)
    for (State& s : act_)
      if (!s.v.enabled) step(s, limp);  // enabled ones move with their command frames
}

void MitBusEmulator::reply(State& s) {
  if (bus_off_) return;
  if (pending_error_frame_ || pending_bus_off_) {
    can_frame e{};
    e.can_id = CAN_ERR_FLAG | (pending_bus_off_ ? CAN_ERR_BUSOFF : CAN_ERR_CRTL);
    e.can_dlc = CAN_ERR_DLC;
    if (!pending_bus_off_) e.data[1] = CAN_ERR_CRTL_RX_WARNING;
    send_frame(fd_, e);
    if (pending_bus_off_) bus_off_ = true;
    pending_error_frame_ = pending_bus_off_ = false;
    if (bus_off_) return;
  }
  if (s.drop != 0) {
    if (s.drop > 0) --s.drop;
    return;
  }
  mit::Reply r;
  r.id = static_cast<uint8_t>(s.spec.can_id & 0xFF);
  r.p = s.v.q;
  r.v = s.v.dq;
  r.tau = s.v.tau;
  r.temperature = 35;
  r.error = s.error;
  r.enabled = s.v.enabled;
  can_frame f{};
  mit::pack_reply(s.spec.model, s.spec.master_id, r, &f);
  if (s.corrupt != 0) {
    if (s.corrupt > 0) --s.corrupt;
    f.data[0] ^= 0xA5;
  }
  send_frame(fd_, f);
}

void MitBusEmulator::handle(const can_frame& f) {
  for (State& s : act_) {
    if ((f.can_id & CAN_SFF_MASK) != s.spec.can_id) continue;
    mit::Special sp;
    if (mit::is_special(f, &sp)) {
      switch (sp) {
        case mit::Special::kEnter:
          if (!s.v.enabled) s.since_enter = 0;
          s.v.enabled = s.error == 0 || s.spec.model.layout != mit::ReplyLayout::kDamiao;
          ++s.v.enters;
          break;
        case mit::Special::kExit:
          s.v.enabled = false;
          ++s.v.exits;
          break;
        case mit::Special::kZero:
          s.v.q = 0.0;
          ++s.v.zeros;
          break;
        case mit::Special::kClearError:
          s.error = 0;
          ++s.v.clears;
          break;
      }
      reply(s);
      return;
    }
    mit::Command c;
    if (!mit::unpack_command(s.spec.model, f, &c)) return;
    ++s.v.commands;
    s.v.last = c;
    if (s.v.enabled && c.kp > 0.0) {
      s.v.max_abs_p_cmd_enabled = std::max(s.v.max_abs_p_cmd_enabled, std::fabs(c.p));
      if (s.since_enter < 50) s.v.max_jump_on_enable = std::max(s.v.max_jump_on_enable, std::fabs(c.p - s.v.q));
    }
    if (s.v.enabled) ++s.since_enter;
    s.v.max_abs_tau_ff = std::max(s.v.max_abs_tau_ff, std::fabs(c.tau));
    step(s, c);
    reply(s);
    return;
  }
}

int MitBusEmulator::poll(int64_t timeout_us) {
  int fd;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    fd = fd_;
  }
  if (fd < 0) return 0;
  pollfd p{fd, POLLIN, 0};
  const int r = ::poll(&p, 1, static_cast<int>(std::max<int64_t>(timeout_us / 1000, 1)));
  if (r <= 0) return 0;
  int handled = 0;
  for (;;) {
    can_frame f{};
    const ssize_t n = ::recv(fd, &f, sizeof f, MSG_DONTWAIT);
    if (n == 0) return -1;
    if (n < 0) {
      if (errno == EAGAIN || errno == EINTR) break;
      return -1;
    }
    if (n != static_cast<ssize_t>(sizeof f)) continue;
    std::lock_guard<std::mutex> lock(mutex_);
    handle(f);
    ++handled;
  }
  return handled;
}

void MitBusEmulator::serve() {
  while (!stop_.load()) {
    if (poll(2000) < 0) break;
  }
}

void MitBusEmulator::drop_replies(int i, int n) {
  std::lock_guard<std::mutex> lock(mutex_);
  act_.at(static_cast<size_t>(i)).drop = n;
}
void MitBusEmulator::corrupt_replies(int i, int n) {
  std::lock_guard<std::mutex> lock(mutex_);
  act_.at(static_cast<size_t>(i)).corrupt = n;
}
void MitBusEmulator::send_error_frame() {
  std::lock_guard<std::mutex> lock(mutex_);
  pending_error_frame_ = true;
}
void MitBusEmulator::bus_off() {
  std::lock_guard<std::mutex> lock(mutex_);
  pending_bus_off_ = true;
}
void MitBusEmulator::clear_bus_off() {
  std::lock_guard<std::mutex> lock(mutex_);
  bus_off_ = false;
  pending_bus_off_ = false;
}
void MitBusEmulator::set_stuck(int i, bool stuck) {
  std::lock_guard<std::mutex> lock(mutex_);
  act_.at(static_cast<size_t>(i)).stuck = stuck;
}
void MitBusEmulator::set_motor_error(int i, int code) {
  std::lock_guard<std::mutex> lock(mutex_);
  State& s = act_.at(static_cast<size_t>(i));
  s.error = code;
  if (code != 0 && s.spec.model.layout == mit::ReplyLayout::kDamiao) s.v.enabled = false;
}
void MitBusEmulator::set_position(int i, double q) {
  std::lock_guard<std::mutex> lock(mutex_);
  State& s = act_.at(static_cast<size_t>(i));
  s.v.q = q;
  s.v.dq = 0.0;
}

EmuActuatorView MitBusEmulator::view(int i) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return act_.at(static_cast<size_t>(i)).v;
}

int listen_seqpacket(const std::string& path) {
  sockaddr_un addr{};
  if (path.empty() || path.size() >= sizeof addr.sun_path) throw std::runtime_error("bad socket path: " + path);
  const int fd = ::socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0);
  if (fd < 0) throw std::runtime_error(std::string("socket: ") + std::strerror(errno));
  ::unlink(path.c_str());
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) < 0 || ::listen(fd, 4) < 0) {
    const int e = errno;
    ::close(fd);
    throw std::runtime_error("listen on " + path + ": " + std::strerror(e));
  }
  return fd;
}

}  // namespace gap::drivers::emu
