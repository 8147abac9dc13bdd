#pragma once
// A JSON file of the study directory (done.json, results.json, ...), read with errors that
// name the file. Internal to gap::study.

#include <nlohmann/json.hpp>

#include <fstream>
#include <stdexcept>
#include <string>

namespace gap::study::detail {

/// @throws std::runtime_error naming `path` when it cannot be read or is not JSON.
inline nlohmann::json read_json_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  try {
    return nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(path + ": not valid JSON: " + e.what());
  }
}

}  // namespace gap::study::detail
