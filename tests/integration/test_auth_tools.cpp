// Stock tools keep working with authenticated traffic (the MAC is a trailer after the LCM
// payload, docs/auth.md): lcm-logger records it as it came, gap-train dataset builds the same
// dataset from a log whose every event carries a trailer, and the Java types decode it the way
// lcm-spy does (reflection on the DataInput constructor, found by fingerprint).
#include <catch2/catch.hpp>

#include <gap/action_chunk_t.hpp>
#include <gap/estop_t.hpp>
#include <lcm/lcm-cpp.hpp>
#include <unistd.h>

#include <csignal>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>

#include "gap/auth/auth.hpp"
#include "gap/common/channels.hpp"
#include "gap/common/child_process.hpp"
#include "gap/common/clock.hpp"
#include "gap/common/lcm_node.hpp"
#include "gap/trainer/dataset.hpp"
#include "gap/trainer/dataset_builder.hpp"
#include "gap/trainer/synthetic_log.hpp"

namespace fs = std::filesystem;

namespace {

struct TempDir {
  fs::path path;
  TempDir() {
    char tmpl[] = "/tmp/gap-test-auth-tools-XXXXXX";
    path = mkdtemp(tmpl);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  std::string file(const std::string& name) const { return (path / name).string(); }
};

std::shared_ptr<gap::auth::Context> context() {
  auto keys = std::make_shared<gap::auth::KeyRing>(gap::auth::generate_key(1));
  return std::make_shared<gap::auth::Context>(gap::auth::Policy::parse("key_file=/unused;status_ms=0"), keys, "rec");
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

int run(std::vector<std::string> argv, const std::string& log) {
  gap::ChildSpec spec;
  spec.argv = std::move(argv);
  spec.output = log;
  spec.stdin_null = true;
  spec.death_signal = SIGTERM;
  gap::ChildProcess child(spec);
  return child.wait();
}

}  // namespace

TEST_CASE("gap-train dataset builds the same dataset from a log whose every event is signed", "[auth][trainer]") {
  TempDir dir;
  gap::trainer::SyntheticLogSpec spec;
  spec.episodes = 2;
  gap::trainer::write_synthetic_log(dir.file("plain.lcmlog"), spec);
  // The same events, each with a trailer (as gap-record writes a stack with auth on).
  auto ctx = context();
  uint64_t events = 0;
  {
    lcm::LogFile in(dir.file("plain.lcmlog"), "r");
    lcm::LogFile out(dir.file("signed.lcmlog"), "w");
    REQUIRE(in.good());
    REQUIRE(out.good());
    std::vector<uint8_t> buf;
    for (const lcm::LogEvent* ev = in.readNextEvent(); ev != nullptr; ev = in.readNextEvent()) {
      buf.assign(static_cast<const uint8_t*>(ev->data), static_cast<const uint8_t*>(ev->data) + ev->datalen);
      buf.resize(buf.size() + gap::auth::kTrailerBytes);
      gap::auth::Signer(ctx, ev->channel).sign(buf.data(), static_cast<size_t>(ev->datalen));
      lcm::LogEvent e = *ev;
      e.data = buf.data();
      e.datalen = static_cast<int32_t>(buf.size());
      REQUIRE(out.writeEvent(&e) == 0);
      ++events;
    }
  }
  REQUIRE(events > 100);
  gap::trainer::BuildOptions opt;
  opt.image_width = 16;
  opt.image_height = 12;
  const auto plain = gap::trainer::build_dataset({dir.file("plain.lcmlog")}, dir.file("ds_plain"), opt);
  const auto with_mac = gap::trainer::build_dataset({dir.file("signed.lcmlog")}, dir.file("ds_signed"), opt);
  CHECK(with_mac.episodes_kept == 2);
  CHECK(with_mac.episodes_kept == plain.episodes_kept);
  CHECK(with_mac.samples == plain.samples);
  CHECK(with_mac.policy_actions == plain.policy_actions);
  CHECK(with_mac.dropped == plain.dropped);
  const auto a = gap::trainer::Dataset::open(dir.file("ds_plain"));
  const auto b = gap::trainer::Dataset::open(dir.file("ds_signed"));
  REQUIRE(a.num_samples() == b.num_samples());
  const auto n = static_cast<size_t>(a.num_samples());
  CHECK(std::memcmp(a.state(), b.state(), n * 7 * sizeof(float)) == 0);
  CHECK(std::memcmp(a.action(), b.action(), n * static_cast<size_t>(a.horizon()) * 8 * sizeof(float)) == 0);
}

TEST_CASE("lcm-logger records signed messages with their trailer and they still verify from the log", "[auth][process]") {
  TempDir dir;
  const std::string url = "udpm://239.255.76.67:" + std::to_string(8500 + ::getpid() % 150) + "?ttl=0";
  gap::ChildSpec spec;
  spec.argv = {"lcm-logger", "--lcm-url=" + url, "--quiet", dir.file("rec.lcmlog")};
  spec.output = dir.file("logger.out");
  spec.stdin_null = true;
  spec.death_signal = SIGTERM;
  gap::ChildProcess logger(spec);
  auto ctx = context();
  gap::LcmNode node(url, ctx);
  gap::Publisher<gap::estop_t> pub(node, gap::channels::kEstop);
  REQUIRE(pub.signs());
  // Publish until the logger has written some (it needs a moment to subscribe).
  gap::estop_t e{};
  e.source = "test";
  e.reason = "log";
  const int64_t deadline = gap::monotonic_us() + 30000000;
  while (gap::monotonic_us() < deadline) {
    pub.publish(&e);
    usleep(20000);
    std::error_code ec;
    if (fs::exists(dir.file("rec.lcmlog"), ec) && fs::file_size(dir.file("rec.lcmlog"), ec) > 2000) break;
  }
  for (int i = 0; i < 10; ++i) pub.publish(&e);
  usleep(200000);
  CHECK(logger.stop(SIGINT, 10.0) == 0);
  lcm::LogFile log(dir.file("rec.lcmlog"), "r");
  REQUIRE(log.good());
  gap::auth::Verifier verifier(ctx, *ctx->policy().find(gap::channels::kEstop));
  int n = 0, ok = 0;
  for (const lcm::LogEvent* ev = log.readNextEvent(); ev != nullptr; ev = log.readNextEvent()) {
    ++n;
    size_t payload = 0;
    const auto* d = static_cast<const uint8_t*>(ev->data);
    if (verifier.verify(d, static_cast<size_t>(ev->datalen), &payload) == gap::auth::Verdict::kOk) ++ok;
    gap::estop_t back{};
    CHECK(back.decode(ev->data, 0, ev->datalen) == static_cast<int>(payload));
    CHECK(back.reason == "log");
  }
  CHECK(n > 10);
  CHECK(ok == n);  // in order, within the window: as sent
}

TEST_CASE("the Java types decode signed messages as lcm-spy does", "[auth][lcm-spy][process]") {
  TempDir dir;
  auto ctx = context();
  gap::LcmNode node("memq://", ctx);
  gap::action_chunk_t c{};
  c.seq = 41;
  c.horizon = 2;
  c.dt = 0.1;
  c.num_joints = 0;
  c.source = "signed-source";
  c.position.assign(2, std::vector<double>{0.25, 0.5, 0.75});
  c.orientation.assign(2, std::vector<double>{1, 0, 0, 0});
  c.gripper.assign(2, 1.0);
  std::vector<uint8_t> buf(static_cast<size_t>(c.getEncodedSize()) + gap::auth::kTrailerBytes);
  c.encode(buf.data(), 0, c.getEncodedSize());
  gap::auth::Signer(ctx, gap::channels::kPolicyAction).sign(buf.data(), static_cast<size_t>(c.getEncodedSize()));
  std::ofstream(dir.file("chunk.bin"), std::ios::binary).write(reinterpret_cast<const char*>(buf.data()),
                                                                 static_cast<std::streamsize>(buf.size()));
  // lcm-spy: the class whose fingerprint matches the first 8 bytes, then its DataInput
  // constructor over the whole datagram.
  std::ofstream(dir.file("Decode.java"))
      << "import java.nio.file.*;\n"
         "public class Decode {\n"
         "  public static void main(String[] a) throws Exception {\n"
         "    byte[] data = Files.readAllBytes(Paths.get(a[0]));\n"
         "    long fp = java.nio.ByteBuffer.wrap(data, 0, 8).getLong();\n"
         "    Class<?> cls = Class.forName(\"gap.action_chunk_t\");\n"
         "    if (cls.getField(\"LCM_FINGERPRINT\").getLong(null) != fp) throw new RuntimeException(\"fingerprint\");\n"
         "    Object o = cls.getConstructor(java.io.DataInput.class)\n"
         "        .newInstance(new lcm.lcm.LCMDataInputStream(data, 0, data.length));\n"
         "    gap.action_chunk_t m = (gap.action_chunk_t) o;\n"
         "    System.out.println(\"decoded seq=\" + m.seq + \" source=\" + m.source + \" y=\" + m.position[1][1]);\n"
         "  }\n"
         "}\n";
  const std::string cp = "/usr/share/java/lcm.jar:" + std::string(GAP_BINARY_DIR) + "/lcmtypes/gap_lcmtypes.jar";
  const int code = run({"java", "-cp", cp, dir.file("Decode.java"), dir.file("chunk.bin")}, dir.file("java.out"));
  const std::string out = read_text(dir.file("java.out"));
  INFO(out);
  CHECK(code == 0);
  CHECK_THAT(out, Catch::Contains("decoded seq=41 source=signed-source y=0.5"));
}
