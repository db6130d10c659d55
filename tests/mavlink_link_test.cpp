// The autopilot link of mavloc-localize on the tiny synthetic flight,
// against a stand-in autopilot on 127.0.0.1 (a thread of this test): it
// answers the localizer's HEARTBEAT and plays the flight's GPS, heading and
// sonar in real time at an autopilot's usual rates (HEARTBEAT 1 Hz,
// GPS_RAW_INT 5 Hz, ATTITUDE 50 Hz, DISTANCE_SENSOR 10 Hz), and records
// everything the localizer sends.
//
// - Without frames.csv priors, the link's priors give the same recall as
//   frames.csv does (within 1 point).
// - node-mavlink, an independent decoder, checks the captured bytes of the
//   ODOMETRY, VISION_POSITION_ESTIMATE and GPS_INPUT runs against poses.csv
//   (tests/mavlink/check_capture.js).
// - Random bytes, bit-flipped and truncated packets and 10 MB/s of junk for
//   10 s on the link neither crash the run nor change its poses.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "common/dataset_io.h"
#include "common/geodesy.h"
#include "common/random.h"
#include "runtime/mavlink/frame.h"
#include "runtime/mavlink/local_ned.h"
#include "runtime/mavlink/world_conversion.h"
#include "tools/geodesy_world_conversion.h"
#include "tests/test_util.h"
#include "tests/tiny_world.h"
#include "tools/eval/evaluation.h"

namespace fs = std::filesystem;

namespace mavloc {
namespace {

using namespace mavlink;
using Clock = std::chrono::steady_clock;

constexpr uint8_t kStandInSystem = 7;  // not 1: the localizer must take the autopilot's id
constexpr uint8_t kMavTypeQuadrotor = 2;
constexpr uint8_t kMavAutopilotPx4 = 12;

// The flight's priors as an autopilot would report them.
struct FlightPriors {
  std::vector<double> t_s, lat_deg, lon_deg, height_m, true_yaw_rad, agl_m;  // agl_m empty: the flight has no sonar

  // Linear interpolation at t (clamped to the flight); yaw unwrapped.
  double At(const std::vector<double>& v, double t, bool angle = false) const {
    if (t <= t_s.front()) return v.front();
    if (t >= t_s.back()) return v.back();
    size_t i = 1;
    while (t_s[i] < t) ++i;
    const double w = (t - t_s[i - 1]) / (t_s[i] - t_s[i - 1]);
    double d = v[i] - v[i - 1];
    if (angle) d = std::remainder(d, 2 * kPi);
    return v[i - 1] + w * d;
  }
};

FlightPriors ReadFlightPriors(const std::string& dataset, const std::string& flight) {
  const std::vector<FrameRecord> frames = ReadFrames(dataset + "/flights/" + flight + "/frames.csv");
  const Geodesy geodesy(ReadDatasetInfo(dataset + "/dataset.json").crs);
  const GeodesyWorldConversion conversion(geodesy);
  FlightPriors p;
  for (const FrameRecord& f : frames) {
    if (!f.gps_lat_deg || !f.mag_yaw_deg || !f.gps_height_m) continue;
    // mag_yaw_deg is from grid north; ATTITUDE's yaw from true north.
    const double convergence = GridConvergenceRad(conversion, *f.gps_lat_deg, *f.gps_lon_deg, *f.gps_height_m);
    p.t_s.push_back(f.t_s);
    p.lat_deg.push_back(*f.gps_lat_deg);
    p.lon_deg.push_back(*f.gps_lon_deg);
    p.height_m.push_back(*f.gps_height_m);
    p.true_yaw_rad.push_back(DegToRad(*f.mag_yaw_deg) - convergence);
    if (f.agl_m) p.agl_m.push_back(*f.agl_m);
  }
  if (p.agl_m.size() != p.t_s.size()) p.agl_m.clear();  // a sonar on some frames only: none sent
  return p;
}

// What else the stand-in puts on the link.
struct Fuzz {
  bool enabled = false;
  double flood_bytes_per_s = 10e6;
  double flood_s = 10;
};

class StandInAutopilot {
 public:
  StandInAutopilot(const FlightPriors& priors, const Fuzz& fuzz, uint64_t seed)
      : priors_(priors), fuzz_(fuzz), rng_(seed) {
    fd_ = ::socket(AF_INET, SOCK_DGRAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = 0;
    EXPECT_EQ(::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    socklen_t n = sizeof a;
    ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &n);
    port_ = ntohs(a.sin_port);
    thread_ = std::thread([this] { Run(); });
  }
  ~StandInAutopilot() {
    stop_ = true;
    thread_.join();
    ::close(fd_);
  }
  int port() const { return port_; }
  std::vector<uint8_t> capture() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return capture_;
  }
  long long junk_bytes() const { return junk_bytes_; }

 private:
  void Run() {
    uint8_t buffer[4096];
    bool peer_known = false;
    Clock::time_point start{}, next_hb{}, next_gps{}, next_att{}, next_range{}, next_fuzz{};
    while (!stop_) {
      sockaddr_in from{};
      socklen_t n = sizeof from;
      const ssize_t got = ::recvfrom(fd_, buffer, sizeof buffer, MSG_DONTWAIT, reinterpret_cast<sockaddr*>(&from), &n);
      if (got > 0) {
        std::lock_guard<std::mutex> lock(mutex_);
        capture_.insert(capture_.end(), buffer, buffer + got);
        if (!peer_known) {
          peer_ = from;
          peer_known = true;
          start = next_hb = next_gps = next_att = next_range = next_fuzz = Clock::now();
        }
        continue;
      }
      if (!peer_known) {
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
        continue;
      }
      const Clock::time_point now = Clock::now();
      // The autopilot's time since boot is the flight's time; the flight starts at the first HEARTBEAT heard.
      const double t = priors_.t_s.front() + std::chrono::duration<double>(now - start).count();
      const uint32_t boot_ms = static_cast<uint32_t>(std::llround(t * 1000));
      if (now >= next_hb) {
        next_hb += std::chrono::milliseconds(1000);
        Heartbeat hb;
        hb.type = kMavTypeQuadrotor;
        hb.autopilot = kMavAutopilotPx4;
        hb.system_status = kMavStateActive;
        Send(hb);
      }
      if (now >= next_gps) {
        next_gps += std::chrono::milliseconds(200);
        GpsRawInt g;
        g.time_usec = static_cast<uint64_t>(boot_ms) * 1000;
        g.fix_type = kGpsFixType3d;
        g.lat = static_cast<int32_t>(std::llround(priors_.At(priors_.lat_deg, t) * 1e7));
        g.lon = static_cast<int32_t>(std::llround(priors_.At(priors_.lon_deg, t) * 1e7));
        g.alt = static_cast<int32_t>(std::llround(priors_.At(priors_.height_m, t) * 1e3));
        g.satellites_visible = 12;
        Send(g);
      }
      if (now >= next_att) {
        next_att += std::chrono::milliseconds(20);
        Attitude a;
        a.time_boot_ms = boot_ms;
        a.yaw = static_cast<float>(std::remainder(priors_.At(priors_.true_yaw_rad, t, true), 2 * kPi));
        Send(a);
      }
      if (!priors_.agl_m.empty() && now >= next_range) {
        next_range += std::chrono::milliseconds(100);
        DistanceSensor d;
        d.time_boot_ms = boot_ms;
        d.min_distance = 20;
        d.max_distance = 4000;
        d.current_distance = static_cast<uint16_t>(std::lround(priors_.At(priors_.agl_m, t) * 100));
        d.orientation = kMavSensorRotationPitch270;
        Send(d);
      }
      if (fuzz_.enabled && now >= next_fuzz) {
        next_fuzz += std::chrono::milliseconds(1);
        SendJunk(std::chrono::duration<double>(now - start).count());
      }
      std::this_thread::sleep_for(std::chrono::microseconds(500));
    }
  }

  template <class M> void Send(const M& m) {
    uint8_t frame[kMaxPacket];
    const size_t n = Encode(m, &endpoint_, frame);
    SendBytes(frame, n);
    if (!fuzz_.enabled) return;
    // A bit-flipped copy and a truncated copy of every packet.
    uint8_t bad[kMaxPacket];
    std::memcpy(bad, frame, n);
    bad[1 + RandomIndex(rng_, static_cast<uint32_t>(n - 1))] ^= static_cast<uint8_t>(1u << RandomIndex(rng_, 8));
    SendBytes(bad, n);
    SendBytes(frame, 1 + RandomIndex(rng_, static_cast<uint32_t>(n - 1)));
  }

  // Each millisecond: random bytes, and during the flood its share of 10 MB/s.
  void SendJunk(double elapsed_s) {
    uint8_t junk[1400];
    const uint32_t n = 1 + RandomIndex(rng_, 64);
    for (uint32_t i = 0; i < n; ++i) junk[i] = static_cast<uint8_t>(RandomU64(rng_));
    SendBytes(junk, n);
    if (elapsed_s > fuzz_.flood_s) return;
    long long budget = static_cast<long long>(fuzz_.flood_bytes_per_s / 1000.0);
    while (budget > 0) {
      const size_t k = static_cast<size_t>(std::min<long long>(budget, sizeof junk));
      for (size_t i = 0; i < k; ++i) {
        const uint32_t r = RandomIndex(rng_, 64);
        junk[i] = r == 0 ? kMagicV2 : r == 1 ? kMagicV1 : static_cast<uint8_t>(RandomU64(rng_));
      }
      SendBytes(junk, k);
      budget -= static_cast<long long>(k);
    }
  }

  void SendBytes(const uint8_t* bytes, size_t n) {
    if (::sendto(fd_, bytes, n, 0, reinterpret_cast<const sockaddr*>(&peer_), sizeof peer_) > 0 &&
        fuzz_.enabled)
      junk_bytes_ += static_cast<long long>(n);
  }

  const FlightPriors& priors_;
  Fuzz fuzz_;
  uint64_t rng_;
  int fd_ = -1;
  int port_ = 0;
  sockaddr_in peer_{};
  Endpoint endpoint_{kStandInSystem, 1, 0};
  std::atomic<bool> stop_{false};
  std::atomic<long long> junk_bytes_{0};
  mutable std::mutex mutex_;
  std::vector<uint8_t> capture_;
  std::thread thread_;
};

// A copy of a flight whose frames.csv has no priors (GPS, heading, sonar):
// the images and camera.yaml are links to the original.
std::string FlightWithoutPriors(const std::string& flight_dir, const testing::ScratchDir& scratch) {
  const std::string dir = scratch.File("flight_no_priors");
  fs::create_directories(dir);
  fs::create_directory_symlink(fs::absolute(flight_dir + "/images"), dir + "/images");
  fs::create_symlink(fs::absolute(flight_dir + "/camera.yaml"), dir + "/camera.yaml");
  std::vector<FrameRecord> frames = ReadFrames(flight_dir + "/frames.csv");
  for (FrameRecord& f : frames) {
    f.gps_lat_deg.reset();
    f.gps_lon_deg.reset();
    f.gps_height_m.reset();
    f.mag_yaw_deg.reset();
    f.agl_m.reset();
  }
  WriteFrames(dir + "/frames.csv", frames);
  return dir;
}

struct LocalizeRun {
  std::string poses, log;
  std::vector<PoseRecord> rows;
};

LocalizeRun Localize(const testing::World& world, const std::string& flight_dir, const std::string& extra,
             const testing::ScratchDir& scratch, const std::string& tag) {
  LocalizeRun run;
  run.poses = scratch.File(tag + ".poses.csv");
  run.log = scratch.File(tag + ".log");
  const std::string cmd = (fs::path(MAVLOC_BIN_DIR) / "mavloc-localize").string() + " --db " + world.tile +
                          " --flight " + flight_dir + " --out " + run.poses + " --deterministic " + extra + " > " +
                          run.log + " 2>&1";
  EXPECT_EQ(std::system(cmd.c_str()), 0) << testing::ReadText(run.log);
  run.rows = ReadPoses(run.poses);
  return run;
}

FlightMetrics Score(const testing::World& world, const LocalizeRun& run) {
  return EvaluateFlight(ReadFrameTruth(world.dataset + "/groundtruth/flights/flight_00.csv"), run.rows, run.poses);
}

std::string Link(const StandInAutopilot& autopilot) {
  return "--mavlink udp:127.0.0.1:" + std::to_string(autopilot.port());
}

// Runs the independent decoder on a capture; returns its output, expects exit 0.
void CheckWithNodeMavlink(const std::vector<uint8_t>& capture, const LocalizeRun& run, const std::string& mode,
                          const testing::ScratchDir& scratch) {
  const std::string path = scratch.File(mode + ".capture");
  std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(capture.data()),
                                              static_cast<std::streamsize>(capture.size()));
  const std::string out = scratch.File(mode + ".node.txt");
  const std::string cmd = "NODE_PATH=" + std::string(MAVLOC_NODE_MODULES) + " node " + MAVLOC_SOURCE_DIR +
                          "/tests/mavlink/check_capture.js " + path + " " + run.poses + " " + mode + " > " + out +
                          " 2>&1";
  const int rc = std::system(cmd.c_str());
  const std::string text = testing::ReadText(out);
  std::cerr << text;
  EXPECT_EQ(rc, 0) << text;
  EXPECT_NE(text.find(" 0 failed"), std::string::npos) << text;
}

// Pose columns of a row (everything but the wall time `ms`).
std::string PoseColumns(const PoseRecord& r) {
  PoseRecord copy = r;
  copy.ms = 0;
  return FormatPoseRow(copy);
}

const std::string& FlightDir() {
  static const std::string dir = testing::TinyWorld().dataset + "/flights/flight_00";
  return dir;
}

const LocalizeRun& ReferenceRun(const testing::ScratchDir& scratch) {
  static const LocalizeRun run = Localize(testing::TinyWorld(), FlightDir(), "", scratch, "reference");
  return run;
}

class AutopilotLinkTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { scratch_ = new testing::ScratchDir("mavlink_link"); }
  static void TearDownTestSuite() {
    delete scratch_;
    scratch_ = nullptr;
  }
  static testing::ScratchDir* scratch_;
};
testing::ScratchDir* AutopilotLinkTest::scratch_ = nullptr;

TEST_F(AutopilotLinkTest, AutopilotPriorsGiveTheRecallOfFramesCsvAndDecodeIndependently) {
  const testing::World& world = testing::TinyWorld();
  const LocalizeRun& reference = ReferenceRun(*scratch_);
  const FlightPriors priors = ReadFlightPriors(world.dataset, "flight_00");
  ASSERT_GE(priors.t_s.size(), 10u);
  const std::string bare = FlightWithoutPriors(FlightDir(), *scratch_);

  const LocalizeRun without = Localize(world, bare, "", *scratch_, "no_priors");
  StandInAutopilot autopilot(priors, Fuzz{}, testing::TestSeed());
  const LocalizeRun linked = Localize(world, bare, Link(autopilot), *scratch_, "linked");

  const FlightMetrics ref = Score(world, reference);
  const FlightMetrics got = Score(world, linked);
  const FlightMetrics none = Score(world, without);
  std::cerr << FormatMetricsTable(ref, "frames.csv priors") << FormatMetricsTable(got, "autopilot priors")
            << FormatMetricsTable(none, "no priors");
  for (size_t k = 0; k < got.recall.size(); ++k) EXPECT_NEAR(got.recall[k], ref.recall[k], 0.01) << k;
  EXPECT_EQ(got.ok, ref.ok);
  // Every frame got its priors from the link (the sonar's only if the flight has one).
  const std::string log = testing::ReadText(linked.log);
  const size_t frames = linked.rows.size();
  const size_t agl = priors.agl_m.empty() ? 0 : frames;
  const std::string expected = "priors from the autopilot for " + std::to_string(frames) + " frames: gps " +
                               std::to_string(frames) + ", yaw " + std::to_string(frames) + ", agl " +
                               std::to_string(agl);
  EXPECT_NE(log.find(expected), std::string::npos) << log;
  CheckWithNodeMavlink(autopilot.capture(), linked, "odometry", *scratch_);
}

TEST_F(AutopilotLinkTest, VisionAndGpsInputDecodeIndependently) {
  const testing::World& world = testing::TinyWorld();
  const FlightPriors priors = ReadFlightPriors(world.dataset, "flight_00");
  for (const std::string mode : {"vision", "gps"}) {
    StandInAutopilot autopilot(priors, Fuzz{}, testing::TestSeed());
    const LocalizeRun run = Localize(world, FlightDir(), Link(autopilot) + " --mavlink-out " + mode, *scratch_, mode);
    CheckWithNodeMavlink(autopilot.capture(), run, mode, *scratch_);
  }
}

TEST_F(AutopilotLinkTest, JunkOnTheLinkLeavesThePosesUnchanged) {
  const testing::World& world = testing::TinyWorld();
  const LocalizeRun& reference = ReferenceRun(*scratch_);
  const FlightPriors priors = ReadFlightPriors(world.dataset, "flight_00");
  Fuzz fuzz;
  fuzz.enabled = true;
  StandInAutopilot autopilot(priors, fuzz, testing::TestSeed());
  const LocalizeRun fuzzed = Localize(world, FlightDir(), Link(autopilot), *scratch_, "fuzzed");
  ASSERT_EQ(fuzzed.rows.size(), reference.rows.size());
  for (size_t i = 0; i < reference.rows.size(); ++i)
    EXPECT_EQ(PoseColumns(fuzzed.rows[i]), PoseColumns(reference.rows[i])) << i;
  // The junk was there and was counted.
  EXPECT_GT(autopilot.junk_bytes(), 50'000'000);
  const std::string log = testing::ReadText(fuzzed.log);
  std::cerr << log;
  EXPECT_NE(log.find("bad crc"), std::string::npos);
}

}  // namespace
}  // namespace mavloc
