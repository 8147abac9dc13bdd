// gap-estop: engage (or, signed, release) the e-stop from a terminal (docs/auth.md).
#include <cstdio>
#include <stdexcept>

#include "gap/common/app.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/tools/estop.hpp"

int main(int argc, char** argv) {
  CLI::App app{"gap-estop: the operator's e-stop on the bus (ESTOP).\n"
               "  gap-estop                                     engage: stops gap-servo, gap-sim and the drivers;\n"
               "                                                repeated (--rate, --duration) so a lost datagram\n"
               "                                                does not matter; accepted from anyone, no key needed\n"
               "  gap-estop --release --key FILE --sender NAME  release, signed with the robot's key: a stack with\n"
               "                                                [auth] refuses an unsigned one; resent until the\n"
               "                                                stack shows it released (exit 1 if it does not)\n"
               "The software stop needs the PC, the network and the processes alive: it is not a hardware\n"
               "emergency stop (docs/real-arm.md, \"Safety checklist\").",
               "gap-estop"};
  gap::tools::EstopOptions o;
  std::string url;
  app.add_flag("--release", o.release, "Release the e-stop instead of engaging it");
  app.add_option("--key", o.key_file, "Sign with this key file (gap-keygen; mode 0600)");
  app.add_option("--sender", o.sender, "Sender id to sign as (default: $GAP_AUTH_SENDER, else gap-estop)");
  app.add_option("--reason", o.reason, "estop_t.reason")->capture_default_str();
  app.add_option("--rate", o.rate_hz, "Engage: messages per second")->check(CLI::Range(1.0, 1000.0))->capture_default_str();
  app.add_option("--duration", o.duration_s, "Engage: seconds to repeat it")->check(CLI::Range(0.0, 60.0))->capture_default_str();
  app.add_option("--wait", o.wait_s, "Release: seconds to wait for the stack to show it released")
      ->check(CLI::Range(0.1, 60.0))->capture_default_str();
  app.add_option("--lcm-url", url, "LCM URL (default: $LCM_DEFAULT_URL, else gap-stack's default)");
  return gap::run_main(app, argc, argv, [&]() -> int {
    o.lcm_url = gap::resolve_lcm_url(url);
    const gap::tools::EstopOutcome r = gap::tools::send_estop(o);
    if (o.release && !r.confirmed) throw std::runtime_error(r.summary);
    std::printf("%s\n", r.summary.c_str());
    if (!o.release && !r.confirmed) std::fprintf(stderr, "gap-estop: warning: the stop is not confirmed\n");
    return 0;
  });
}
