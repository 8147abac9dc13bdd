// gap-keygen: make, rotate or check a robot's authentication key file (docs/auth.md).
#include <sys/stat.h>

#include <cstdio>

#include "gap/auth/auth.hpp"
#include "gap/common/app.hpp"

int main(int argc, char** argv) {
  CLI::App app{"gap-keygen: the robot's key for authenticated LCM channels (docs/auth.md).\n"
               "  gap-keygen FILE            new key (id 1), mode 0600; refuses to overwrite FILE\n"
               "  gap-keygen --rotate FILE   replace the key (id + 1): running processes take it within\n"
               "                             reload_ms and accept the old one for grace_ms\n"
               "  gap-keygen --check FILE    check permissions and format, print the key id\n"
               "Copy the file to each machine of the robot over a secure channel (scp); it must stay\n"
               "readable by its owner only.",
               "gap-keygen"};
  std::string file;
  bool rotate = false, check = false;
  app.add_option("file", file, "Key file")->required();
  app.add_flag("--rotate", rotate, "Replace an existing key with a new one (next id)");
  app.add_flag("--check", check, "Only check the file");
  return gap::run_main(app, argc, argv, [&]() -> int {
    auto fail = [](const std::string& what) { throw gap::ConfigError("gap-keygen", "", what); };
    try {
      if (rotate && check) fail("--rotate and --check exclude each other");
      struct stat st{};
      const bool exists = ::stat(file.c_str(), &st) == 0;
      if (check) {
        const gap::auth::Key k = gap::auth::read_key_file(file);
        std::printf("%s: key id %u, mode and format ok\n", file.c_str(), k.id);
        return 0;
      }
      uint32_t id = 1;
      if (rotate) {
        if (!exists) fail(file + " does not exist (make one with: gap-keygen " + file + ")");
        id = gap::auth::read_key_file(file).id + 1;
      } else if (exists) {
        fail(file + " exists; use --rotate to replace its key");
      }
      gap::auth::write_key_file(file, gap::auth::generate_key(id));
      std::printf("%s: key id %u written (mode 0600)\n", file.c_str(), id);
      return 0;
    } catch (const gap::auth::AuthError& e) {
      fail(e.what());
    }
    return 2;
  });
}
