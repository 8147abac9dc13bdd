#include "gap/monitor/decode.hpp"

#include <cmath>
#include <cstdio>
#include <iterator>
#include <sstream>
#include <vector>

// fields() for every lcmtypes/*.lcm type and GAP_MONITOR_TYPES, generated at build time
// (monitor/cmake/GenDecoders.cmake): a new type decodes with no code here.
#include "gap_monitor_decoders.inc"

namespace gap::monitor {

namespace {

struct Entry {
  const char* name;
  int64_t hash;
  DecodeStatus (*decode)(const void* data, int size, nlohmann::json* out);
  bool (*decodes)(const void* data, int size);
};

// Trailing bytes are allowed: authenticated channels append a MAC trailer (docs/auth.md).
template <class T>
DecodeStatus decode_as(const void* data, int size, nlohmann::json* out) {
  T m{};
  if (m.decode(data, 0, size) < 0) return DecodeStatus::kFailed;
  *out = nlohmann::json::object();
  generated::fields(m, out);
  return DecodeStatus::kOk;
}

template <class T>
bool decodes_as(const void* data, int size) {
  T m{};
  return m.decode(data, 0, size) >= 0;
}

template <class T>
Entry entry() {
  return Entry{T::getTypeName(), T::getHash(), &decode_as<T>, &decodes_as<T>};
}

#define GAP_MONITOR_ENTRY(T) entry<gap::T>(),
const std::vector<Entry>& registry() {
  static const std::vector<Entry> kTypes = {GAP_MONITOR_TYPES(GAP_MONITOR_ENTRY)};
  return kTypes;
}
#undef GAP_MONITOR_ENTRY

uint64_t be64(const unsigned char* p) noexcept {
  uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v = (v << 8) | p[i];
  return v;
}

const Entry* find(const void* data, int size) noexcept {
  if (data == nullptr || size < 8) return nullptr;
  const auto hash = static_cast<int64_t>(be64(static_cast<const unsigned char*>(data)));
  for (const auto& e : registry())
    if (e.hash == hash) return &e;
  return nullptr;
}

}  // namespace

const char* type_name_of(const void* data, int size) noexcept {
  const Entry* e = find(data, size);
  return e != nullptr ? e->name : nullptr;
}

std::vector<std::string> known_type_names() {
  std::vector<std::string> names;
  for (const auto& e : registry()) names.emplace_back(e.name);
  return names;
}

std::string fingerprint_hex(const void* data, int size) {
  if (data == nullptr || size < 8) return "";
  char text[17];
  std::snprintf(text, sizeof text, "%016llx",
                static_cast<unsigned long long>(be64(static_cast<const unsigned char*>(data))));
  return text;
}

bool peek_seq(const void* data, int size, int64_t* seq) noexcept {
  if (find(data, size) == nullptr || size < 24) return false;
  *seq = static_cast<int64_t>(be64(static_cast<const unsigned char*>(data) + 16));
  return true;
}

DecodeStatus check_decode(const void* data, int size) {
  const Entry* e = find(data, size);
  if (e == nullptr) return DecodeStatus::kUnknownType;
  return e->decodes(data, size) ? DecodeStatus::kOk : DecodeStatus::kFailed;
}

DecodeStatus decode_to_json(const void* data, int size, nlohmann::json* out) {
  const Entry* e = find(data, size);
  if (e == nullptr) return DecodeStatus::kUnknownType;
  return e->decode(data, size, out);
}

namespace {

std::string scalar_text(const nlohmann::json& v) {
  if (v.is_number_float()) {
    const double d = v.get<double>();
    char text[32];
    std::snprintf(text, sizeof text, "%.6g", d);
    return text;
  }
  if (v.is_null()) return "nan";  // nlohmann writes NaN / Inf doubles as null
  return v.dump();
}

std::string inline_text(const nlohmann::json& v) {
  if (!v.is_array()) return scalar_text(v);
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) {
    if (i > 0) s += ", ";
    s += inline_text(v[i]);
  }
  return s + "]";
}

}  // namespace

std::string json_to_text(const nlohmann::json& message, int indent) {
  std::ostringstream os;
  const std::string pad(static_cast<size_t>(indent), ' ');
  if (!message.is_object()) return pad + inline_text(message) + "\n";
  for (auto it = message.begin(); it != message.end(); ++it) {
    if (it.value().is_object()) {
      os << pad << it.key() << ":\n" << json_to_text(it.value(), indent + 2);
    } else {
      os << pad << it.key() << ": " << inline_text(it.value()) << "\n";
    }
  }
  return os.str();
}

}  // namespace gap::monitor
