// gap-emu-can: an MIT-mode actuator bus on a SOCK_SEQPACKET Unix socket, for bring-up and
// tests without hardware. Faults are injected by typing commands on stdin (see --help).
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <CLI/CLI.hpp>

#include <csignal>
#include <cstdio>
#include <iostream>
#include <memory>
#include <stdexcept>
#include <sstream>
#include <string>
#include <vector>

#include "gap/common/app.hpp"
#include "gap/common/dynamics.hpp"
#include "mit_bus_emulator.hpp"

namespace {

using namespace gap::drivers;

struct Options {
  std::string path = "/tmp/gap-emu-can.sock";
  std::vector<int> ids = {1, 2, 3, 4, 5, 6};
  std::vector<int> master_ids;
  std::string model = "AK80-9";
  std::vector<double> start;
  int gripper_id = 0;
  bool no_gravity = false;
  std::string robot;  // "" = gap::default_robot_path()
};

// One actuator per id (the model's ranges; reply id and start position where given), and an
// AK60-6 gripper if asked for.
std::vector<emu::EmuActuator> actuators(const Options& o, const mit::ActuatorModel& m) {
  std::vector<emu::EmuActuator> acts;
  for (size_t i = 0; i < o.ids.size(); ++i) {
    emu::EmuActuator a;
    a.can_id = static_cast<uint32_t>(o.ids[i]);
    a.master_id = i < o.master_ids.size() ? static_cast<uint32_t>(o.master_ids[i]) : 0u;
    a.model = m;
    a.q0 = i < o.start.size() ? o.start[i] : 0.0;
    acts.push_back(a);
  }
  if (o.gripper_id > 0) {
    emu::EmuActuator g;
    g.can_id = static_cast<uint32_t>(o.gripper_id);
    g.model = *mit::find_model("AK60-6");
    acts.push_back(g);
  }
  return acts;
}

// One stdin line: a fault to inject or clear, or "show". @return false for "quit".
bool handle_command(emu::MitBusEmulator& bus, const std::vector<emu::EmuActuator>& acts, const std::string& line) {
  std::istringstream in(line);
  std::string cmd;
  int i = 0;
  int n = 0;
  double q = 0.0;
  in >> cmd;
  try {
    if (cmd == "drop" && in >> i >> n) bus.drop_replies(i, n);
    else if (cmd == "corrupt" && in >> i >> n) bus.corrupt_replies(i, n);
    else if (cmd == "errorframe") bus.send_error_frame();
    else if (cmd == "busoff") bus.bus_off();
    else if (cmd == "busok") bus.clear_bus_off();
    else if (cmd == "stuck" && in >> i >> n) bus.set_stuck(i, n != 0);
    else if (cmd == "error" && in >> i >> n) bus.set_motor_error(i, n);
    else if (cmd == "pos" && in >> i >> q) bus.set_position(i, q);
    else if (cmd == "quit") return false;
    else if (cmd == "show" || cmd.empty()) {
      for (int k = 0; k < bus.size(); ++k) {
        const auto v = bus.view(k);
        std::fprintf(stderr, "  [%d] id %u %s q %+.4f dq %+.4f tau %+.3f cmds %lld\n", k, acts[static_cast<size_t>(k)].can_id,
                     v.enabled ? "on " : "off", v.q, v.dq, v.tau, static_cast<long long>(v.commands));
      }
    } else {
      std::fprintf(stderr, "gap-emu-can: unknown command '%s'\n", line.c_str());
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gap-emu-can: %s\n", e.what());
  }
  return true;
}

// Accept one driver at a time on the listening socket, answer its frames, and read fault
// commands from stdin, until SIGINT / SIGTERM or "quit".
void serve(int lfd, emu::MitBusEmulator& bus, const std::vector<emu::EmuActuator>& acts) {
  bool connected = false;
  bool stdin_open = true;
  while (!gap::stop_requested()) {
    pollfd p[2] = {{lfd, POLLIN, 0}, {stdin_open ? STDIN_FILENO : -1, POLLIN, 0}};
    if (!connected) {
      if (::poll(p, 2, 100) <= 0) continue;
    } else {
      const int r = bus.poll(1000);
      if (r < 0) {
        if (gap::stop_requested()) break;  // the signal interrupted the poll
        std::fprintf(stderr, "gap-emu-can: driver disconnected\n");
        connected = false;
      }
      if (::poll(p, 2, 0) <= 0) continue;
    }
    if ((p[0].revents & POLLIN) != 0) {
      const int c = ::accept(lfd, nullptr, nullptr);
      if (c >= 0) {
        bus.attach(c);
        connected = true;
        std::fprintf(stderr, "gap-emu-can: driver connected\n");
      }
    }
    if ((p[1].revents & (POLLIN | POLLHUP)) != 0) {
      std::string line;
      if (!std::getline(std::cin, line)) {
        stdin_open = false;  // /dev/null under gap-launch: faults only by hand
        continue;
      }
      if (!handle_command(bus, acts, line)) break;
    }
  }
}

int run(const Options& o) {
  const mit::ActuatorModel* m = mit::find_model(o.model);
  if (m == nullptr) {
    std::fprintf(stderr, "gap-emu-can: unknown model %s (known: %s)\n", o.model.c_str(), mit::model_names());
    return 2;
  }
  std::vector<emu::EmuActuator> acts = actuators(o, *m);
  // The arm feels its weight (as a real one does): the first joints of the robot
  // description, resting on joint stops at its limits when limp.
  std::unique_ptr<gap::Dynamics> dyn;
  if (!o.no_gravity) {
    try {
      const gap::RobotModel model = gap::RobotModel::load(o.robot.empty() ? gap::default_robot_path() : o.robot);
      if (static_cast<int>(o.ids.size()) != model.num_joints())
        throw std::runtime_error(std::to_string(o.ids.size()) + " ids, but the robot has " +
                                 std::to_string(model.num_joints()) + " joints (or pass --no-gravity)");
      for (int i = 0; i < model.num_joints(); ++i) {
        acts[static_cast<size_t>(i)].lower = model.joint(i).limits.lower;
        acts[static_cast<size_t>(i)].upper = model.joint(i).limits.upper;
      }
      dyn = std::make_unique<gap::Dynamics>(model);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "gap-emu-can: gravity: %s\n", e.what());
      return 2;
    }
  }
  gap::install_stop_signal_handlers();
  std::signal(SIGPIPE, SIG_IGN);
  int lfd = -1;
  try {
    lfd = emu::listen_seqpacket(o.path);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gap-emu-can: %s\n", e.what());
    return 1;
  }
  emu::MitBusEmulator bus(acts);
  if (dyn != nullptr) bus.set_gravity(*dyn);
  std::fprintf(stderr, "gap-emu-can: %zu actuators (%s) listening on %s\n", acts.size(), o.model.c_str(), o.path.c_str());
  serve(lfd, bus, acts);
  ::close(lfd);
  ::unlink(o.path.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-emu-can: emulated MIT-mode actuators (CubeMars AK / Damiao DM-J) behind a "
               "SOCK_SEQPACKET socket carrying struct can_frame; point gap-driver-can at "
               "bus.transport = \"unix:PATH\".\n"
               "stdin commands (actuator index from 0): drop I N | corrupt I N | errorframe | busoff | "
               "busok | stuck I 0/1 | error I CODE | pos I RAD | show | quit  (N < 0: until cleared)",
               "gap-emu-can"};
  Options o;
  app.add_option("--listen", o.path, "socket path")->capture_default_str();
  app.add_option("--ids", o.ids, "CAN ids of the joints")->delimiter(',')->capture_default_str();
  app.add_option("--master-ids", o.master_ids, "reply ids (Damiao master ids; default 0)")->delimiter(',');
  app.add_option("--model", o.model, gap::drivers::mit::model_names())->capture_default_str();
  app.add_option("--start", o.start, "starting positions [rad]")->delimiter(',');
  app.add_option("--gripper-id", o.gripper_id, "add a gripper actuator (AK60-6) with this id (0: none)");
  app.add_option("--robot", o.robot, "robot.toml whose gravity the joints feel (default: robots/gap6, $GAP_ROBOT)");
  app.add_flag("--no-gravity", o.no_gravity, "weightless joints (gap-driver-can: gravity.compensation = \"off\")");
  return gap::run_main(app, argc, argv, [&] { return run(o); });
}
