// gap-teleop: a person drives the arm through gap-servo (POLICY_ACTION, source "teleop") from
// a terminal keyboard, an evdev gamepad / SpaceMouse or a recorded input file, with a
// deadman, and marks episodes (EPISODE) from the same device (docs/teleop.md).
#include <csignal>
#include <memory>

#include "gap/common/app.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/common/log.hpp"
#include "gap/teleop/evdev_device.hpp"
#include "gap/teleop/keyboard_device.hpp"
#include "gap/teleop/teleop_node.hpp"
#include "gap/teleop_leader/leader_arm_device.hpp"

namespace {
void on_hangup(int /*signal*/) { gap::request_stop(); }  // ssh closed: end cleanly, restore the terminal
}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gap-teleop: teleoperation through gap-servo (keyboard, evdev gamepad / SpaceMouse, recorded "
               "input) with a deadman and episode marking",
               "gap-teleop"};
  gap::StandardOptions options;
  gap::add_standard_options(app, options);
  std::string input, device;
  app.add_option("--input", input, "keyboard | evdev | leader (same as --set teleop.input=...)");
  app.add_option("--device", device,
                 "the device, script or recorded file (teleop.evdev.device / keyboard.device / leader.port)");
  gap::teleop::TeleopConfig config;
  gap::ConfigSchema schema;
  config.bind(schema);
  app.footer(std::string(gap::teleop::keyboard_help()) + "\nConfiguration keys (--config FILE, --set key=value):\n" +
             schema.describe());
  return gap::run_main(app, argc, argv, [&]() -> int {
    if (!input.empty()) options.overrides.push_back("teleop.input=\"" + input + "\"");
    if (!device.empty()) {
      options.overrides.push_back("teleop.evdev.device=\"" + device + "\"");
      options.overrides.push_back("teleop.keyboard.device=\"" + device + "\"");
      options.overrides.push_back("teleop.leader.port=\"" + device + "\"");
    }
    if (!gap::apply_standard_options(options, schema)) return 0;
    if (config.input == "evdev") {  // a bad mapping is a configuration error, before anything starts
      config.evdev.validate(options.config_file.empty() ? "--set" : options.config_file);
      if (config.evdev.device.empty())
        throw gap::ConfigError(options.config_file.empty() ? "--set" : options.config_file, "teleop.evdev.device",
                               "no evdev device given (--device or teleop.evdev.device)");
    }
    gap::install_stop_signal_handlers();
    struct sigaction sa {};
    sa.sa_handler = on_hangup;
    sigaction(SIGHUP, &sa, nullptr);
    gap::LcmNode node(options.lcm_url);
    std::unique_ptr<gap::teleop::InputDevice> dev, marks_keyboard, combined;
    if (config.input == "evdev") {
      auto e = std::make_unique<gap::teleop::EvdevDevice>(config.evdev);
      GAP_LOG_INFO("evdev input: %s (%s)", e->device_name().c_str(), e->kind());
      dev = std::move(e);
    } else if (config.input == "leader") {
      dev = std::make_unique<gap::teleop_leader::LeaderArmDevice>(config.leader);
      GAP_LOG_INFO("leader arm on %s: move it to the follower's pose to engage", config.leader.port.c_str());
      if (config.leader.keyboard_marks) {  // a leader has no buttons: episodes from the keyboard
        marks_keyboard = std::make_unique<gap::teleop::KeyboardDevice>(config.keyboard);
        std::fputs("episode marks: b begin, y success, n failure, u discard, q quit\n", stderr);
        combined = std::make_unique<gap::teleop::MarksFrom>(*dev, *marks_keyboard);
      }
    } else {
      dev = std::make_unique<gap::teleop::KeyboardDevice>(config.keyboard);
      std::fputs(gap::teleop::keyboard_help(), stderr);
    }
    gap::teleop::InputDevice& input_device = combined ? *combined : *dev;
    gap::teleop::TeleopNode teleop(node, config, input_device);
    GAP_LOG_INFO("teleop on %s, session %lld, %.0f Hz, horizon %d", node.url().c_str(),
                 static_cast<long long>(teleop.session()), config.rate_hz, config.horizon);
    bool was_engaged = false, was_open = false;
    uint64_t relabelled = 0, discarded = 0;
    while (!gap::stop_requested() && !teleop.quit_requested()) {
      node.handle_for(5);
      teleop.step();
      if (teleop.engaged() != was_engaged) {
        was_engaged = teleop.engaged();
        GAP_LOG_INFO(was_engaged ? "engaged" : "disengaged: the arm holds");
      }
      bool changed = false;
      if (teleop.episode_open() != was_open) {
        changed = true;
        was_open = teleop.episode_open();
        const auto& c = teleop.counters();
        GAP_LOG_INFO("episode %s (started %llu, success %llu, failure %llu, discarded %llu)",
                     was_open ? "started" : "stopped", static_cast<unsigned long long>(c.episodes_started),
                     static_cast<unsigned long long>(c.episodes_succeeded),
                     static_cast<unsigned long long>(c.episodes_failed),
                     static_cast<unsigned long long>(c.episodes_discarded));
      }
      // The operator's verdicts after a stop: say what they did (nothing else shows it).
      const auto& v = teleop.counters();
      if (!changed && !was_open && (v.episodes_relabelled != relabelled || v.episodes_discarded != discarded)) {
        GAP_LOG_INFO(v.episodes_relabelled != relabelled ? "the last episode relabelled" : "the last episode discarded");
      }
      relabelled = v.episodes_relabelled;
      discarded = v.episodes_discarded;
      if (config.exit_at_end && dev->finished()) break;
    }
    teleop.shutdown();
    const auto& c = teleop.counters();
    const auto& d = dev->counters();
    GAP_LOG_INFO("stopped: %llu chunks (%llu stop), %llu episodes; input %llu events, %llu ignored, %llu truncated",
                 static_cast<unsigned long long>(c.chunks), static_cast<unsigned long long>(c.stop_chunks),
                 static_cast<unsigned long long>(c.episodes_started), static_cast<unsigned long long>(d.events),
                 static_cast<unsigned long long>(d.ignored), static_cast<unsigned long long>(d.truncated));
    return 0;
  });
}
