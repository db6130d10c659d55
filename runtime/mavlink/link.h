// The MAVLink link to the autopilot: one transport, a reader thread that
// parses what the autopilot sends (its HEARTBEAT, GPS, attitude, rangefinder,
// EKF origin) into fixed time-stamped rings and sends mavloc's HEARTBEAT at
// 1 Hz, and a Send() for the poses that any thread may call.
//
// Time: the autopilot stamps its messages with its time since boot; the
// link keys every sample by that clock (seconds) and tracks the offset to
// the local steady clock from the arrival times (the smallest arrival minus
// stamp seen, allowed to drift 100 ppm), so a frame's local capture time
// can be asked for in the autopilot's clock. GPS_RAW_INT stamped in UNIX
// time (ArduPilot) is keyed by its arrival through that offset. A stamp
// jumping back by more than a second is a reboot: the rings start over.
//
// Silence: nothing received for silence_s is reported once on stderr (and
// its end once); nobody waits for a silent link and the run goes on.
//
// Allocation: rings and buffers are members sized at construction; the
// reader thread and Send() allocate nothing.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "runtime/budget.h"
#include "runtime/mavlink/frame.h"
#include "runtime/mavlink/messages.h"
#include "runtime/mavlink/transport.h"

namespace mavloc::mavlink {

// What mavloc sends for a pose (--mavlink-out).
enum class OutputKind { kOdometry, kVision, kGps };
const char* ToString(OutputKind kind);
// "odometry", "vision", "gps"; false for anything else.
bool ParseOutputKind(const std::string& text, OutputKind* kind);

struct LinkOptions {
  OutputKind output = OutputKind::kOdometry;
  int system_id = 0;                 // 1..255; 0: the autopilot's once its HEARTBEAT is seen, before that 1
  int component_id = kMavCompIdVio;  // 1..255
  double heartbeat_period_s = 1.0;   // (0, 10]
  double silence_s = 3.0;            // nothing received this long: reported once; (0, 60]
  double live_prior_wait_s = 0;      // a live frame waits at most this for the autopilot's samples of its time (0: takes those at hand)
  double replay_prior_wait_s = 2.0;  // a recorded frame (replayed against the autopilot's clock) waits at most this
  double prior_margin_s = 0.05;      // ... until the autopilot's clock is this far past the frame's time: every stream of 20 Hz or more has its samples around it
  double gps_max_age_s = 1.0;        // a GPS sample farther from the frame's time is not its prior
  double attitude_max_age_s = 0.5;
  double distance_max_age_s = 0.5;
  double tilt_sigma_deg = 1.0;       // roll/pitch 1-sigma sent when the tracker has none (poses.csv has no tilt covariance); (0, 45]
  double origin_match_m = 0.5;       // an EKF origin this close to the one mavloc announced is that one
  std::string Check() const;         // empty if valid, else the reason
};

// A WGS84 point (the EKF origin).
struct GeoPoint {
  double lat_deg = 0, lon_deg = 0, alt_m = 0;  // alt above mean sea level
};

// The autopilot's priors for one instant (empty: none fresh enough).
struct AutopilotPriors {
  std::optional<double> lat_deg, lon_deg, alt_m;
  std::optional<double> true_yaw_rad;  // ATTITUDE yaw: clockwise from true north
  std::optional<double> agl_m;         // downward DISTANCE_SENSOR
};

// A fixed-capacity ring of time-stamped samples, oldest first.
template <class T, int N> class SampleRing {
 public:
  void Push(const T& v) {
    items_[(head_ + size_) % N] = v;
    if (size_ < N) ++size_;
    else head_ = (head_ + 1) % N;
  }
  void Clear() { head_ = size_ = 0; }
  int size() const { return size_; }
  const T& operator[](int i) const { return items_[(head_ + i) % N]; }  // 0 = oldest

 private:
  T items_[N];
  int head_ = 0, size_ = 0;
};

struct GpsSample {
  double t_s = 0, lat_deg = 0, lon_deg = 0, alt_m = 0;
  bool has_alt = false;
};
struct YawSample {
  double t_s = 0, yaw_rad = 0;
};
struct RangeSample {
  double t_s = 0, distance_m = 0;
};

struct LinkCounters {
  long long sent = 0, send_failures = 0;
  long long heartbeats_in = 0, gps_in = 0, global_position_in = 0, attitude_in = 0, distance_in = 0, origin_in = 0;
  long long reboots = 0;
};

class MavlinkLink {
 public:
  static constexpr int kGpsRing = 64;        // 12 s at 5 Hz
  static constexpr int kAttitudeRing = 256;  // 5 s at 50 Hz
  static constexpr int kRangeRing = 128;

  // Throws InputError(reason) if the options are invalid.
  MavlinkLink(std::unique_ptr<Transport> transport, const LinkOptions& options);
  ~MavlinkLink();
  MavlinkLink(const MavlinkLink&) = delete;
  MavlinkLink& operator=(const MavlinkLink&) = delete;

  // Starts the reader thread (first HEARTBEAT at once); Stop() ends it.
  void Start();
  void Stop();

  // Encodes and sends one message from mavloc's system/component. Any
  // thread; false if the transport refused it.
  template <class M> bool Send(const M& message) {
    std::lock_guard<std::mutex> lock(send_mutex_);
    endpoint_.system_id = static_cast<uint8_t>(own_system_id_.load());
    const size_t n = Encode(message, &endpoint_, tx_);
    return Transmit(n);
  }

  // The autopilot's priors at t_s of its clock. Waits up to wait_s for its
  // clock to pass t_s + prior_margin_s (not at all on a silent link, nor when no
  // time-stamped message came in the last second, except in the first
  // silence_s after Start: the first ones may be on their way), then interpolates GPS
  // and yaw between the samples around t_s and takes the nearest range.
  AutopilotPriors PriorsAt(double t_s, double wait_s);
  // A local steady time in the autopilot's clock; nullopt before the first
  // time-stamped message.
  std::optional<double> AutopilotTimeOf(SteadyClock::time_point local) const;

  // The EKF origin the autopilot reported (GPS_GLOBAL_ORIGIN), if any.
  std::optional<GeoPoint> autopilot_origin() const;
  // Announces mavloc's origin with SET_GPS_GLOBAL_ORIGIN now and again with
  // each HEARTBEAT until the autopilot reports an origin.
  void AnnounceOrigin(const GeoPoint& origin);
  // A pose was sent: the HEARTBEAT says MAV_STATE_ACTIVE for 2 s.
  void NotePose();

  int autopilot_system_id() const { return autopilot_system_id_.load(); }  // 0: none seen
  bool silent() const { return silent_.load(); }
  const LinkOptions& options() const { return options_; }
  const std::string& describe() const { return describe_; }
  // Counters and parser statistics so far (after Stop(): final).
  LinkCounters counters() const;
  ParserStats parser_stats() const;
  // One line for the end of a run.
  std::string Summary() const;

 private:
  void ReaderLoop();
  void Handle(const Packet& packet, SteadyClock::time_point now);
  void StampClock(double autopilot_s, SteadyClock::time_point now);  // state_mutex_ held
  void Periodic(SteadyClock::time_point now);
  bool Transmit(size_t n);  // send_mutex_ held

  std::unique_ptr<Transport> transport_;
  LinkOptions options_;
  std::string describe_;

  // Sending.
  std::mutex send_mutex_;
  Endpoint endpoint_;
  uint8_t tx_[kMaxPacket];
  std::atomic<int> own_system_id_{1};
  std::atomic<int> autopilot_system_id_{0};
  std::atomic<int> autopilot_component_id_{0};

  // Reader thread.
  std::thread reader_;
  std::atomic<bool> stop_{false};
  Parser parser_;
  uint8_t rx_[2048];
  SteadyClock::time_point started_{}, last_rx_{}, next_heartbeat_{}, next_origin_request_{};
  std::atomic<bool> silent_{false};
  bool ever_received_ = false;
  std::atomic<long long> last_pose_ns_{0};

  // Shared state, under state_mutex_.
  mutable std::mutex state_mutex_;
  std::condition_variable new_sample_;
  SampleRing<GpsSample, kGpsRing> gps_, fused_gps_;
  SampleRing<YawSample, kAttitudeRing> yaw_;
  SampleRing<RangeSample, kRangeRing> range_;
  bool clock_known_ = false;
  double clock_offset_s_ = 0;  // local steady seconds minus autopilot seconds
  double clock_offset_at_s_ = 0;  // local steady seconds of the last time-stamped sample
  double latest_autopilot_s_ = -1e300;
  bool raw_gps_seen_ = false;
  std::optional<GeoPoint> autopilot_origin_;
  std::optional<GeoPoint> announced_origin_;
  int announcements_left_ = 0;
  LinkCounters counters_;
  ParserStats parser_stats_;
};

}  // namespace mavloc::mavlink
