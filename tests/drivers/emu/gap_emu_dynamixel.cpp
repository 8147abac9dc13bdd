// gap-emu-dynamixel: an emulated bus of X-series Dynamixel servos (Protocol 2.0) on a pty, for
// bring-up and tests without hardware. Faults are injected by typing commands on stdin.
#include <poll.h>
#include <unistd.h>

#include <CLI/CLI.hpp>

#include <csignal>
#include <cstdio>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "dynamixel_bus_emulator.hpp"
#include "gap/common/app.hpp"

namespace {

using namespace gap::drivers;

struct Options {
  std::string link = "/tmp/gap-emu-dynamixel";
  std::vector<int> ids = {1, 2, 3, 4, 5, 6, 7};
  std::vector<double> start;
  emu::DynamixelEmulatorOptions emulator;
  bool wire = false;
  int baud = 4000000;
};

// One stdin line: a fault to inject or clear, or "show". @return false for "quit".
bool handle_command(emu::DynamixelBusEmulator& bus, const std::vector<int>& ids, const std::string& line) {
  std::istringstream in(line);
  std::string cmd;
  int id = 0, n = 0;
  double q = 0.0;
  in >> cmd;
  const auto u8 = [](int v) { return static_cast<uint8_t>(v); };
  if (cmd == "drop" && in >> id >> n) bus.drop_replies(u8(id), n);
  else if (cmd == "crc" && in >> id >> n) bus.corrupt_crc(u8(id), n);
  else if (cmd == "hwerror" && in >> id >> n) bus.set_hardware_error(u8(id), u8(n));
  else if (cmd == "stuck" && in >> id >> n) bus.set_stuck(u8(id), n != 0);
  else if (cmd == "pos" && in >> id >> q) bus.set_position(u8(id), q);
  else if (cmd == "vel" && in >> id >> q) bus.set_velocity(u8(id), q);  // a push by hand
  else if (cmd == "quit") return false;
  else if (cmd == "show" || cmd.empty()) {
    for (int i : ids) {
      const auto v = bus.view(u8(i));
      std::fprintf(stderr, "  id %d torque %d mode %d q %+.4f goal %d hwerr 0x%02x reboots %d\n", i, v.torque, v.mode, v.q,
                   v.goal_position, v.hardware_error, v.reboots);
    }
  } else {
    std::fprintf(stderr, "gap-emu-dynamixel: unknown command '%s'\n", line.c_str());
  }
  return true;
}

// Answer the bus and read fault commands from stdin, until SIGINT / SIGTERM or "quit".
void serve(emu::DynamixelBusEmulator& bus, const std::vector<int>& ids) {
  bool stdin_open = true;
  while (!gap::stop_requested()) {
    bus.poll(1000);
    if (!stdin_open) continue;
    pollfd p{STDIN_FILENO, POLLIN, 0};
    if (::poll(&p, 1, 0) <= 0) continue;
    std::string line;
    if (!std::getline(std::cin, line)) {
      stdin_open = false;
      continue;
    }
    if (!handle_command(bus, ids, line)) break;
  }
}

int run(Options o) {
  if (o.wire) o.emulator.baud = o.baud;
  std::vector<emu::EmuServo> servos;
  for (size_t i = 0; i < o.ids.size(); ++i)
    servos.push_back({static_cast<uint8_t>(o.ids[i]), i < o.start.size() ? o.start[i] : 0.0});
  gap::install_stop_signal_handlers();
  emu::DynamixelBusEmulator bus(servos, o.emulator);
  std::string slave;
  try {
    slave = bus.open_pty(o.link);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gap-emu-dynamixel: %s\n", e.what());
    return 1;
  }
  std::fprintf(stderr, "gap-emu-dynamixel: %zu servos on %s -> %s%s\n", servos.size(), o.link.c_str(), slave.c_str(),
               o.wire ? " (simulating wire time)" : "");
  serve(bus, o.ids);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-emu-dynamixel: emulated X-series Dynamixel servos on a pty; point "
               "gap-driver-serial at bus.port = the --link path.\n"
               "stdin commands (by servo id): drop ID N | crc ID N | hwerror ID BITS | stuck ID 0/1 | "
               "pos ID RAD | vel ID RAD_PER_S | show | quit  (N < 0: until cleared; BITS e.g. 4 = overheating, 32 = overload)",
               "gap-emu-dynamixel"};
  Options o;
  app.add_option("--link", o.link, "symlink to the pty slave")->capture_default_str();
  app.add_option("--ids", o.ids, "servo ids")->delimiter(',')->capture_default_str();
  app.add_option("--start", o.start, "starting angles [rad]")->delimiter(',');
  app.add_flag("--simulate-wire", o.wire, "wait out each exchange's wire time at --baud");
  app.add_option("--baud", o.baud, "bit/s for --simulate-wire")->capture_default_str();
  app.add_option("--return-delay-us", o.emulator.return_delay_us, "servo return delay [us]")->capture_default_str();
  return gap::run_main(app, argc, argv, [&] { return run(o); });
}
