// mavloc-bench mavlink: how long after a pose is known its ODOMETRY is on
// the wire. The pose publisher of mavloc-localize (runtime/mavlink/) sends
// over UDP to a receiver on 127.0.0.1 in this process; a receiver thread
// stamps each datagram's arrival. Frames come at --rate Hz (default 30, a
// camera's) for --frames frames. The baseline in the same run is a bare
// sendto of a datagram of ODOMETRY's size on the same kind of socket: the
// transport's own floor. Also counts heap allocations per published pose
// after the first ten.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <mutex>
#include <thread>
#include <vector>

#include "common/error.h"
#include "common/geodesy.h"
#include "runtime/localizer.h"
#include "runtime/mavlink/frame.h"
#include "runtime/mavlink/link.h"
#include "runtime/mavlink/publisher.h"
#include "runtime/mavlink/transport.h"
#include "runtime/mavlink/world_conversion.h"
#include "tools/geodesy_world_conversion.h"
#include "tools/bench/bench_util.h"

namespace mavloc::bench {
namespace {

using Clock = std::chrono::steady_clock;

// A UDP socket on 127.0.0.1 that records when each ODOMETRY (or any
// datagram, for the baseline) arrives.
class Receiver {
 public:
  explicit Receiver(bool odometry_only) : odometry_only_(odometry_only) {
    fd_ = ::socket(AF_INET, SOCK_DGRAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) throw InputError("udp", "cannot bind");
    socklen_t n = sizeof a;
    ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &n);
    port_ = ntohs(a.sin_port);
    arrivals_.reserve(100000);
    thread_ = std::thread([this] { Run(); });
  }
  ~Receiver() {
    stop_ = true;
    thread_.join();
    ::close(fd_);
  }
  int port() const { return port_; }
  int fd() const { return fd_; }
  std::vector<Clock::time_point> arrivals() {
    std::lock_guard<std::mutex> lock(mutex_);
    return arrivals_;
  }

 private:
  void Run() {
    uint8_t buffer[2048];
    mavlink::Parser parser;
    while (!stop_) {
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, 20) <= 0) continue;
      const ssize_t got = ::recv(fd_, buffer, sizeof buffer, 0);
      const Clock::time_point now = Clock::now();
      if (got <= 0) continue;
      bool odometry = false;
      parser.Feed(buffer, static_cast<size_t>(got),
                  [&](const mavlink::Packet& packet) { odometry = odometry || packet.Is<mavlink::Odometry>(); });
      if (odometry || !odometry_only_) {
        std::lock_guard<std::mutex> lock(mutex_);
        arrivals_.push_back(now);
      }
    }
  }
  bool odometry_only_;
  int fd_ = -1, port_ = 0;
  std::atomic<bool> stop_{false};
  std::mutex mutex_;
  std::vector<Clock::time_point> arrivals_;
  std::thread thread_;
};

struct Latencies {
  std::vector<double> to_arrival_ms;  // pose known -> datagram received
  std::vector<double> call_ms;        // the Publish / sendto call itself
  long long allocations = 0;          // after the first 10 frames
  long long lost = 0;
};

PoseRecord SyntheticPose(long long k, double t_s, const Geodesy& geodesy) {
  PoseRecord r;
  r.frame_id = k;
  r.t_s = t_s;
  r.status = PoseStatus::kOk;
  r.source = PoseSource::kGlobal;
  r.has_pose = true;
  const double a = 0.05 * static_cast<double>(k);
  r.world_from_cam.position = Vec3(683000 + 20 * std::cos(a), 248000 + 20 * std::sin(a), 440);
  r.world_from_cam.world_from_cam = WorldFromCamFromBody(WorldFromBody({RadToDeg(a), 2, -1}));
  const Vec3 wgs = geodesy.Wgs84FromWorld(r.world_from_cam.position);
  r.lat_deg = wgs.x();
  r.lon_deg = wgs.y();
  r.yaw_deg = RadToDeg(a);
  r.covariance = Eigen::Matrix4d::Identity() * 0.04;
  r.covariance(3, 3) = 0.25;
  return r;
}

template <class SendOne> Latencies Measure(Receiver& receiver, int frames, double rate_hz, SendOne send_one) {
  Latencies out;
  out.call_ms.reserve(static_cast<size_t>(frames));
  std::vector<Clock::time_point> known(static_cast<size_t>(frames));
  const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / rate_hz));
  Clock::time_point next = Clock::now();
  for (int k = 0; k < frames; ++k) {
    std::this_thread::sleep_until(next);
    next += period;
    if (k == 10) StartCountingAllocations();
    known[static_cast<size_t>(k)] = Clock::now();
    send_one(k);
    out.call_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - known[static_cast<size_t>(k)]).count());
  }
  out.allocations = StopCountingAllocations();
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  const std::vector<Clock::time_point> arrivals = receiver.arrivals();
  out.lost = frames - static_cast<long long>(arrivals.size());
  for (size_t i = 0; i < arrivals.size() && i < known.size(); ++i)
    out.to_arrival_ms.push_back(std::chrono::duration<double, std::milli>(arrivals[i] - known[i]).count());
  return out;
}

double ShareWithin1Ms(const std::vector<double>& ms) {
  long long within = 0;
  for (double v : ms) within += v <= 1.0;
  return ms.empty() ? 0.0 : 100.0 * static_cast<double>(within) / static_cast<double>(ms.size());
}

double MaxOf(const std::vector<double>& v) { return v.empty() ? 0.0 : *std::max_element(v.begin(), v.end()); }

std::vector<std::string> Row(const std::string& name, const Latencies& l, int frames, const Latencies* baseline) {
  const double sent = QuantileOf(l.call_ms, 0.5), arrived = QuantileOf(l.to_arrival_ms, 0.5);
  auto ratio = [&](double value, double base) { return baseline && base > 0 ? Fmt("%.2fx", value / base) : std::string("1.00x"); };
  return {name,
          Fmt("%d", frames),
          Fmt("%lld", l.lost),
          Fmt("%.3f / %.3f / %.3f", sent, QuantileOf(l.call_ms, 0.99), MaxOf(l.call_ms)),
          Fmt("%.1f%%", ShareWithin1Ms(l.call_ms)),
          Fmt("%.3f / %.3f / %.3f", arrived, QuantileOf(l.to_arrival_ms, 0.99), MaxOf(l.to_arrival_ms)),
          Fmt("%.1f%%", ShareWithin1Ms(l.to_arrival_ms)),
          ratio(sent, baseline ? QuantileOf(baseline->call_ms, 0.5) : 0),
          ratio(arrived, baseline ? QuantileOf(baseline->to_arrival_ms, 0.5) : 0),
          Fmt("%.2f", frames > 10 ? static_cast<double>(l.allocations) / (frames - 10) : 0.0)};
}

}  // namespace

int RunMavlink(const Args& args) {
  const int frames = static_cast<int>(args.Number("frames", 300));
  const double rate_hz = args.Number("rate", 30);
  if (frames < 20 || !(rate_hz > 0 && rate_hz <= 1000)) throw InputError("arguments", "--frames >= 20, --rate in (0, 1000]");
  const Geodesy geodesy(kCrsLv03);
  const mavlink::GeodesyWorldConversion conversion(geodesy);

  // Baseline: a bare 245-byte datagram (ODOMETRY's size) per frame.
  Latencies baseline;
  {
    Receiver receiver(false);
    const int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
    sockaddr_in to{};
    to.sin_family = AF_INET;
    to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    to.sin_port = htons(static_cast<uint16_t>(receiver.port()));
    uint8_t bytes[245] = {};
    baseline = Measure(receiver, frames, rate_hz, [&](int) {
      ::sendto(fd, bytes, sizeof bytes, 0, reinterpret_cast<const sockaddr*>(&to), sizeof to);
    });
    ::close(fd);
  }

  // The publisher: pose known -> ODOMETRY encoded and sent.
  Latencies odometry;
  {
    Receiver receiver(true);
    mavlink::LinkOptions options;
    mavlink::MavlinkLink link(mavlink::OpenTransport("udp:127.0.0.1:" + std::to_string(receiver.port())), options);
    link.Start();
    mavlink::PosePublisher publisher(link, conversion, mavlink::PublisherOptions{});
    PreparedFrame frame(16);
    std::vector<PoseRecord> poses;
    for (int k = 0; k < frames; ++k) poses.push_back(SyntheticPose(k, k / rate_hz, geodesy));
    odometry = Measure(receiver, frames, rate_hz, [&](int k) {
      frame.frame_id = k;
      frame.t_s = poses[static_cast<size_t>(k)].t_s;
      frame.captured = Clock::now();
      publisher.Publish(frame, poses[static_cast<size_t>(k)], nullptr);
    });
    link.Stop();
  }

  Table table;
  table.header = {"path", "frames", "lost", "sent ms (median / p99 / max)", "sent within 1 ms",
                  "received ms (median / p99 / max)", "received within 1 ms", "sent vs baseline",
                  "received vs baseline", "allocations per frame"};
  table.rows.push_back(Row("bare 245-byte sendto (baseline)", baseline, frames, nullptr));
  table.rows.push_back(Row("ODOMETRY: PosePublisher::Publish", odometry, frames, &baseline));
  std::string text = "## MAVLink: pose known -> ODOMETRY received (UDP, 127.0.0.1, " + Fmt("%.0f Hz", rate_hz) + ")\n\n";
  text += table.Markdown();
  text += "\nSent: from the pose being known (the Publish call: NED conversion, covariance, encoding) until\n"
          "sendto returned, the datagram handed to the kernel. Received: until a receiver thread on the same\n"
          "machine has it, so it includes that thread's wake-up. The baseline is the same path with a bare\n"
          "datagram of ODOMETRY's size (245 bytes). Allocations: heap allocations per frame after the first 10.\n";
  Publish(args.Get("out"), "mavlink", text);
  return 0;
}

}  // namespace mavloc::bench
