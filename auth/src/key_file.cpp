// Key files: `id N` and `key <64 hex digits>` lines, mode 0600, owned by the user (docs/auth.md).
#include <fcntl.h>
#include <sodium.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <sstream>

#include "gap/auth/auth.hpp"

namespace gap::auth {

namespace {

constexpr size_t kMaxKeyFileBytes = 4096;

std::string errno_text() { return std::strerror(errno); }

}  // namespace

Key generate_key(uint32_t id) {
  if (sodium_init() < 0) throw AuthError("libsodium cannot be initialised");
  Key k;
  k.id = id;
  randombytes_buf(k.bytes.data(), k.bytes.size());
  return k;
}

Key read_key_file(const std::string& path) {
  // open + fstat: the checks are about the file actually read, not a name that may change.
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw AuthError(path + ": cannot open key file: " + errno_text() + " (make one with gap-keygen)");
  struct stat st{};
  if (::fstat(fd, &st) != 0) {
    ::close(fd);
    throw AuthError(path + ": cannot stat key file: " + errno_text());
  }
  if (!S_ISREG(st.st_mode)) {
    ::close(fd);
    throw AuthError(path + ": key file is not a regular file");
  }
  if ((st.st_mode & 077) != 0) {
    ::close(fd);
    char mode[8];
    std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(st.st_mode & 07777));
    throw AuthError(path + ": key file is accessible by group or others (mode " + mode +
                    "); refusing to use it: chmod 600 " + path);
  }
  if (st.st_uid != ::geteuid() && st.st_uid != 0) {
    ::close(fd);
    throw AuthError(path + ": key file is owned by another user (uid " + std::to_string(st.st_uid) + ")");
  }
  std::string text;
  char buf[512];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      ::close(fd);
      throw AuthError(path + ": cannot read key file: " + errno_text());
    }
    if (n == 0) break;
    text.append(buf, static_cast<size_t>(n));
    if (text.size() > kMaxKeyFileBytes) {
      ::close(fd);
      throw AuthError(path + ": key file is larger than " + std::to_string(kMaxKeyFileBytes) + " bytes");
    }
  }
  ::close(fd);

  Key k;
  bool have_id = false, have_key = false;
  std::istringstream in(text);
  std::string line;
  int lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    std::string word, value, extra;
    ls >> word >> value;
    const std::string where = path + ":" + std::to_string(lineno) + ": ";
    if (ls >> extra) throw AuthError(where + "expected 'id N' or 'key HEX'");
    if (word == "id") {
      char* end = nullptr;
      errno = 0;
      const unsigned long long v = std::strtoull(value.c_str(), &end, 10);
      if (value.empty() || *end != '\0' || errno != 0 || v > 0xffffffffULL || value[0] == '-')
        throw AuthError(where + "id must be an integer in [0, 4294967295]");
      k.id = static_cast<uint32_t>(v);
      have_id = true;
    } else if (word == "key") {
      size_t len = 0;
      if (value.size() != 2 * kKeyBytes ||
          sodium_hex2bin(k.bytes.data(), k.bytes.size(), value.c_str(), value.size(), nullptr, &len, nullptr) != 0 ||
          len != kKeyBytes)
        throw AuthError(where + "key must be " + std::to_string(2 * kKeyBytes) + " hexadecimal digits");
      have_key = true;
    } else {
      throw AuthError(where + "unknown entry '" + word + "' (expected id, key)");
    }
  }
  if (!have_id || !have_key) throw AuthError(path + ": key file needs an 'id' and a 'key' line");
  return k;
}

void write_key_file(const std::string& path, const Key& key) {
  char hex[2 * kKeyBytes + 1];
  sodium_bin2hex(hex, sizeof hex, key.bytes.data(), key.bytes.size());
  std::ostringstream os;
  os << "# gap-stack authentication key (gap-keygen; docs/auth.md). Secret: mode 0600, owner only.\n"
     << "id " << key.id << "\nkey " << hex << "\n";
  sodium_memzero(hex, sizeof hex);
  const std::string text = os.str();
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  // O_EXCL + 0600: never through an existing file or a wider umask.
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
  if (fd < 0) throw AuthError(tmp + ": cannot create: " + errno_text());
  size_t off = 0;
  while (off < text.size()) {
    const ssize_t n = ::write(fd, text.data() + off, text.size() - off);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      ::close(fd);
      ::unlink(tmp.c_str());
      throw AuthError(tmp + ": cannot write: " + errno_text());
    }
    off += static_cast<size_t>(n);
  }
  if (::fchmod(fd, 0600) != 0 || ::fsync(fd) != 0 || ::close(fd) != 0) {
    ::unlink(tmp.c_str());
    throw AuthError(tmp + ": cannot finish: " + errno_text());
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    ::unlink(tmp.c_str());
    throw AuthError(path + ": cannot replace: " + errno_text());
  }
}

}  // namespace gap::auth
