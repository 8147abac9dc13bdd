// gap-estop (estop.hpp): engage or release the e-stop from a terminal.
#include "gap/tools/estop.hpp"

#include <unistd.h>

#include <gap/arm_state_t.hpp>
#include <gap/estop_t.hpp>
#include <gap/servo_status_t.hpp>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>

#include "gap/auth/auth.hpp"
#include "gap/common/channels.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/config.hpp"
#include "gap/common/lcm_node.hpp"

namespace gap::tools {

namespace {

std::string env_or_empty(const char* name) {
  const char* v = std::getenv(name);
  return v != nullptr ? std::string(v) : std::string();
}

/// The signing context: --key (with $GAP_AUTH's timing if set), else $GAP_AUTH, else none
/// (unsigned: enough for an engage, and for a release on a stack without [auth]).
std::shared_ptr<auth::Context> signing_context(const EstopOptions& o) {
  const std::string env_policy = env_or_empty(auth::kPolicyEnv);
  if (o.key_file.empty() && env_policy.empty()) {
    if (!o.sender.empty()) throw ConfigError("--sender", "", "a sender id signs with a key: give --key FILE too");
    return nullptr;
  }
  const std::string where = o.key_file.empty() ? std::string("$") + auth::kPolicyEnv : std::string("--key");
  try {
    const std::string key = o.key_file.empty() ? std::string() : std::filesystem::absolute(o.key_file).string();
    auth::Policy p = auth::Policy::parse(env_policy.empty() ? "key_file=" + key : env_policy);
    if (!key.empty()) p.key_file = key;
    p.status_us = 0;  // a tool that lives for seconds has no AUTH_STATUS to publish
    std::string sender = o.sender;
    if (sender.empty()) sender = env_or_empty(auth::kSenderEnv);
    if (sender.empty()) sender = "gap-estop";
    if (!auth::valid_sender_id(sender))
      throw ConfigError("--sender", "", "'" + sender + "' is not a sender id: 1-15 characters of A-Z a-z 0-9 _ . -");
    auto keys = std::make_shared<auth::KeyRing>(p.key_file, p.grace_us);
    return std::make_shared<auth::Context>(std::move(p), std::move(keys), std::move(sender));
  } catch (const auth::AuthError& e) {
    throw ConfigError(where, "", e.what());
  }
}

std::string host_name() {
  char h[64] = {};
  if (::gethostname(h, sizeof h - 1) != 0) return "?";
  return h;
}

}  // namespace

EstopOutcome send_estop(const EstopOptions& o) {
  auto context = signing_context(o);  // key problems before anything goes on the bus
  LcmNode node(o.lcm_url, context);
  Publisher<estop_t> pub(node, channels::kEstop);
  LatestSubscription<servo_status_t> servo(node, channels::kServoStatus);
  LatestSubscription<arm_state_t> arm(node, channels::kArmState);
  QueuedSubscription<estop_t> others(node, channels::kEstop, 64);

  EstopOutcome out;
  out.signed_messages = pub.signs();
  // Our own messages come back over udpm: this source tells them from anyone else's.
  const std::string source = "gap-estop@" + host_name() + ":" + std::to_string(::getpid());
  estop_t msg{};
  msg.engage = !o.release;
  msg.source = source;
  msg.reason = o.reason;

  int64_t first_us = 0;
  auto send = [&] {
    msg.utime = wall_us();
    if (pub.publish(&msg) == 0) ++out.sent;
    if (first_us == 0) first_us = monotonic_us();
  };
  // What the stack shows, from messages that arrived after our first one.
  int64_t servo_at = 0, arm_at = 0;
  servo.on_message([&](const servo_status_t& s) {
    servo_at = monotonic_us();
    out.servo_estop = s.state == servo_status_t::STATE_ESTOP;
  });
  arm.on_message([&](const arm_state_t& s) {
    arm_at = monotonic_us();
    out.arm_estop = (s.fault_flags & arm_state_t::FAULT_ESTOP) != 0;
  });
  auto observe = [&] {
    out.heard_servo = first_us > 0 && servo_at > first_us;
    out.heard_arm = first_us > 0 && arm_at > first_us;
  };
  auto pump_until = [&](int64_t until_us) {
    for (int64_t now = monotonic_us(); now < until_us; now = monotonic_us())
      node.handle_for(static_cast<int>(std::max<int64_t>(1, std::min<int64_t>(20, (until_us - now) / 1000))));
  };

  const std::string url_note = " on " + node.url();
  if (!o.release) {
    const double rate = std::max(o.rate_hz, 0.1);
    const auto n = std::max<int64_t>(1, static_cast<int64_t>(o.duration_s * rate + 0.5));
    const auto period_us = static_cast<int64_t>(1e6 / rate);
    const int64_t t0 = monotonic_us();
    for (int64_t i = 0; i < n; ++i) {
      pump_until(t0 + i * period_us);
      send();
    }
    pump_until(monotonic_us() + 200000);  // the stack's answer to the last one
    observe();
    out.confirmed = (out.heard_servo && out.servo_estop) || (out.heard_arm && out.arm_estop);
    out.summary = "ESTOP engage sent " + std::to_string(out.sent) + " times" + url_note + ": ";
    if (!out.heard_servo && !out.heard_arm)
      out.summary += "nothing on the bus confirms it (no SERVO_STATUS or ARM_STATE heard: is this the stack's --lcm-url?)";
    else
      out.summary += std::string(out.heard_servo ? (out.servo_estop ? "gap-servo in ESTOP" : "gap-servo NOT in ESTOP")
                                                 : "no SERVO_STATUS") +
                     ", " + (out.heard_arm ? (out.arm_estop ? "ARM_STATE FAULT_ESTOP" : "ARM_STATE without FAULT_ESTOP")
                                           : "no ARM_STATE");
    return out;
  }

  // Release: resend until everything heard shows it released, but never after an engage from
  // anyone else (resending would cancel their stop).
  const int64_t deadline = monotonic_us() + static_cast<int64_t>(o.wait_s * 1e6);
  const auto resend_us = static_cast<int64_t>(std::max(o.resend_s, 0.01) * 1e6);
  int64_t next = 0;
  estop_t seen{};
  while (monotonic_us() < deadline) {
    if (next == 0 || monotonic_us() >= next) {
      send();
      next = monotonic_us() + resend_us;
    }
    pump_until(std::min(deadline, monotonic_us() + 20000));
    while (others.pop_into(&seen))
      if (seen.engage && seen.source != source) out.interrupted_by = seen.source.empty() ? "?" : seen.source;
    if (!out.interrupted_by.empty()) break;
    observe();
    const bool released = (out.heard_servo || out.heard_arm) && !(out.heard_servo && out.servo_estop) &&
                          !(out.heard_arm && out.arm_estop);
    // A status computed before the release arrived still shows the stop: wait for one after.
    if (released && std::max(servo_at, arm_at) > first_us + 50000) {
      out.confirmed = true;
      break;
    }
  }
  out.summary = std::string("ESTOP release") + (out.signed_messages ? " (signed as '" + context->sender() + "')" : " (unsigned)") +
                " sent " + std::to_string(out.sent) + " times" + url_note + ": ";
  if (out.confirmed) {
    out.summary += "released (" + std::string(out.heard_servo ? "gap-servo out of ESTOP" : "") +
                   (out.heard_servo && out.heard_arm ? ", " : "") + (out.heard_arm ? "ARM_STATE without FAULT_ESTOP" : "") + ")";
  } else if (!out.interrupted_by.empty()) {
    out.summary += "an ESTOP engage from " + out.interrupted_by + " arrived meanwhile; not releasing";
  } else if (!out.heard_servo && !out.heard_arm) {
    out.summary += "nothing on the bus confirms it (no SERVO_STATUS or ARM_STATE heard: is this the stack's --lcm-url?)";
  } else {
    char waited[32];
    std::snprintf(waited, sizeof waited, "%.1f", o.wait_s);
    out.summary += std::string("still stopped after ") + waited + " s (" +
                   (out.servo_estop ? "gap-servo in ESTOP" : "") + (out.servo_estop && out.arm_estop ? ", " : "") +
                   (out.arm_estop ? "ARM_STATE FAULT_ESTOP" : "") + ")" +
                   (out.signed_messages ? ": is this key the robot's and this sender allowed on ESTOP? (AUTH_STATUS, docs/auth.md)"
                                        : ": with [auth] on, a release needs --key FILE (docs/auth.md)");
  }
  return out;
}

}  // namespace gap::tools
