#include "gap/common/clock.hpp"

#include <sys/resource.h>

#include <cerrno>
#include <cstdio>
#include <ctime>

namespace gap {

namespace {
int64_t read_us(clockid_t id) noexcept {
  timespec ts{};
  clock_gettime(id, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000 + ts.tv_nsec / 1000;
}
}  // namespace

int64_t monotonic_us() noexcept { return read_us(CLOCK_MONOTONIC); }
int64_t wall_us() noexcept { return read_us(CLOCK_REALTIME); }

void sleep_until_monotonic_us(int64_t t_us) noexcept {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(t_us / 1000000);
  ts.tv_nsec = static_cast<long>((t_us % 1000000) * 1000);
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

namespace {
double seconds(const timeval& t) noexcept { return static_cast<double>(t.tv_sec) + 1e-6 * static_cast<double>(t.tv_usec); }
double cpu_of(int who) noexcept {
  rusage u{};
  if (getrusage(who, &u) != 0) return 0.0;
  return seconds(u.ru_utime) + seconds(u.ru_stime);
}
}  // namespace

double process_cpu_seconds() noexcept { return cpu_of(RUSAGE_SELF); }
double children_cpu_seconds() noexcept { return cpu_of(RUSAGE_CHILDREN); }

std::array<double, 3> load_average() noexcept {
  std::array<double, 3> a{-1.0, -1.0, -1.0};
  if (FILE* f = std::fopen("/proc/loadavg", "r")) {
    if (std::fscanf(f, "%lf %lf %lf", &a[0], &a[1], &a[2]) != 3) a = {-1.0, -1.0, -1.0};
    std::fclose(f);
  }
  return a;
}

}  // namespace gap
