#include "gap/common/atomic_file.hpp"

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <system_error>

namespace gap {

namespace fs = std::filesystem;

std::string temp_path_beside(const std::string& path) {
  fs::path p(path);
  while (!p.empty() && !p.has_filename()) p = p.parent_path();  // "dir/" names "dir"
  // The extension stays last: writers that pick the format from it (cv::imwrite) still can.
  const std::string tag = ".tmp-" + std::to_string(::getpid());
  const fs::path name = p.filename();
  return (p.parent_path() / ("." + name.stem().string() + tag + name.extension().string())).string();
}

void write_file_atomic(const std::string& path, const std::string& content) {
  StagedPath staged(path);
  std::FILE* f = std::fopen(staged.temp().c_str(), "wb");
  if (f == nullptr) throw std::runtime_error("cannot write " + path + ": " + std::strerror(errno));
  const bool written = std::fwrite(content.data(), 1, content.size(), f) == content.size();
  const int err = written ? 0 : errno;
  // fsync: a rename that reaches the disk before the data would leave an empty "complete" file after a crash.
  const bool synced = std::fflush(f) == 0 && ::fsync(::fileno(f)) == 0;
  const bool closed = std::fclose(f) == 0;
  if (!written || !synced || !closed)
    throw std::runtime_error("cannot write " + path + ": " + std::strerror(err != 0 ? err : errno));
  staged.commit();
}

StagedPath::StagedPath(std::string final_path) : final_(std::move(final_path)), temp_(temp_path_beside(final_)) {
  std::error_code ec;
  fs::remove_all(temp_, ec);  // a leftover of a killed run with the same pid
}

StagedPath::~StagedPath() {
  if (committed_) return;
  std::error_code ec;
  fs::remove_all(temp_, ec);
}

void StagedPath::commit() {
  std::error_code ec;
  fs::rename(temp_, final_, ec);
  if (ec) {
    const std::string why = ec.message();
    fs::remove_all(temp_, ec);
    throw std::runtime_error("cannot rename " + temp_ + " to " + final_ + ": " + why);
  }
  committed_ = true;
}

}  // namespace gap
