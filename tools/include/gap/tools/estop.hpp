#pragma once
/// @file estop.hpp
/// gap-estop: the operator's e-stop from a terminal. An engage (estop_t.engage = true) is
/// repeated for a while so that a lost datagram does not matter; with authentication on it is
/// accepted unsigned (fail-safe, docs/auth.md). A release is signed with the robot's key when
/// one is given, resent until the stack shows it released (SERVO_STATUS / ARM_STATE), and
/// never resent after someone else engaged.

#include <cstdint>
#include <string>

namespace gap::tools {

struct EstopOptions {
  bool release = false;        ///< false: engage
  std::string lcm_url;         ///< resolved URL (gap::resolve_lcm_url)
  std::string key_file;        ///< sign with this key ("" : $GAP_AUTH's, if set, else unsigned)
  std::string sender;          ///< sender id when signing ("" : $GAP_AUTH_SENDER, else "gap-estop")
  std::string reason = "operator";
  double rate_hz = 20.0;       ///< engage: messages per second ...
  double duration_s = 1.0;     ///< ... for this long (at least one message)
  double wait_s = 2.0;         ///< release: how long to wait for the stack to show it released
  double resend_s = 0.25;      ///< release: resend this often until then
};

/// What the bus showed after the messages went out.
struct EstopOutcome {
  int64_t sent = 0;            ///< messages published
  bool signed_messages = false;
  bool heard_servo = false;    ///< a SERVO_STATUS arrived after the first message
  bool heard_arm = false;      ///< an ARM_STATE arrived after the first message
  bool servo_estop = false;    ///< the newest such SERVO_STATUS is in STATE_ESTOP
  bool arm_estop = false;      ///< the newest such ARM_STATE has FAULT_ESTOP
  bool confirmed = false;      ///< engage: servo or arm stopped; release: all heard released
  std::string interrupted_by;  ///< release: an engage from this source arrived; resending stopped
  std::string summary;         ///< one line for the operator
};

/// Publishes the engage or the release and watches the bus (docs/auth.md, "gap-estop").
/// @throws ConfigError for a refused key file or sender id; LcmError if LCM cannot start.
EstopOutcome send_estop(const EstopOptions& options);

}  // namespace gap::tools
