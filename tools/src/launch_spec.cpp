#include "gap/tools/launch_spec.hpp"

#include <toml++/toml.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "gap/auth/auth.hpp"

namespace gap::tools {

namespace {

[[noreturn]] void fail(const std::string& source, const std::string& where, const std::string& what) {
  throw LaunchError(source + ": " + where + ": " + what);
}

void check_keys(const toml::table& t, const std::set<std::string>& allowed, const std::string& source,
                const std::string& where) {
  for (auto&& [k, v] : t) {
    (void)v;
    if (allowed.count(std::string(k.str())) == 0) {
      std::string list;
      for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
      fail(source, where, "unknown key '" + std::string(k.str()) + "' (allowed: " + list + ")");
    }
  }
}

std::string get_string(const toml::table& t, const char* key, const std::string& source,
                       const std::string& where, bool required, const std::string& fallback = "") {
  const toml::node* n = t.get(key);
  if (n == nullptr) {
    if (required) fail(source, where, std::string("missing required key '") + key + "'");
    return fallback;
  }
  auto v = n->value_exact<std::string>();
  if (!v) fail(source, where, std::string("key '") + key + "' must be a string");
  return *v;
}

double get_number(const toml::table& t, const char* key, double fallback, double min, double max,
                  const std::string& source, const std::string& where) {
  const toml::node* n = t.get(key);
  if (n == nullptr) return fallback;
  double v = 0.0;
  if (auto i = n->value_exact<int64_t>()) v = static_cast<double>(*i);
  else if (auto d = n->value_exact<double>()) v = *d;
  else fail(source, where, std::string("key '") + key + "' must be a number");
  if (!std::isfinite(v) || v < min || v > max) {
    std::ostringstream os;
    os << "key '" << key << "' = " << v << " out of range [" << min << ", " << max << "]";
    fail(source, where, os.str());
  }
  return v;
}

std::vector<std::string> get_string_array(const toml::table& t, const char* key, const std::string& source,
                                          const std::string& where) {
  std::vector<std::string> out;
  const toml::node* n = t.get(key);
  if (n == nullptr) return out;
  const toml::array* a = n->as_array();
  if (a == nullptr) fail(source, where, std::string("key '") + key + "' must be an array of strings");
  for (const toml::node& el : *a) {
    auto v = el.value_exact<std::string>();
    if (!v) fail(source, where, std::string("key '") + key + "' must be an array of strings");
    out.push_back(*v);
  }
  return out;
}

}  // namespace

const char* restart_policy_name(RestartPolicy policy) noexcept {
  switch (policy) {
    case RestartPolicy::kNever: return "never";
    case RestartPolicy::kOnFailure: return "on-failure";
    case RestartPolicy::kAlways: return "always";
  }
  return "?";
}

namespace {

toml::table parse_toml(const std::string& text, const std::string& source) {
  try {
    return toml::parse(text, source);
  } catch (const toml::parse_error& err) {
    std::ostringstream os;
    os << "line " << err.source().begin.line << ", column " << err.source().begin.column;
    fail(source, os.str(), std::string("not valid TOML: ") + std::string(err.description()));
  }
}

// [launch]: the stack's name, LCM URL, log folder, stop timeout and restart backoff.
void parse_launch_table(const toml::table& root, const std::string& source, LaunchSpec& spec) {
  const toml::table* launch = root["launch"].as_table();
  if (launch == nullptr) fail(source, "top level", "missing table [launch]");
  check_keys(*launch, {"name", "lcm_url", "log_dir", "stop_timeout_s", "backoff_initial_s", "backoff_max_s",
                       "backoff_reset_s"},
             source, "[launch]");
  spec.name = get_string(*launch, "name", source, "[launch]", true);
  spec.lcm_url = get_string(*launch, "lcm_url", source, "[launch]", false);
  spec.log_dir = get_string(*launch, "log_dir", source, "[launch]", false);
  spec.stop_timeout_s = get_number(*launch, "stop_timeout_s", spec.stop_timeout_s, 0.05, 600, source, "[launch]");
  spec.backoff_initial_s =
      get_number(*launch, "backoff_initial_s", spec.backoff_initial_s, 0.0, 600, source, "[launch]");
  spec.backoff_max_s = get_number(*launch, "backoff_max_s", spec.backoff_max_s, 0.0, 3600, source, "[launch]");
  spec.backoff_reset_s =
      get_number(*launch, "backoff_reset_s", spec.backoff_reset_s, 0.0, 86400, source, "[launch]");
}

std::map<std::string, std::string> parse_env(const toml::table& p, const std::string& source,
                                             const std::string& where) {
  std::map<std::string, std::string> env;
  const toml::node* node = p.get("env");
  if (node == nullptr) return env;
  const toml::table* et = node->as_table();
  if (et == nullptr) fail(source, where, "env must be a table of strings");
  for (auto&& [k, v] : *et) {
    auto s = v.value_exact<std::string>();
    if (!s) fail(source, where, "env." + std::string(k.str()) + " must be a string");
    env[std::string(k.str())] = *s;
  }
  return env;
}

RestartPolicy parse_restart(const toml::table& p, const std::string& source, const std::string& where) {
  const std::string restart = get_string(p, "restart", source, where, false, "never");
  if (restart == "never") return RestartPolicy::kNever;
  if (restart == "on-failure") return RestartPolicy::kOnFailure;
  if (restart == "always") return RestartPolicy::kAlways;
  fail(source, where, "restart = \"" + restart + "\": expected never | on-failure | always");
}

// One [[process]] entry (the `index`-th, from 0); `names` collects the names seen so far to
// refuse duplicates.
ProcessSpec parse_process(const toml::node& pn, int index, const std::string& source, std::set<std::string>& names) {
  const std::string where0 = "[[process]] #" + std::to_string(index + 1);
  const toml::table* p = pn.as_table();
  if (p == nullptr) fail(source, where0, "must be a table");
  check_keys(*p, {"name", "command", "args", "env", "restart", "max_restarts", "after", "ready_channel",
                  "ready_timeout_s"},
             source, where0);
  ProcessSpec ps;
  ps.name = get_string(*p, "name", source, where0, true);
  const std::string where = "process '" + ps.name + "'";
  if (ps.name.empty() || ps.name.find_first_of(" /\t") != std::string::npos)
    fail(source, where, "name must be non-empty without spaces or '/'");
  if (!names.insert(ps.name).second) fail(source, where, "duplicate process name");
  ps.command = get_string(*p, "command", source, where, true);
  if (ps.command.empty()) fail(source, where, "command is empty");
  ps.args = get_string_array(*p, "args", source, where);
  ps.env = parse_env(*p, source, where);
  ps.restart = parse_restart(*p, source, where);
  ps.max_restarts = static_cast<int>(get_number(*p, "max_restarts", ps.max_restarts, 0, 1000, source, where));
  ps.after = get_string_array(*p, "after", source, where);
  ps.ready_channel = get_string(*p, "ready_channel", source, where, false);
  ps.ready_timeout_s = get_number(*p, "ready_timeout_s", ps.ready_timeout_s, 0.1, 3600, source, where);
  return ps;
}

// [auth] (docs/LAUNCH.md, docs/auth.md): validated here, handed to every child as $GAP_AUTH
// (the policy) and $GAP_AUTH_SENDER (its process name, unless its env sets one).
void parse_auth_table(const toml::table& root, const std::string& source, LaunchSpec& spec) {
  const toml::node* node = root.get("auth");
  if (node == nullptr) return;
  const toml::table* t = node->as_table();
  const std::string where = "[auth]";
  if (t == nullptr) fail(source, where, "must be a table");
  check_keys(*t, {"key_file", "window_ms", "grace_s", "reload_ms", "status_ms", "channels"}, source, where);
  std::string key_file = get_string(*t, "key_file", source, where, true);
  if (key_file.empty()) fail(source, where, "key_file is empty");
  key_file = std::filesystem::absolute(key_file).lexically_normal().string();
  std::ostringstream text;
  text << "key_file=" << key_file
       << ";window_ms=" << static_cast<int64_t>(get_number(*t, "window_ms", 2000, 1, 3600000, source, where))
       << ";grace_ms=" << static_cast<int64_t>(1000 * get_number(*t, "grace_s", 30, 0, 86400, source, where))
       << ";reload_ms=" << static_cast<int64_t>(get_number(*t, "reload_ms", 500, 10, 60000, source, where))
       << ";status_ms=" << static_cast<int64_t>(get_number(*t, "status_ms", 1000, 0, 3600000, source, where));
  if (const toml::node* ch = t->get("channels")) {
    const toml::table* ct = ch->as_table();
    if (ct == nullptr) fail(source, where, "channels must be a table: CHANNEL = [\"sender\", ...]");
    for (auto&& [k, v] : *ct) {
      (void)v;
      const std::vector<std::string> senders = get_string_array(*ct, std::string(k.str()).c_str(), source, where + " channels");
      text << ";channel." << k.str() << "=";
      for (size_t i = 0; i < senders.size(); ++i) text << (i > 0 ? "," : "") << senders[i];
    }
  }
  try {
    gap::auth::Policy::parse(text.str());
    gap::auth::read_key_file(key_file);  // refused here (permissions, format) rather than in every child
  } catch (const gap::auth::AuthError& e) {
    fail(source, where, e.what());
  }
  for (auto& ps : spec.processes) {
    if (ps.env.count(gap::auth::kSenderEnv) == 0) {
      if (!gap::auth::valid_sender_id(ps.name))
        fail(source, "process '" + ps.name + "'",
             "with [auth] the name is the sender id: 1-15 characters of A-Z a-z 0-9 _ . - (or set env.GAP_AUTH_SENDER)");
      ps.env[gap::auth::kSenderEnv] = ps.name;
    }
    ps.env[gap::auth::kPolicyEnv] = text.str();
  }
}

void check_dependencies(const std::vector<ProcessSpec>& in_file, const std::set<std::string>& names,
                        const std::string& source) {
  for (const auto& ps : in_file)
    for (const auto& dep : ps.after) {
      if (names.count(dep) == 0) fail(source, "process '" + ps.name + "'", "after names unknown process '" + dep + "'");
      if (dep == ps.name) fail(source, "process '" + ps.name + "'", "cannot start after itself");
    }
}

// Stable topological order: repeatedly take the first process (in file order) whose
// dependencies are all placed.
std::vector<ProcessSpec> start_order(const std::vector<ProcessSpec>& in_file, const std::string& source) {
  std::vector<ProcessSpec> order;
  std::set<std::string> placed;
  std::vector<bool> done(in_file.size(), false);
  while (order.size() < in_file.size()) {
    bool progressed = false;
    for (size_t i = 0; i < in_file.size(); ++i) {
      if (done[i]) continue;
      bool ready = true;
      for (const auto& dep : in_file[i].after) ready = ready && placed.count(dep) != 0;
      if (!ready) continue;
      done[i] = true;
      placed.insert(in_file[i].name);
      order.push_back(in_file[i]);
      progressed = true;
      break;
    }
    if (!progressed) {
      std::string cycle;
      for (size_t i = 0; i < in_file.size(); ++i)
        if (!done[i]) cycle += (cycle.empty() ? "" : ", ") + in_file[i].name;
      fail(source, "after", "dependency cycle among: " + cycle);
    }
  }
  return order;
}

}  // namespace

LaunchSpec parse_launch_text(const std::string& text, const std::string& source) {
  const toml::table root = parse_toml(text, source);
  check_keys(root, {"launch", "process", "auth"}, source, "top level");
  LaunchSpec spec;
  spec.file = source;
  parse_launch_table(root, source, spec);

  const toml::node* procs_node = root.get("process");
  const toml::array* procs = procs_node != nullptr ? procs_node->as_array() : nullptr;
  if (procs == nullptr || procs->empty()) fail(source, "top level", "no [[process]] entries");
  std::vector<ProcessSpec> in_file;
  std::set<std::string> names;
  for (const toml::node& pn : *procs)
    in_file.push_back(parse_process(pn, static_cast<int>(in_file.size()), source, names));
  check_dependencies(in_file, names, source);
  spec.processes = start_order(in_file, source);
  parse_auth_table(root, source, spec);
  return spec;
}

LaunchSpec load_launch_file(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw LaunchError(path + ": cannot read launch file");
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_launch_text(ss.str(), path);
}

std::string resolve_command(const std::string& command, const std::string& bin_dir) {
  if (command.find('/') != std::string::npos) return access(command.c_str(), X_OK) == 0 ? command : "";
  if (!bin_dir.empty()) {
    const std::string candidate = bin_dir + "/" + command;
    if (access(candidate.c_str(), X_OK) == 0) return candidate;
  }
  const char* path = std::getenv("PATH");
  if (path == nullptr) return "";
  std::stringstream ss(path);
  std::string dir;
  while (std::getline(ss, dir, ':')) {
    if (dir.empty()) continue;
    const std::string candidate = dir + "/" + command;
    if (access(candidate.c_str(), X_OK) == 0) return candidate;
  }
  return "";
}

}  // namespace gap::tools
