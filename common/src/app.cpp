#include "gap/common/app.hpp"

#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <string>
#include <system_error>

#include "gap/common/log.hpp"

namespace gap {

namespace {
volatile std::sig_atomic_t g_stop = 0;
void on_stop_signal(int /*signal*/) { g_stop = 1; }
}  // namespace

void add_standard_options(CLI::App& app, StandardOptions& options) {
  app.add_option("--config", options.config_file, "Configuration file (TOML)");
  app.add_option("--set", options.overrides,
                 "Override one configuration key: --set key=value (repeatable; value in TOML syntax)");
  app.add_option("--lcm-url", options.lcm_url,
                 "LCM URL (default: $LCM_DEFAULT_URL, else udpm://239.255.76.67:7667?ttl=0 with a large receive buffer)");
  app.add_option("--log-level", options.log_level, "debug | info | warn | error")
      ->check(CLI::IsMember({"debug", "info", "warn", "error"}));
  app.add_flag("--print-config", options.print_config,
               "Print the effective configuration as TOML and exit");
}

bool apply_standard_options(const StandardOptions& options, ConfigSchema& schema) {
  LogLevel level = LogLevel::kInfo;
  if (parse_log_level(options.log_level, &level)) set_log_level(level);
  schema.load(options.config_file, options.overrides);
  if (options.print_config) {
    std::fputs(schema.to_toml().c_str(), stdout);
    return false;
  }
  return true;
}

namespace {

/// What a command line that CLI11 refused asks for, read without CLI11.
struct Scan {
  CLI::App* command = nullptr;  ///< the (sub)command it selects
  std::string where;            ///< its name with its subcommands ("gap-train policy")
  std::string unknown;          ///< the first "--name" that command does not know, or ""
  bool help = false;            ///< -h / --help given
};

/// CLI11 reports a missing required option or positional before an unknown one ("--data is
/// required" for a typo), and runs validators (a file that must exist) before --help, so a
/// parse error is checked for these first. Options after "--" or after a prefix command
/// (whose arguments belong to another program) are not looked at.
Scan scan(CLI::App& app, int argc, char** argv) {
  Scan r{&app, app.get_name(), {}, false};
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--" || r.command->get_prefix_command()) break;
    if (arg == "-h" || arg == "--help") {
      r.help = r.help || r.command->get_help_ptr() != nullptr;
      continue;
    }
    if (arg.size() > 2 && arg.compare(0, 2, "--") == 0) {
      const std::string name = arg.substr(0, arg.find('='));
      bool known = false;
      for (CLI::App* a = r.command; a != nullptr && !known; a = a->get_parent())
        known = a->get_option_no_throw(name) != nullptr;
      if (!known && r.unknown.empty()) r.unknown = name;
      continue;
    }
    for (CLI::App* sub : r.command->get_subcommands([](CLI::App* s) { return !s->get_name().empty(); })) {
      if (sub->check_name(arg)) {
        r.command = sub;
        r.where += " " + sub->get_name();
        break;
      }
    }
  }
  return r;
}

/// --print-config prints the configuration and exits: it needs none of a run's inputs, so
/// when it is given, options that a run requires (--data, --out) are not required.
void relax_required_for_print_config(CLI::App& app, int argc, char** argv) {
  bool asked = false;
  for (int i = 1; i < argc && std::strcmp(argv[i], "--") != 0; ++i) asked = asked || std::strcmp(argv[i], "--print-config") == 0;
  if (!asked) return;
  const std::function<void(CLI::App*)> relax = [&](CLI::App* a) {
    for (CLI::Option* o : a->get_options()) o->required(false);
    for (CLI::App* sub : a->get_subcommands(nullptr)) relax(sub);
  };
  relax(&app);
}

/// One line: a library's backtrace (libtorch's c10::Error appends "Exception raised from ...
/// frame #0 ...") is cut, and line breaks in the rest become "; ".
std::string one_line(const char* what) {
  std::string s = what;
  const size_t bt = s.find("\nException raised from");
  if (bt != std::string::npos) s.resize(bt);
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  for (size_t p = s.find('\n'); p != std::string::npos; p = s.find('\n', p)) s.replace(p, 1, "; ");
  return s;
}

}  // namespace

int run_main(CLI::App& app, int argc, char** argv, const std::function<int()>& body) {
  static std::string tag;
  if (app.get_name().empty() && argc > 0) {  // CLI11 would take the whole argv[0] path
    const char* slash = std::strrchr(argv[0], '/');
    app.name(slash != nullptr ? slash + 1 : argv[0]);
  }
  tag = app.get_name();
  set_log_tag(tag.c_str());
  relax_required_for_print_config(app, argc, argv);
  try {
    app.parse(argc, argv);
  } catch (const CLI::Success& e) {
    return app.exit(e);  // --help
  } catch (const CLI::ParseError& e) {
    const Scan s = scan(app, argc, argv);
    if (s.help) {  // --help wins over any other mistake on the line, and runs nothing
      const std::string parents = s.command == &app ? "" : s.where.substr(0, s.where.rfind(' '));
      std::fputs(s.command->help(parents).c_str(), stdout);
      return 0;
    }
    if (!s.unknown.empty())
      std::fprintf(stderr, "%s: unknown option %s (%s --help lists the options)\n", s.where.c_str(), s.unknown.c_str(),
                   s.where.c_str());
    else
      std::fprintf(stderr, "%s: %s (%s --help for usage)\n", s.where.c_str(), one_line(e.what()).c_str(), s.where.c_str());
    return kExitConfigError;
  }
  try {
    return body();
  } catch (const ConfigError& e) {
    std::fprintf(stderr, "%s: configuration error: %s\n", tag.c_str(), one_line(e.what()).c_str());
    return kExitConfigError;
  } catch (const CLI::ParseError& e) {  // a second parse in the body (a config file, then the flags again)
    std::fprintf(stderr, "%s: %s (%s --help for usage)\n", tag.c_str(), one_line(e.what()).c_str(), tag.c_str());
    return kExitConfigError;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: error: %s\n", tag.c_str(), one_line(e.what()).c_str());
    return 1;
  }
}

namespace {

/// The option's configuration key, for ConfigError: "--data" -> "data".
std::string key_of(const std::string& option) {
  size_t i = 0;
  while (i < option.size() && option[i] == '-') ++i;
  return option.substr(i);
}

}  // namespace

void require_file(const std::string& option, const std::string& path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (path.empty()) throw ConfigError(option, key_of(option), "no file given");
  const fs::file_status st = fs::status(path, ec);
  if (!fs::exists(st)) throw ConfigError(option, key_of(option), "no such file: " + path);
  if (!fs::is_regular_file(st)) throw ConfigError(option, key_of(option), "not a file: " + path);
}

void require_directory(const std::string& option, const std::string& path, const std::string& must_contain) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (path.empty()) throw ConfigError(option, key_of(option), "no directory given");
  const fs::file_status st = fs::status(path, ec);
  if (!fs::exists(st)) throw ConfigError(option, key_of(option), "no such directory: " + path);
  if (!fs::is_directory(st)) throw ConfigError(option, key_of(option), "not a directory: " + path);
  if (!must_contain.empty() && !fs::exists(fs::path(path) / must_contain, ec))
    throw ConfigError(option, key_of(option), "no " + must_contain + " in " + path);
}

void require_executable(const std::string& option, const std::string& program) {
  if (program.empty()) throw ConfigError(option, key_of(option), "no program given");
  const auto runnable = [](const std::string& p) {
    std::error_code ec;
    return std::filesystem::is_regular_file(p, ec) && ::access(p.c_str(), X_OK) == 0;
  };
  if (program.find('/') != std::string::npos) {
    if (!runnable(program)) throw ConfigError(option, key_of(option), "no executable file: " + program);
    return;
  }
  const char* path = std::getenv("PATH");
  const std::string dirs = path != nullptr ? path : "/usr/local/bin:/usr/bin:/bin";
  for (size_t begin = 0; begin <= dirs.size();) {
    const size_t end = std::min(dirs.find(':', begin), dirs.size());
    const std::string dir = end > begin ? dirs.substr(begin, end - begin) : ".";
    if (runnable(dir + "/" + program)) return;
    begin = end + 1;
  }
  throw ConfigError(option, key_of(option), "'" + program + "' is not in $PATH");
}

void install_stop_signal_handlers() noexcept {
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

bool stop_requested() noexcept { return g_stop != 0; }
void request_stop() noexcept { g_stop = 1; }

}  // namespace gap
