#pragma once
/// @file atomic_file.hpp
/// Outputs that appear whole or not at all (docs/DEVELOPING.md, "Command-line contract": a
/// failed run leaves no output behind). A file or directory is written under a temporary
/// name in the same directory (so the rename stays on one file system) and renamed to its
/// final name once complete. A run that fails removes the temporary; one killed by a signal
/// it does not handle leaves only the hidden temporary ".STEM.tmp-PID.EXT", never a file at
/// the final name that looks complete.

#include <string>

namespace gap {

/// The temporary name beside `path`: "DIR/.STEM.tmp-PID.EXT" (hidden, unique per process,
/// with the extension of `path` last: "results.json" -> ".results.tmp-42.json").
std::string temp_path_beside(const std::string& path);

/// Writes `content` to `path` through a temporary beside it, then renames it over `path`.
/// @throws std::runtime_error naming `path` (the temporary is removed)
void write_file_atomic(const std::string& path, const std::string& content);

/// A file or directory under construction. Write it at temp(); commit() renames it to
/// final_path() (replacing a file there; a directory there must be empty); destroyed
/// without commit() (an exception on the way), the temporary is removed, recursively.
class StagedPath {
 public:
  explicit StagedPath(std::string final_path);
  ~StagedPath();
  StagedPath(const StagedPath&) = delete;
  StagedPath& operator=(const StagedPath&) = delete;

  const std::string& temp() const noexcept { return temp_; }
  const std::string& final_path() const noexcept { return final_; }
  bool committed() const noexcept { return committed_; }
  /// @throws std::runtime_error when the rename fails (the temporary is then removed too)
  void commit();

 private:
  std::string final_, temp_;
  bool committed_ = false;
};

}  // namespace gap
