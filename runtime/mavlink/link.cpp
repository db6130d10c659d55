#include "runtime/mavlink/link.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

#include "common/error.h"
#include "common/rotation.h"

namespace mavloc::mavlink {
namespace {

constexpr double kUnixEpochThresholdUs = 1e15;  // ~31.7 years: larger stamps are UNIX time, not time since boot
constexpr double kClockDriftAllowance = 1e-4;   // 100 ppm: the offset may grow this fast between minima
constexpr double kRebootJumpS = 1.0;
constexpr double kOriginRequestPeriodS = 5.0;
constexpr int kOriginAnnouncements = 10;
constexpr double kActiveAfterPoseS = 2.0;
constexpr double kStampedStreamAliveS = 1.0;  // a frame waits only for a stream of time-stamped samples

double Seconds(SteadyClock::time_point t) {
  return std::chrono::duration<double>(t.time_since_epoch()).count();
}

double WrapPi(double a) {
  while (a > kPi) a -= 2 * kPi;
  while (a <= -kPi) a += 2 * kPi;
  return a;
}

// The samples of a ring around t: the last at or before t and the first
// after it (indices, -1 if none).
template <class Ring> void Bracket(const Ring& ring, double t, int* before, int* after) {
  *before = *after = -1;
  for (int i = 0; i < ring.size(); ++i) {
    if (ring[i].t_s <= t) *before = i;
    else if (*after < 0) *after = i;
  }
}

// Interpolation weight of `after` for t between two samples (0 if only one usable).
template <class S> double Weight(const S& a, const S& b, double t) {
  const double span = b.t_s - a.t_s;
  return span > 0 ? std::clamp((t - a.t_s) / span, 0.0, 1.0) : 0.0;
}

// The index of the nearest sample within max_age of t, or -1.
template <class Ring> int Nearest(const Ring& ring, double t, double max_age) {
  int best = -1;
  double best_d = max_age;
  for (int i = 0; i < ring.size(); ++i) {
    const double d = std::abs(ring[i].t_s - t);
    if (d <= best_d) {
      best = i;
      best_d = d;
    }
  }
  return best;
}

template <class Ring> bool Interpolable(const Ring& ring, int before, int after, double t, double max_age) {
  return before >= 0 && after >= 0 && t - ring[before].t_s <= max_age && ring[after].t_s - t <= max_age;
}

void GpsAt(const SampleRing<GpsSample, MavlinkLink::kGpsRing>& ring, double t, double max_age, AutopilotPriors* out) {
  int before, after;
  Bracket(ring, t, &before, &after);
  if (Interpolable(ring, before, after, t, max_age)) {
    const GpsSample& a = ring[before];
    const GpsSample& b = ring[after];
    const double w = Weight(a, b, t);
    out->lat_deg = a.lat_deg + w * (b.lat_deg - a.lat_deg);
    out->lon_deg = a.lon_deg + w * (b.lon_deg - a.lon_deg);
    if (a.has_alt && b.has_alt) out->alt_m = a.alt_m + w * (b.alt_m - a.alt_m);
    return;
  }
  const int k = Nearest(ring, t, max_age);
  if (k < 0) return;
  out->lat_deg = ring[k].lat_deg;
  out->lon_deg = ring[k].lon_deg;
  if (ring[k].has_alt) out->alt_m = ring[k].alt_m;
}

}  // namespace

const char* ToString(OutputKind kind) {
  switch (kind) {
    case OutputKind::kOdometry: return "odometry";
    case OutputKind::kVision: return "vision";
    case OutputKind::kGps: return "gps";
  }
  return "?";
}

bool ParseOutputKind(const std::string& text, OutputKind* kind) {
  for (OutputKind k : {OutputKind::kOdometry, OutputKind::kVision, OutputKind::kGps})
    if (text == ToString(k)) {
      *kind = k;
      return true;
    }
  return false;
}

std::string LinkOptions::Check() const {
  if (system_id < 0 || system_id > 255) return "mavlink system id must be 1..255 (0: the autopilot's)";
  if (component_id < 1 || component_id > 255) return "mavlink component id must be 1..255";
  if (!(heartbeat_period_s > 0 && heartbeat_period_s <= 10)) return "heartbeat period must be in (0, 10] s";
  if (!(silence_s > 0 && silence_s <= 60)) return "silence timeout must be in (0, 60] s";
  if (!(live_prior_wait_s >= 0 && live_prior_wait_s <= 1)) return "live prior wait must be in [0, 1] s";
  if (!(prior_margin_s >= 0 && prior_margin_s <= 1)) return "prior margin must be in [0, 1] s";
  if (!(replay_prior_wait_s >= 0 && replay_prior_wait_s <= 10)) return "replay prior wait must be in [0, 10] s";
  if (!(gps_max_age_s > 0 && attitude_max_age_s > 0 && distance_max_age_s > 0)) return "sample ages must be > 0";
  if (!(tilt_sigma_deg > 0 && tilt_sigma_deg <= 45)) return "tilt sigma must be in (0, 45] deg";
  if (!(origin_match_m > 0)) return "origin match distance must be > 0";
  return {};
}

MavlinkLink::MavlinkLink(std::unique_ptr<Transport> transport, const LinkOptions& options)
    : transport_(std::move(transport)), options_(options), describe_(transport_->Describe()) {
  const std::string why = options_.Check();
  if (!why.empty()) throw InputError(describe_, why);
  endpoint_.component_id = static_cast<uint8_t>(options_.component_id);
  own_system_id_ = options_.system_id > 0 ? options_.system_id : 1;
}

MavlinkLink::~MavlinkLink() { Stop(); }

void MavlinkLink::Start() {
  if (reader_.joinable()) return;
  stop_ = false;
  started_ = last_rx_ = next_heartbeat_ = next_origin_request_ = SteadyClock::now();
  reader_ = std::thread([this] { ReaderLoop(); });
}

void MavlinkLink::Stop() {
  if (!reader_.joinable()) return;
  stop_ = true;
  new_sample_.notify_all();
  reader_.join();
  std::lock_guard<std::mutex> lock(state_mutex_);
  parser_stats_ = parser_.stats();
}

bool MavlinkLink::Transmit(size_t n) {
  const bool ok = transport_->Send(tx_, n);
  std::lock_guard<std::mutex> lock(state_mutex_);
  ++(ok ? counters_.sent : counters_.send_failures);
  return ok;
}

void MavlinkLink::ReaderLoop() {
  bool error_reported = false;
  while (!stop_) {
    const long n = transport_->Receive(rx_, sizeof rx_, 20);
    const SteadyClock::time_point now = SteadyClock::now();
    if (n > 0) {
      last_rx_ = now;
      ever_received_ = true;
      if (silent_) {
        silent_ = false;
        std::fprintf(stderr, "mavloc-localize: mavlink: %s speaks again\n", describe_.c_str());
      }
      parser_.Feed(rx_, static_cast<size_t>(n), [&](const Packet& p) { Handle(p, now); });
      if (transport_->datagrams()) parser_.EndOfDatagram();
      std::lock_guard<std::mutex> lock(state_mutex_);
      parser_stats_ = parser_.stats();
    } else if (n < 0) {
      if (!error_reported)
        std::fprintf(stderr, "mavloc-localize: mavlink: reading %s failed; retrying\n", describe_.c_str());
      error_reported = true;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    if (!silent_ && MsBetween(last_rx_, now) > 1000.0 * options_.silence_s) {
      silent_ = true;
      std::fprintf(stderr, "mavloc-localize: mavlink: %s %s for %.0f s; going on without the autopilot\n",
                   describe_.c_str(), ever_received_ ? "silent" : "has sent nothing", options_.silence_s);
      new_sample_.notify_all();
    }
    Periodic(now);
  }
}

void MavlinkLink::Periodic(SteadyClock::time_point now) {
  if (now < next_heartbeat_) return;
  next_heartbeat_ += std::chrono::duration_cast<SteadyClock::duration>(
      std::chrono::duration<double>(options_.heartbeat_period_s));
  if (next_heartbeat_ < now) next_heartbeat_ = now;  // after a stall: no burst
  Heartbeat hb;
  hb.type = kMavTypeOnboardController;
  hb.autopilot = kMavAutopilotInvalid;
  const double since_pose_s = Seconds(now) - 1e-9 * static_cast<double>(last_pose_ns_.load());
  hb.system_status = since_pose_s < kActiveAfterPoseS ? kMavStateActive : kMavStateStandby;
  Send(hb);

  std::optional<GeoPoint> announce;
  bool request_origin = false;
  {
    std::lock_guard<std::mutex> lock(state_mutex_);
    if (announced_origin_ && !autopilot_origin_ && announcements_left_ > 0) {
      --announcements_left_;
      announce = announced_origin_;
    }
    request_origin = !autopilot_origin_ && !announced_origin_ && autopilot_system_id_ > 0 &&
                     now >= next_origin_request_;
  }
  if (announce) {
    SetGpsGlobalOrigin m;
    m.target_system = static_cast<uint8_t>(autopilot_system_id_.load());
    m.latitude = static_cast<int32_t>(std::lround(announce->lat_deg * 1e7));
    m.longitude = static_cast<int32_t>(std::lround(announce->lon_deg * 1e7));
    m.altitude = static_cast<int32_t>(std::lround(announce->alt_m * 1e3));
    Send(m);
  }
  if (request_origin) {
    next_origin_request_ = now + std::chrono::seconds(static_cast<int>(kOriginRequestPeriodS));
    CommandLong c;
    c.target_system = static_cast<uint8_t>(autopilot_system_id_.load());
    c.target_component = static_cast<uint8_t>(autopilot_component_id_.load());
    c.command = kMavCmdRequestMessage;
    c.param1 = static_cast<float>(GpsGlobalOrigin::kId);
    Send(c);
  }
}

void MavlinkLink::StampClock(double autopilot_s, SteadyClock::time_point now) {
  const double local_s = Seconds(now);
  if (clock_known_ && autopilot_s < latest_autopilot_s_ - kRebootJumpS) {
    // The autopilot rebooted: its old samples are on another clock.
    gps_.Clear();
    fused_gps_.Clear();
    yaw_.Clear();
    range_.Clear();
    clock_known_ = false;
    latest_autopilot_s_ = -1e300;
    ++counters_.reboots;
  }
  const double offset = local_s - autopilot_s;
  if (!clock_known_) {
    clock_offset_s_ = offset;
  } else {
    const double allowed = clock_offset_s_ + kClockDriftAllowance * std::max(0.0, local_s - clock_offset_at_s_);
    clock_offset_s_ = std::min(offset, allowed);
  }
  clock_offset_at_s_ = local_s;
  clock_known_ = true;
  latest_autopilot_s_ = std::max(latest_autopilot_s_, autopilot_s);
}

void MavlinkLink::Handle(const Packet& p, SteadyClock::time_point now) {
  if (p.Is<Heartbeat>()) {
    const Heartbeat hb = p.As<Heartbeat>();
    {
      std::lock_guard<std::mutex> lock(state_mutex_);
      ++counters_.heartbeats_in;
    }
    if (hb.autopilot != kMavAutopilotInvalid && hb.type != kMavTypeGcs && autopilot_system_id_ == 0) {
      autopilot_system_id_ = p.system_id;
      autopilot_component_id_ = p.component_id;
      if (options_.system_id == 0) own_system_id_ = p.system_id;
    }
    return;
  }
  // Only the autopilot's own samples (once known) are priors.
  if (autopilot_system_id_ != 0 && p.system_id != autopilot_system_id_) return;
  std::unique_lock<std::mutex> lock(state_mutex_);
  if (p.Is<GpsRawInt>()) {
    const GpsRawInt g = p.As<GpsRawInt>();
    ++counters_.gps_in;
    if (g.fix_type < kGpsFixType2d) return;
    double t_s;
    if (static_cast<double>(g.time_usec) < kUnixEpochThresholdUs) {
      t_s = 1e-6 * static_cast<double>(g.time_usec);
      StampClock(t_s, now);
    } else if (clock_known_) {
      t_s = Seconds(now) - clock_offset_s_;
    } else {
      return;  // a UNIX-stamped fix before any boot-stamped message: no clock to key it by
    }
    gps_.Push({t_s, 1e-7 * g.lat, 1e-7 * g.lon, 1e-3 * g.alt, g.fix_type >= kGpsFixType3d});
    raw_gps_seen_ = true;
  } else if (p.Is<GlobalPositionInt>()) {
    const GlobalPositionInt g = p.As<GlobalPositionInt>();
    ++counters_.global_position_in;
    const double t_s = 1e-3 * g.time_boot_ms;
    StampClock(t_s, now);
    if (g.lat != 0 || g.lon != 0) fused_gps_.Push({t_s, 1e-7 * g.lat, 1e-7 * g.lon, 1e-3 * g.alt, true});
  } else if (p.Is<Attitude>()) {
    const Attitude a = p.As<Attitude>();
    ++counters_.attitude_in;
    const double t_s = 1e-3 * a.time_boot_ms;
    StampClock(t_s, now);
    if (std::isfinite(a.yaw)) yaw_.Push({t_s, static_cast<double>(a.yaw)});
  } else if (p.Is<DistanceSensor>()) {
    const DistanceSensor d = p.As<DistanceSensor>();
    ++counters_.distance_in;
    const double t_s = 1e-3 * d.time_boot_ms;
    StampClock(t_s, now);
    const bool in_range = d.current_distance >= d.min_distance && d.current_distance <= d.max_distance;
    if (d.orientation == kMavSensorRotationPitch270 && in_range) range_.Push({t_s, 1e-2 * d.current_distance});
  } else if (p.Is<GpsGlobalOrigin>()) {
    const GpsGlobalOrigin o = p.As<GpsGlobalOrigin>();
    ++counters_.origin_in;
    autopilot_origin_ = GeoPoint{1e-7 * o.latitude, 1e-7 * o.longitude, 1e-3 * o.altitude};
  } else {
    return;
  }
  lock.unlock();
  new_sample_.notify_all();
}

AutopilotPriors MavlinkLink::PriorsAt(double t_s, double wait_s) {
  std::unique_lock<std::mutex> lock(state_mutex_);
  const SteadyClock::time_point now = SteadyClock::now();
  // Wait while time-stamped samples come in, or while the first of them may
  // still come (a link just started: its autopilot answers the first HEARTBEAT).
  const bool stream_alive = clock_known_ && Seconds(now) - clock_offset_at_s_ < kStampedStreamAliveS;
  const bool first_stamp_due = !clock_known_ && MsBetween(started_, now) < 1000.0 * options_.silence_s;
  if (stream_alive || first_stamp_due) {
    const SteadyClock::time_point until =
        now + std::chrono::duration_cast<SteadyClock::duration>(std::chrono::duration<double>(wait_s));
    new_sample_.wait_until(lock, until, [&] {
      return latest_autopilot_s_ >= t_s + options_.prior_margin_s || silent_ || stop_;
    });
  }
  AutopilotPriors out;
  // GPS: the raw receiver's; the EKF's only without a receiver on the link.
  // In GPS_INPUT mode the autopilot's GPS is mavloc's own output.
  if (options_.output != OutputKind::kGps)
    GpsAt(raw_gps_seen_ ? gps_ : fused_gps_, t_s, options_.gps_max_age_s, &out);
  int before, after;
  Bracket(yaw_, t_s, &before, &after);
  if (Interpolable(yaw_, before, after, t_s, options_.attitude_max_age_s)) {
    const YawSample& a = yaw_[before];
    const YawSample& b = yaw_[after];
    out.true_yaw_rad = WrapPi(a.yaw_rad + Weight(a, b, t_s) * WrapPi(b.yaw_rad - a.yaw_rad));
  } else if (const int k = Nearest(yaw_, t_s, options_.attitude_max_age_s); k >= 0) {
    out.true_yaw_rad = yaw_[k].yaw_rad;
  }
  if (const int k = Nearest(range_, t_s, options_.distance_max_age_s); k >= 0) out.agl_m = range_[k].distance_m;
  return out;
}

std::optional<double> MavlinkLink::AutopilotTimeOf(SteadyClock::time_point local) const {
  std::lock_guard<std::mutex> lock(state_mutex_);
  if (!clock_known_) return std::nullopt;
  return Seconds(local) - clock_offset_s_;
}

std::optional<GeoPoint> MavlinkLink::autopilot_origin() const {
  std::lock_guard<std::mutex> lock(state_mutex_);
  return autopilot_origin_;
}

void MavlinkLink::AnnounceOrigin(const GeoPoint& origin) {
  {
    std::lock_guard<std::mutex> lock(state_mutex_);
    announced_origin_ = origin;
    announcements_left_ = kOriginAnnouncements;
  }
  SetGpsGlobalOrigin m;
  m.target_system = static_cast<uint8_t>(autopilot_system_id_.load());
  m.latitude = static_cast<int32_t>(std::lround(origin.lat_deg * 1e7));
  m.longitude = static_cast<int32_t>(std::lround(origin.lon_deg * 1e7));
  m.altitude = static_cast<int32_t>(std::lround(origin.alt_m * 1e3));
  Send(m);
}

void MavlinkLink::NotePose() {
  last_pose_ns_ = static_cast<long long>(1e9 * Seconds(SteadyClock::now()));
}

LinkCounters MavlinkLink::counters() const {
  std::lock_guard<std::mutex> lock(state_mutex_);
  return counters_;
}

ParserStats MavlinkLink::parser_stats() const {
  std::lock_guard<std::mutex> lock(state_mutex_);
  return parser_stats_;
}

std::string MavlinkLink::Summary() const {
  const LinkCounters c = counters();
  const ParserStats s = parser_stats();
  char line[512];
  std::snprintf(line, sizeof line,
                "%s: sent %lld (%lld refused); received %lld packets (heartbeat %lld, gps %lld, global position "
                "%lld, attitude %lld, distance %lld, origin %lld), skipped %lld garbage bytes, %lld bad crc, %lld "
                "unknown, %lld truncated; autopilot system %d",
                describe_.c_str(), c.sent, c.send_failures, s.packets, c.heartbeats_in, c.gps_in,
                c.global_position_in, c.attitude_in, c.distance_in, c.origin_in, s.garbage_bytes, s.bad_crc,
                s.unknown_message + s.bad_flags, s.truncated, autopilot_system_id_.load());
  return line;
}

}  // namespace mavloc::mavlink
