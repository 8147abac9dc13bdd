#include "gap/tools/launch_spec.hpp"

#include <toml++/toml.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <optional>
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

// ---- Arguments and includes (docs/LAUNCH.md, "Arguments and includes") ----
// A file is expanded before it is parsed: its [args] resolved (defaults, then name=value),
// ${name} replaced in every string, processes with enabled = false dropped, and its includes
// expanded the same way and merged in. What comes out has only [launch], [[process]] and the
// other tables, so the parsing above does not know arguments exist.

constexpr int kMaxIncludeDepth = 16;

bool valid_arg_name(const std::string& n) {
  if (n.empty() || std::isdigit(static_cast<unsigned char>(n[0]))) return false;
  for (char c : n)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '_') return false;
  return true;
}

// A scalar as the text it substitutes: strings as they are, numbers and booleans as written.
bool scalar_text(const toml::node& n, std::string& out) {
  if (auto s = n.value_exact<std::string>()) out = *s;
  else if (auto b = n.value_exact<bool>()) out = *b ? "true" : "false";
  else if (auto i = n.value_exact<int64_t>()) out = std::to_string(*i);
  else if (auto d = n.value_exact<double>()) {
    std::ostringstream os;
    os << *d;
    out = os.str();
  } else
    return false;
  return true;
}

// true / false (and 1 / 0, yes / no, on / off), as `enabled` and `if` take them.
bool parse_bool_text(const std::string& s, bool& out) {
  if (s == "true" || s == "1" || s == "yes" || s == "on") out = true;
  else if (s == "false" || s == "0" || s == "no" || s == "off") out = false;
  else return false;
  return true;
}


// "dry_run=false" for if = "${dry_run}", otherwise `if = "..." is false`.
std::string condition_text(const std::string& cond, const std::string& value) {
  if (cond.size() > 3 && cond.compare(0, 2, "${") == 0 && cond.back() == '}' && cond.find_first_of("${}", 2) == cond.size() - 1)
    return cond.substr(2, cond.size() - 3) + "=" + value;
  return "if = \"" + cond + "\" is " + value;
}

struct ArgDecl {
  bool has_default = false;
  std::string def, help;
  // A default that depends on other arguments, { if = "${dry_run}", then = "x", else = "y" }
  // (branches may be conditionals too), kept as written under the key "default".
  toml::table conditional;
  std::vector<std::string> choices;  // empty: any value
};

// A conditional default: if = a scalar, then / else scalars or conditionals, at least one.
void check_conditional_default(const toml::table& c, const std::string& source, const std::string& where) {
  check_keys(c, {"if", "then", "else"}, source, where);
  std::string text;
  const toml::node* cn = c.get("if");
  if (cn == nullptr || !scalar_text(*cn, text))
    fail(source, where, "a conditional default needs if = \"${argument}\" (true or false)");
  if (c.get("then") == nullptr && c.get("else") == nullptr) fail(source, where, "a conditional needs then or else");
  for (const char* key : {"then", "else"}) {
    const toml::node* b = c.get(key);
    if (b == nullptr) continue;
    if (const toml::table* bt = b->as_table()) check_conditional_default(*bt, source, where);
    else if (!scalar_text(*b, text)) fail(source, where, std::string(key) + " must be a string, number, boolean or a conditional");
  }
}

std::string joined(const std::vector<std::string>& items) {
  std::string list;
  for (const auto& i : items) list += (list.empty() ? "" : ", ") + i;
  return list;
}

std::string names_of(const std::map<std::string, ArgDecl>& decls) {
  std::string list;
  for (const auto& [n, d] : decls) list += (list.empty() ? "" : ", ") + n;
  return list;
}

std::map<std::string, ArgDecl> parse_args_table(const toml::table& root, const std::string& source) {
  std::map<std::string, ArgDecl> decls;
  const toml::node* node = root.get("args");
  if (node == nullptr) return decls;
  const toml::table* t = node->as_table();
  if (t == nullptr) fail(source, "[args]", "must be a table: name = \"default\" or name = { default = ..., help = ... }");
  for (auto&& [k, v] : *t) {
    const std::string name(k.str());
    if (!valid_arg_name(name)) fail(source, "[args]", "argument name '" + name + "': letters, digits and _ only, not starting with a digit");
    ArgDecl d;
    const std::string where = "[args] " + name;
    if (const toml::table* dt = v.as_table()) {
      check_keys(*dt, {"default", "help", "choices"}, source, where);
      if (const toml::node* dn = dt->get("default")) {
        if (const toml::table* ct = dn->as_table()) {  // { if = ..., then = ..., else = ... }
          check_conditional_default(*ct, source, where + " default");
          d.conditional.insert("default", *ct);
        } else if (!scalar_text(*dn, d.def)) {
          fail(source, where, "default must be a string, number, boolean or { if = ..., then = ..., else = ... }");
        }
        d.has_default = true;
      }
      d.help = get_string(*dt, "help", source, where, false);
      if (const toml::node* chn = dt->get("choices")) {
        const toml::array* ca = chn->as_array();
        if (ca == nullptr || ca->empty()) fail(source, where, "choices must be a non-empty array of values");
        for (const toml::node& c : *ca) {
          std::string text;
          if (!scalar_text(c, text)) fail(source, where, "choices must be strings, numbers or booleans");
          d.choices.push_back(text);
        }
      }
    } else if (scalar_text(v, d.def)) {
      d.has_default = true;
    } else {
      fail(source, "[args] " + name, "must be a string, number, boolean or { default = ..., help = ... }");
    }
    decls[name] = d;
  }
  return decls;
}

// ${name} -> lookup(name); $${ -> a literal ${; any other $ stays.
template <typename Lookup>
std::string substitute_text(const std::string& s, Lookup&& lookup, const std::string& source, const std::string& where) {
  std::string out;
  for (size_t i = 0; i < s.size();) {
    if (s.compare(i, 3, "$${") == 0) {
      out += "${";
      i += 3;
    } else if (s.compare(i, 2, "${") == 0) {
      const size_t end = s.find('}', i + 2);
      if (end == std::string::npos) fail(source, where, "unclosed '${' in \"" + s + "\"");
      out += lookup(s.substr(i + 2, end - i - 2));
      i = end + 1;
    } else {
      out += s[i++];
    }
  }
  return out;
}

// The value of every declared argument: given, else its default (which may use others).
std::map<std::string, std::string> resolve_args(const std::map<std::string, ArgDecl>& decls, const LaunchArgs& given,
                                                const std::string& source) {
  for (const auto& [n, v] : given) {
    (void)v;
    if (decls.count(n) == 0)
      fail(source, "arguments",
           "unknown argument '" + n + "' " + (decls.empty() ? "(the file declares none)" : "(declared: " + names_of(decls) + ")"));
  }
  std::map<std::string, std::string> values;
  std::vector<std::string> chain;
  std::function<void(const std::string&)> resolve = [&](const std::string& name) {
    if (values.count(name) != 0) return;
    if (std::find(chain.begin(), chain.end(), name) != chain.end()) {
      std::string loop;
      for (const auto& c : chain) loop += c + " -> ";
      fail(source, "[args]", "arguments refer to each other: " + loop + name);
    }
    const ArgDecl& d = decls.at(name);
    // A value outside `choices` is refused where it came from: the command line or the file.
    auto checked = [&](const std::string& value, const std::string& where) {
      if (!d.choices.empty() && std::find(d.choices.begin(), d.choices.end(), value) == d.choices.end())
        fail(source, where, "argument " + name + "=" + value + ": expected one of " + joined(d.choices));
      return value;
    };
    const auto g = given.find(name);
    if (g != given.end()) {
      values[name] = checked(g->second, "arguments");  // given values are literal
      return;
    }
    const std::string required = "pass " + name + "=VALUE" + (d.help.empty() ? "" : " (" + d.help + ")");
    if (!d.has_default) fail(source, "[args]", "argument '" + name + "' has no default: " + required);
    chain.push_back(name);
    auto expand_text = [&](const std::string& text) {
      return substitute_text(
          text,
          [&](const std::string& ref) {
            if (decls.count(ref) == 0)
              fail(source, "[args] " + name, "undeclared argument '" + ref + "' (declared: " + names_of(decls) + ")");
            resolve(ref);
            return values.at(ref);
          },
          source, "[args] " + name);
    };
    std::string text = d.def;
    // A conditional default: follow the branches taken down to a value (checked when parsed).
    for (const toml::node* n = d.conditional.get("default"); n != nullptr;) {
      const toml::table* c = n->as_table();
      if (c == nullptr) {
        scalar_text(*n, text);
        break;
      }
      std::string raw;
      scalar_text(*c->get("if"), raw);
      const std::string cond = expand_text(raw);
      bool on = false;
      if (!parse_bool_text(cond, on))
        fail(source, "[args] " + name, "default if = \"" + raw + "\" is \"" + cond + "\": expected true or false");
      n = c->get(on ? "then" : "else");
      if (n == nullptr)
        fail(source, "[args]", "argument '" + name + "' is required when " + condition_text(raw, cond) + ": " + required);
    }
    const std::string v = checked(expand_text(text), "[args] " + name);
    chain.pop_back();
    values[name] = v;
  };
  for (const auto& [n, d] : decls) {
    (void)d;
    resolve(n);
  }
  return values;
}

// Replaces ${name} in every string under `node`; `where` names it in messages (process[2].args[1]).
void substitute_tree(toml::node& node, const std::map<std::string, std::string>& values, const std::string& source,
                     const std::string& where) {
  if (auto* s = node.as_string()) {
    s->get() = substitute_text(
        s->get(),
        [&](const std::string& ref) {
          const auto it = values.find(ref);
          if (it == values.end()) {
            std::string declared;
            for (const auto& [n, v] : values) declared += (declared.empty() ? "" : ", ") + n;
            fail(source, where, "undeclared argument '" + ref + "' in \"${" + ref + "}\" " +
                                    (declared.empty() ? "(the file has no [args])" : "(declared: " + declared + ")"));
          }
          return it->second;
        },
        source, where);
  } else if (auto* t = node.as_table()) {
    for (auto&& [k, v] : *t) substitute_tree(v, values, source, where.empty() ? std::string(k.str()) : where + "." + std::string(k.str()));
  } else if (auto* a = node.as_array()) {
    for (size_t i = 0; i < a->size(); ++i) substitute_tree((*a)[i], values, source, where + "[" + std::to_string(i + 1) + "]");
  }
}

// { if = "...", then = X, else = Y } (after substitution) -> X or Y: the branch taken, or
// nullptr when it has none. A table with an `if` key is a conditional and nothing else.
const toml::table* conditional_of(const toml::node& n) {
  const toml::table* t = n.as_table();
  return t != nullptr && t->get("if") != nullptr ? t : nullptr;
}

const toml::node* branch_of(const toml::table& c, const std::string& source, const std::string& where) {
  check_keys(c, {"if", "then", "else"}, source, where);
  std::string text;
  bool on = false;
  if (!scalar_text(*c.get("if"), text) || !parse_bool_text(text, on))
    fail(source, where, "if = \"" + text + "\": expected true or false (or an argument that is)");
  if (c.get("then") == nullptr && c.get("else") == nullptr) fail(source, where, "a conditional needs then or else");
  return c.get(on ? "then" : "else");
}

// Replaces every conditional under `node` by its branch: in a table the key takes the branch's
// value (no branch: the key is left out, as if not written); in an array a branch that is an
// array is spliced in (no branch: nothing). Branches may hold conditionals themselves.
void resolve_conditionals(toml::node& node, const std::string& source, const std::string& where);

void append_resolved(toml::array& out, const toml::node& el, const std::string& source, const std::string& where) {
  if (const toml::table* c = conditional_of(el)) {
    const toml::node* b = branch_of(*c, source, where);
    if (b == nullptr) return;
    if (const toml::array* ba = b->as_array()) {
      for (const toml::node& sub : *ba) append_resolved(out, sub, source, where);
    } else {
      append_resolved(out, *b, source, where);
    }
    return;
  }
  el.visit([&](auto&& x) { out.push_back(x); });
  resolve_conditionals(out.back(), source, where);
}

void resolve_conditionals(toml::node& node, const std::string& source, const std::string& where) {
  if (toml::table* t = node.as_table()) {
    std::vector<std::string> keys;
    for (auto&& [k, v] : *t) keys.emplace_back(k.str());
    for (const auto& k : keys) {
      const std::string at = where.empty() ? k : where + "." + k;
      toml::node& v = *t->get(k);
      if (conditional_of(v) != nullptr) {
        const toml::node* b = &v;  // a branch may be a conditional itself
        while (b != nullptr && conditional_of(*b) != nullptr) b = branch_of(*conditional_of(*b), source, at);
        toml::array holder;  // the branch copied out before its conditional is erased
        if (b != nullptr) b->visit([&](auto&& x) { holder.push_back(x); });
        t->erase(k);
        if (!holder.empty()) {
          resolve_conditionals(holder[0], source, at);
          holder[0].visit([&, key = k](auto&& x) { t->insert_or_assign(key, x); });
        }
      } else {
        resolve_conditionals(v, source, at);
      }
    }
  } else if (toml::array* a = node.as_array()) {
    toml::array out;
    for (size_t i = 0; i < a->size(); ++i) append_resolved(out, (*a)[i], source, where + "[" + std::to_string(i + 1) + "]");
    *a = std::move(out);
  }
}

struct Origin {
  std::string source;
  int index = 0;  // its place among its own file's [[process]] entries
};

struct Expanded {
  toml::table root;                            // [launch], process, and the other tables
  std::vector<Origin> origins;                 // per entry of root.process
  std::map<std::string, std::string> arguments;
  std::set<std::string> disabled;              // names of processes with enabled = false
};

// enabled = true | false | "true" | "false" (an argument's value).
bool process_enabled(toml::table& p, const std::string& source, const std::string& where) {
  const toml::node* n = p.get("enabled");
  if (n == nullptr) return true;
  bool on = true;
  if (auto b = n->value_exact<bool>()) {
    on = *b;
  } else if (auto s = n->value_exact<std::string>()) {
    if (!parse_bool_text(*s, on)) fail(source, where, "enabled = \"" + *s + "\": expected true or false");
  } else {
    fail(source, where, "enabled must be true or false (or an argument that is)");
  }
  p.erase("enabled");
  return on;
}

Expanded expand(const std::string& text, const std::string& source, const LaunchArgs& given,
                std::vector<std::string>& stack) {
  toml::table root = parse_toml(text, source);
  check_keys(root, {"launch", "process", "auth", "args", "include"}, source, "top level");
  Expanded ex;
  ex.arguments = resolve_args(parse_args_table(root, source), given, source);
  root.erase("args");
  for (auto&& [k, v] : root) substitute_tree(v, ex.arguments, source, std::string(k.str()));
  resolve_conditionals(root, source, "");  // after substitution: `if` holds the arguments' values

  // Includes first (in order), so this file's [launch] keys and tables override theirs.
  toml::table launch, others;
  toml::array processes;
  if (const toml::node* inc = root.get("include")) {
    const toml::array* list = inc->as_array();
    if (list == nullptr) fail(source, "include", "include must be an array: include = [\"file.toml\"] or [[include]] tables");
    for (size_t i = 0; i < list->size(); ++i) {
      const std::string where = "include[" + std::to_string(i + 1) + "]";
      const toml::node& el = (*list)[i];
      std::string file;
      LaunchArgs args;
      if (auto s = el.value_exact<std::string>()) {
        file = *s;
      } else if (const toml::table* t = el.as_table()) {
        check_keys(*t, {"file", "args"}, source, where);
        file = get_string(*t, "file", source, where, true);
        if (const toml::node* an = t->get("args")) {
          const toml::table* at = an->as_table();
          if (at == nullptr) fail(source, where, "args must be a table: { name = \"value\", ... }");
          for (auto&& [k, v] : *at) {
            std::string value;
            if (!scalar_text(v, value)) fail(source, where, "args." + std::string(k.str()) + " must be a string");
            args[std::string(k.str())] = value;
          }
        }
      } else {
        fail(source, where, "must be a file name or a table { file = \"...\", args = { ... } }");
      }
      if (file.empty()) fail(source, where, "file is empty");
      std::filesystem::path path(file);
      if (path.is_relative()) path = std::filesystem::path(source).parent_path() / path;
      std::error_code ec;
      if (!std::filesystem::is_regular_file(path, ec)) fail(source, "include '" + file + "'", "cannot read " + path.string());
      const std::string canonical = std::filesystem::weakly_canonical(path, ec).string();
      if (std::find(stack.begin(), stack.end(), canonical) != stack.end()) {
        std::string loop;
        for (const auto& s : stack) loop += s + " -> ";
        fail(source, "include '" + file + "'", "include cycle: " + loop + canonical);
      }
      if (static_cast<int>(stack.size()) >= kMaxIncludeDepth)
        fail(source, "include '" + file + "'", "includes nested deeper than " + std::to_string(kMaxIncludeDepth));
      std::ifstream in(path);
      std::stringstream ss;
      ss << in.rdbuf();
      stack.push_back(canonical);
      Expanded child = expand(ss.str(), path.string(), args, stack);
      stack.pop_back();
      for (auto&& [k, v] : child.root) {
        if (k.str() == "launch") {
          for (auto&& [lk, lv] : *v.as_table()) lv.visit([&, key = lk](auto&& x) { launch.insert_or_assign(key, x); });
        } else if (k.str() == "process") {
          for (auto& p : *v.as_array()) p.visit([&](auto&& x) { processes.push_back(x); });
        } else {
          v.visit([&, key = k](auto&& x) { others.insert_or_assign(key, x); });
        }
      }
      ex.origins.insert(ex.origins.end(), child.origins.begin(), child.origins.end());
      ex.disabled.insert(child.disabled.begin(), child.disabled.end());
    }
    root.erase("include");
  }

  // This file's own.
  if (const toml::node* ln = root.get("launch")) {
    const toml::table* lt = ln->as_table();
    if (lt == nullptr) fail(source, "[launch]", "must be a table");
    for (const char* top : {"include", "args"})  // TOML puts a key written after [launch] into it
      if (lt->get(top) != nullptr) fail(source, "[launch]", std::string(top) + " goes at the top of the file, before [launch]");
    for (auto&& [k, v] : *lt) v.visit([&, key = k](auto&& x) { launch.insert_or_assign(key, x); });
  }
  if (toml::node* pn = root.get("process")) {
    toml::array* own = pn->as_array();
    if (own == nullptr) fail(source, "top level", "process must be an array of tables: [[process]]");
    for (size_t i = 0; i < own->size(); ++i) {
      toml::table* p = (*own)[i].as_table();
      if (p == nullptr) {  // parse_process says what is wrong with it
        (*own)[i].visit([&](auto&& x) { processes.push_back(x); });
        ex.origins.push_back({source, static_cast<int>(i)});
        continue;
      }
      if (!process_enabled(*p, source, "[[process]] #" + std::to_string(i + 1))) {
        if (auto name = p->get("name") ? p->get("name")->value_exact<std::string>() : std::nullopt) ex.disabled.insert(*name);
        continue;
      }
      processes.push_back(*p);
      ex.origins.push_back({source, static_cast<int>(i)});
    }
  }
  for (auto&& [k, v] : root)
    if (k.str() != "launch" && k.str() != "process") v.visit([&, key = k](auto&& x) { others.insert_or_assign(key, x); });

  // A disabled process is simply not there: the ones that come after it no longer wait for it.
  for (auto& p : processes)
    if (toml::table* t = p.as_table())
      if (toml::array* after = t->get("after") ? t->get("after")->as_array() : nullptr)
        for (size_t i = after->size(); i-- > 0;)
          if (auto n = (*after)[i].value_exact<std::string>(); n && ex.disabled.count(*n) != 0) after->erase(after->begin() + static_cast<std::ptrdiff_t>(i));

  ex.root = std::move(others);
  if (!launch.empty() || root.get("launch") != nullptr) ex.root.insert_or_assign("launch", std::move(launch));
  if (!processes.empty()) ex.root.insert_or_assign("process", std::move(processes));
  return ex;
}

}  // namespace

LaunchSpec parse_launch_text(const std::string& text, const std::string& source, const LaunchArgs& args) {
  std::error_code ec;
  std::vector<std::string> stack = {std::filesystem::weakly_canonical(source, ec).string()};
  const Expanded ex = expand(text, source, args, stack);
  const toml::table& root = ex.root;
  if (root.get("process") == nullptr && !ex.disabled.empty())
    fail(source, "[[process]]", "every process is disabled (enabled = false)");
  check_keys(root, {"launch", "process", "auth"}, source, "top level");
  LaunchSpec spec;
  spec.file = source;
  spec.arguments = ex.arguments;
  parse_launch_table(root, source, spec);

  const toml::node* procs_node = root.get("process");
  const toml::array* procs = procs_node != nullptr ? procs_node->as_array() : nullptr;
  if (procs == nullptr || procs->empty()) fail(source, "top level", "no [[process]] entries");
  std::vector<ProcessSpec> in_file;
  std::set<std::string> names;
  for (size_t i = 0; i < procs->size(); ++i)  // each named by the file it came from
    in_file.push_back(parse_process((*procs)[i], ex.origins.at(i).index, ex.origins.at(i).source, names));
  check_dependencies(in_file, names, source);
  spec.processes = start_order(in_file, source);
  parse_auth_table(root, source, spec);
  return spec;
}

LaunchSpec load_launch_file(const std::string& path, const LaunchArgs& args) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw LaunchError(path + ": cannot read launch file");
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_launch_text(ss.str(), path, args);
}

LaunchArgs parse_launch_args(const std::vector<std::string>& words) {
  LaunchArgs args;
  for (const auto& w : words) {
    const auto eq = w.find('=');
    if (eq == std::string::npos || eq == 0) throw LaunchError("argument '" + w + "': expected name=value");
    if (!args.emplace(w.substr(0, eq), w.substr(eq + 1)).second)
      throw LaunchError("argument '" + w.substr(0, eq) + "' given twice");
  }
  return args;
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
