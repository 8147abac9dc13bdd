# auth: authenticated LCM channels (docs/auth.md). gap::auth holds the crypto (libsodium,
# private: no header of ours includes sodium.h); gap::common's LCM layer uses it, so it
# depends on nothing of ours.
pkg_check_modules(SODIUM REQUIRED IMPORTED_TARGET libsodium)  # libsodium-dev
gap_add_library(auth
  SOURCES src/auth.cpp src/key_file.cpp
  PUBLIC_LIBS Threads::Threads
  PRIVATE_LIBS PkgConfig::SODIUM)
gap_add_executable(gap-keygen SOURCES apps/gap_keygen.cpp LIBS gap::auth gap::common)
