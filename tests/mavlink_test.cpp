// Tests of the MAVLink framing (runtime/mavlink/): the CRC, CRC_EXTRA and
// wire order against the message definitions transcribed here from
// minimal.xml / standard.xml / common.xml, randomized encode -> parse ->
// decode round trips in random pieces, trailing-zero truncation, a parser
// fed garbage, bit flips, truncated, unknown and signed packets; the world
// to NED / FRD conversions of poses and covariances (hand-checked cases and
// random angles) and the quality and GPS time fields.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <thread>
#include <string>
#include <vector>

#include "common/error.h"
#include "common/geodesy.h"
#include "common/random.h"
#include "runtime/localizer.h"
#include "runtime/mavlink/frame.h"
#include "runtime/mavlink/link.h"
#include "runtime/mavlink/local_ned.h"
#include "runtime/mavlink/messages.h"
#include "runtime/mavlink/prior_source.h"
#include "runtime/mavlink/publisher.h"
#include "runtime/mavlink/world_conversion.h"
#include "tools/geodesy_world_conversion.h"
#include "tests/test_util.h"

// The heap allocation counter (every C allocation function of the process).
#include "tests/support/alloc_counter.h"

namespace mavloc::mavlink {
namespace {

using testing::TestSeed;

// ---- the definitions, as the XML files write them -----------------------------

struct DefField {
  std::string type;  // as in the XML ("uint8_t_mavlink_version" included)
  std::string name;
  int array_length = 0;
  bool extension = false;
};
struct Definition {
  std::string name;
  std::vector<DefField> fields;  // definition order
};

int TypeSize(const std::string& type) {
  if (type == "uint64_t" || type == "int64_t" || type == "double") return 8;
  if (type == "uint32_t" || type == "int32_t" || type == "float") return 4;
  if (type == "uint16_t" || type == "int16_t") return 2;
  return 1;
}

// The base fields by type size (stable), then the extensions.
std::vector<DefField> WireOrder(const Definition& d) {
  std::vector<DefField> base, ext;
  for (const DefField& f : d.fields) (f.extension ? ext : base).push_back(f);
  std::stable_sort(base.begin(), base.end(),
                   [](const DefField& a, const DefField& b) { return TypeSize(a.type) > TypeSize(b.type); });
  base.insert(base.end(), ext.begin(), ext.end());
  return base;
}

uint8_t CrcExtraFromDefinition(const Definition& d) {
  std::string text = d.name + " ";
  std::vector<uint8_t> bytes(text.begin(), text.end());
  for (const DefField& f : WireOrder(d)) {
    if (f.extension) continue;
    const std::string type = f.type == "uint8_t_mavlink_version" ? "uint8_t" : f.type;
    for (char c : type + " " + f.name + " ") bytes.push_back(static_cast<uint8_t>(c));
    if (f.array_length > 0) bytes.push_back(static_cast<uint8_t>(f.array_length));
  }
  const uint16_t crc = CrcAccumulate(bytes.data(), bytes.size(), kCrcInit);
  return static_cast<uint8_t>((crc & 0xFF) ^ (crc >> 8));
}

DefField F(const char* type, const char* name, int array_length = 0) { return {type, name, array_length, false}; }
DefField X(const char* type, const char* name, int array_length = 0) { return {type, name, array_length, true}; }

Definition HeartbeatDef() {
  return {"HEARTBEAT",
          {F("uint8_t", "type"), F("uint8_t", "autopilot"), F("uint8_t", "base_mode"), F("uint32_t", "custom_mode"),
           F("uint8_t", "system_status"), F("uint8_t_mavlink_version", "mavlink_version")}};
}
Definition GpsRawIntDef() {
  return {"GPS_RAW_INT",
          {F("uint64_t", "time_usec"), F("uint8_t", "fix_type"), F("int32_t", "lat"), F("int32_t", "lon"),
           F("int32_t", "alt"), F("uint16_t", "eph"), F("uint16_t", "epv"), F("uint16_t", "vel"), F("uint16_t", "cog"),
           F("uint8_t", "satellites_visible"), X("int32_t", "alt_ellipsoid"), X("uint32_t", "h_acc"),
           X("uint32_t", "v_acc"), X("uint32_t", "vel_acc"), X("uint32_t", "hdg_acc"), X("uint16_t", "yaw")}};
}
Definition AttitudeDef() {
  return {"ATTITUDE",
          {F("uint32_t", "time_boot_ms"), F("float", "roll"), F("float", "pitch"), F("float", "yaw"),
           F("float", "rollspeed"), F("float", "pitchspeed"), F("float", "yawspeed")}};
}
Definition GlobalPositionIntDef() {
  return {"GLOBAL_POSITION_INT",
          {F("uint32_t", "time_boot_ms"), F("int32_t", "lat"), F("int32_t", "lon"), F("int32_t", "alt"),
           F("int32_t", "relative_alt"), F("int16_t", "vx"), F("int16_t", "vy"), F("int16_t", "vz"),
           F("uint16_t", "hdg")}};
}
Definition SetGpsGlobalOriginDef() {
  return {"SET_GPS_GLOBAL_ORIGIN",
          {F("uint8_t", "target_system"), F("int32_t", "latitude"), F("int32_t", "longitude"),
           F("int32_t", "altitude"), X("uint64_t", "time_usec")}};
}
Definition GpsGlobalOriginDef() {
  return {"GPS_GLOBAL_ORIGIN",
          {F("int32_t", "latitude"), F("int32_t", "longitude"), F("int32_t", "altitude"), X("uint64_t", "time_usec")}};
}
Definition CommandLongDef() {
  return {"COMMAND_LONG",
          {F("uint8_t", "target_system"), F("uint8_t", "target_component"), F("uint16_t", "command"),
           F("uint8_t", "confirmation"), F("float", "param1"), F("float", "param2"), F("float", "param3"),
           F("float", "param4"), F("float", "param5"), F("float", "param6"), F("float", "param7")}};
}
Definition VisionPositionEstimateDef() {
  return {"VISION_POSITION_ESTIMATE",
          {F("uint64_t", "usec"), F("float", "x"), F("float", "y"), F("float", "z"), F("float", "roll"),
           F("float", "pitch"), F("float", "yaw"), X("float", "covariance", 21), X("uint8_t", "reset_counter")}};
}
Definition DistanceSensorDef() {
  return {"DISTANCE_SENSOR",
          {F("uint32_t", "time_boot_ms"), F("uint16_t", "min_distance"), F("uint16_t", "max_distance"),
           F("uint16_t", "current_distance"), F("uint8_t", "type"), F("uint8_t", "id"), F("uint8_t", "orientation"),
           F("uint8_t", "covariance"), X("float", "horizontal_fov"), X("float", "vertical_fov"),
           X("float", "quaternion", 4), X("uint8_t", "signal_quality")}};
}
Definition GpsInputDef() {
  return {"GPS_INPUT",
          {F("uint64_t", "time_usec"), F("uint8_t", "gps_id"), F("uint16_t", "ignore_flags"),
           F("uint32_t", "time_week_ms"), F("uint16_t", "time_week"), F("uint8_t", "fix_type"), F("int32_t", "lat"),
           F("int32_t", "lon"), F("float", "alt"), F("float", "hdop"), F("float", "vdop"), F("float", "vn"),
           F("float", "ve"), F("float", "vd"), F("float", "speed_accuracy"), F("float", "horiz_accuracy"),
           F("float", "vert_accuracy"), F("uint8_t", "satellites_visible"), X("uint16_t", "yaw")}};
}
Definition OdometryDef() {
  return {"ODOMETRY",
          {F("uint64_t", "time_usec"), F("uint8_t", "frame_id"), F("uint8_t", "child_frame_id"), F("float", "x"),
           F("float", "y"), F("float", "z"), F("float", "q", 4), F("float", "vx"), F("float", "vy"), F("float", "vz"),
           F("float", "rollspeed"), F("float", "pitchspeed"), F("float", "yawspeed"),
           F("float", "pose_covariance", 21), F("float", "velocity_covariance", 21), X("uint8_t", "reset_counter"),
           X("uint8_t", "estimator_type"), X("int8_t", "quality")}};
}

// The library's layout of M agrees with the definition: same fields in the
// same order, CRC_EXTRA computed = stated = from the definition, offsets
// in the definition's wire order.
template <class M> void ExpectMatchesDefinition(const Definition& def) {
  SCOPED_TRACE(def.name);
  const Layout& layout = LayoutOf<M>();
  ASSERT_EQ(layout.num_fields, static_cast<int>(def.fields.size()));
  for (int i = 0; i < layout.num_fields; ++i) {
    const FieldSlot& s = layout.fields[i];
    const DefField& d = def.fields[static_cast<size_t>(i)];
    EXPECT_EQ(s.name, d.name);
    EXPECT_EQ(s.type, d.type == "uint8_t_mavlink_version" ? std::string("uint8_t") : d.type);
    EXPECT_EQ(s.array ? s.count : 0, d.array_length);
    EXPECT_EQ(s.extension, d.extension);
  }
  EXPECT_EQ(CrcExtraFromDefinition(def), M::kCrcExtra);
  EXPECT_EQ(layout.crc_extra, M::kCrcExtra);
  EXPECT_EQ(CrcExtraOf(M::kId), M::kCrcExtra);
  int offset = 0;
  for (const DefField& f : WireOrder(def)) {
    bool found = false;
    for (int i = 0; i < layout.num_fields; ++i)
      if (layout.fields[i].name == f.name) {
        EXPECT_EQ(layout.fields[i].offset, offset) << f.name;
        found = true;
      }
    EXPECT_TRUE(found) << f.name;
    offset += TypeSize(f.type) * std::max(1, f.array_length);
  }
  EXPECT_EQ(layout.payload_length, offset);
}

TEST(MavlinkCrc, CheckValueOfCrc16Mcrf4xx) {
  const char* text = "123456789";
  EXPECT_EQ(CrcAccumulate(reinterpret_cast<const uint8_t*>(text), 9, kCrcInit), 0x6F91);
}

TEST(MavlinkDefinitions, LayoutAndCrcExtraMatchTheXml) {
  ExpectMatchesDefinition<Heartbeat>(HeartbeatDef());
  ExpectMatchesDefinition<GpsRawInt>(GpsRawIntDef());
  ExpectMatchesDefinition<Attitude>(AttitudeDef());
  ExpectMatchesDefinition<GlobalPositionInt>(GlobalPositionIntDef());
  ExpectMatchesDefinition<SetGpsGlobalOrigin>(SetGpsGlobalOriginDef());
  ExpectMatchesDefinition<GpsGlobalOrigin>(GpsGlobalOriginDef());
  ExpectMatchesDefinition<CommandLong>(CommandLongDef());
  ExpectMatchesDefinition<VisionPositionEstimate>(VisionPositionEstimateDef());
  ExpectMatchesDefinition<DistanceSensor>(DistanceSensorDef());
  ExpectMatchesDefinition<GpsInput>(GpsInputDef());
  ExpectMatchesDefinition<Odometry>(OdometryDef());
  EXPECT_EQ(CrcExtraOf(12345), -1);
}

TEST(MavlinkDefinitions, BaseLengthsAreTheMavlink1Lengths) {
  // The payload lengths without extensions, as the definitions' tables state them.
  EXPECT_EQ(LayoutOf<Heartbeat>().base_length, 9);
  EXPECT_EQ(LayoutOf<GpsRawInt>().base_length, 30);
  EXPECT_EQ(LayoutOf<Attitude>().base_length, 28);
  EXPECT_EQ(LayoutOf<GlobalPositionInt>().base_length, 28);
  EXPECT_EQ(LayoutOf<VisionPositionEstimate>().base_length, 32);
  EXPECT_EQ(LayoutOf<DistanceSensor>().base_length, 14);
  EXPECT_EQ(LayoutOf<GpsInput>().base_length, 63);
  EXPECT_EQ(LayoutOf<Odometry>().base_length, 230);
  EXPECT_EQ(LayoutOf<Odometry>().payload_length, 233);
}

// ---- randomized round trips ------------------------------------------------------

// Fills every field with random bits (floats: random finite values; some
// fields zero so that truncation has something to trim).
class RandomFiller {
 public:
  explicit RandomFiller(uint64_t& rng) : rng_(rng) {}
  void Extensions() {}
  template <class T> void operator()(const char*, T& value) {
    if constexpr (std::is_array_v<T>) {
      for (auto& v : value) Fill(v);
    } else {
      Fill(value);
    }
  }

 private:
  template <class E> void Fill(E& v) {
    if (RandomUniform01(rng_) < 0.2) {
      v = 0;
    } else if constexpr (std::is_floating_point_v<E>) {
      v = static_cast<E>(RandomUniform(rng_, -1e6, 1e6));
    } else {
      v = static_cast<E>(RandomU64(rng_));
    }
  }
  uint64_t& rng_;
};

// Payload bytes of a message (full length), to compare two messages field by field.
template <class M> std::vector<uint8_t> FullPayload(const M& m) {
  std::vector<uint8_t> bytes(kMaxPayload);
  EncodePayload(m, bytes.data());
  bytes.resize(static_cast<size_t>(LayoutOf<M>().payload_length));
  return bytes;
}

template <class M> M RandomMessage(uint64_t& rng) {
  M m;
  RandomFiller fill(rng);
  M::Fields(m, fill);
  return m;
}

struct Sent {
  uint32_t id;
  std::vector<uint8_t> payload;  // full length
  uint8_t sequence;
};

template <class M> void AppendRandom(uint64_t& rng, Endpoint* from, std::vector<uint8_t>* stream,
                                     std::vector<Sent>* sent) {
  const M m = RandomMessage<M>(rng);
  uint8_t frame[kMaxPacket];
  const uint8_t sequence = from->sequence;
  const size_t n = Encode(m, from, frame);
  EXPECT_LE(n, kHeaderV2 + static_cast<size_t>(LayoutOf<M>().payload_length) + 2);
  stream->insert(stream->end(), frame, frame + n);
  sent->push_back({M::kId, FullPayload(m), sequence});
}

void AppendRandomMessage(uint64_t& rng, Endpoint* from, std::vector<uint8_t>* stream, std::vector<Sent>* sent) {
  switch (RandomIndex(rng, 11)) {
    case 0: AppendRandom<Heartbeat>(rng, from, stream, sent); break;
    case 1: AppendRandom<GpsRawInt>(rng, from, stream, sent); break;
    case 2: AppendRandom<Attitude>(rng, from, stream, sent); break;
    case 3: AppendRandom<GlobalPositionInt>(rng, from, stream, sent); break;
    case 4: AppendRandom<SetGpsGlobalOrigin>(rng, from, stream, sent); break;
    case 5: AppendRandom<GpsGlobalOrigin>(rng, from, stream, sent); break;
    case 6: AppendRandom<CommandLong>(rng, from, stream, sent); break;
    case 7: AppendRandom<VisionPositionEstimate>(rng, from, stream, sent); break;
    case 8: AppendRandom<DistanceSensor>(rng, from, stream, sent); break;
    case 9: AppendRandom<GpsInput>(rng, from, stream, sent); break;
    default: AppendRandom<Odometry>(rng, from, stream, sent); break;
  }
}

std::vector<uint8_t> DecodedFullPayload(const Packet& p) {
  switch (p.message_id) {
    case Heartbeat::kId: return FullPayload(p.As<Heartbeat>());
    case GpsRawInt::kId: return FullPayload(p.As<GpsRawInt>());
    case Attitude::kId: return FullPayload(p.As<Attitude>());
    case GlobalPositionInt::kId: return FullPayload(p.As<GlobalPositionInt>());
    case SetGpsGlobalOrigin::kId: return FullPayload(p.As<SetGpsGlobalOrigin>());
    case GpsGlobalOrigin::kId: return FullPayload(p.As<GpsGlobalOrigin>());
    case CommandLong::kId: return FullPayload(p.As<CommandLong>());
    case VisionPositionEstimate::kId: return FullPayload(p.As<VisionPositionEstimate>());
    case DistanceSensor::kId: return FullPayload(p.As<DistanceSensor>());
    case GpsInput::kId: return FullPayload(p.As<GpsInput>());
    case Odometry::kId: return FullPayload(p.As<Odometry>());
  }
  return {};
}

// Feeds the stream in random pieces; returns what the parser handed out.
std::vector<Sent> ParseInPieces(const std::vector<uint8_t>& stream, uint64_t& rng, Parser* parser) {
  std::vector<Sent> got;
  size_t i = 0;
  while (i < stream.size()) {
    const size_t n = std::min(stream.size() - i, static_cast<size_t>(1 + RandomIndex(rng, 300)));
    parser->Feed(stream.data() + i, n,
                 [&](const Packet& p) { got.push_back({p.message_id, DecodedFullPayload(p), p.sequence}); });
    i += n;
  }
  return got;
}

TEST(MavlinkFraming, RandomRoundTripsInRandomPieces) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  Endpoint from{42, 197, 250};  // the sequence wraps at 255
  std::vector<uint8_t> stream;
  std::vector<Sent> sent;
  for (int i = 0; i < 2000; ++i) AppendRandomMessage(rng, &from, &stream, &sent);
  Parser parser;
  const std::vector<Sent> got = ParseInPieces(stream, rng, &parser);
  ASSERT_EQ(got.size(), sent.size());
  for (size_t i = 0; i < sent.size(); ++i) {
    EXPECT_EQ(got[i].id, sent[i].id) << i;
    EXPECT_EQ(got[i].payload, sent[i].payload) << i;
    EXPECT_EQ(got[i].sequence, sent[i].sequence) << i;
  }
  EXPECT_EQ(parser.stats().packets, 2000);
  EXPECT_EQ(parser.stats().bad(), 0);
  EXPECT_EQ(parser.stats().garbage_bytes, 0);
}

TEST(MavlinkFraming, FrameBytesOfAHeartbeat) {
  Heartbeat hb;
  hb.type = kMavTypeOnboardController;
  hb.autopilot = kMavAutopilotInvalid;
  hb.system_status = kMavStateActive;
  Endpoint from{1, 197, 7};
  uint8_t frame[kMaxPacket];
  const size_t n = Encode(hb, &from, frame);
  // Wire order: custom_mode (4 bytes, zero), type, autopilot, base_mode,
  // system_status, mavlink_version; nothing to trim (the version is last).
  const uint8_t expected_head[] = {0xFD, 9, 0, 0, 7, 1, 197, 0, 0, 0, 0, 0, 0, 0, 18, 8, 0, 4, 3};
  ASSERT_EQ(n, sizeof(expected_head) + 2);
  EXPECT_EQ(0, std::memcmp(frame, expected_head, sizeof(expected_head)));
  uint16_t crc = CrcAccumulate(frame + 1, sizeof(expected_head) - 1, kCrcInit);
  crc = CrcAccumulate(static_cast<uint8_t>(50), crc);
  EXPECT_EQ(frame[n - 2], crc & 0xFF);
  EXPECT_EQ(frame[n - 1], crc >> 8);
  EXPECT_EQ(from.sequence, 8);
}

TEST(MavlinkFraming, TrailingZerosAreTrimmedAndReadBackAsZero) {
  Odometry odo;  // extensions zero, the velocity covariance zero
  odo.x = 1.5f;
  Endpoint from;
  uint8_t frame[kMaxPacket];
  const size_t n = Encode(odo, &from, frame);
  // q[0] = 1 is the last non-zero byte: time_usec 8, x y z 12, q[0] 4.
  EXPECT_EQ(frame[1], 8 + 12 + 4);
  EXPECT_EQ(n, kHeaderV2 + 24 + 2);
  Parser parser;
  int packets = 0;
  parser.Feed(frame, n, [&](const Packet& p) {
    ++packets;
    const Odometry back = p.As<Odometry>();
    EXPECT_EQ(back.x, 1.5f);
    EXPECT_EQ(back.q[0], 1.0f);
    EXPECT_EQ(back.quality, 0);
    EXPECT_EQ(back.pose_covariance[20], 0.0f);
  });
  EXPECT_EQ(packets, 1);
  // An all-zero payload keeps one byte.
  GpsGlobalOrigin zero;
  EXPECT_EQ(Encode(zero, &from, frame), kHeaderV2 + 1 + 2);
}

TEST(MavlinkFraming, Mavlink1AndSignedPacketsAreRead) {
  Attitude att;
  att.time_boot_ms = 1234;
  att.yaw = 0.5f;
  uint8_t payload[kMaxPayload];
  EncodePayload(att, payload);
  const int length = LayoutOf<Attitude>().base_length;
  std::vector<uint8_t> v1 = {kMagicV1, static_cast<uint8_t>(length), 9, 1, 1, 30};
  v1.insert(v1.end(), payload, payload + length);
  uint16_t crc = CrcAccumulate(v1.data() + 1, v1.size() - 1, kCrcInit);
  crc = CrcAccumulate(Attitude::kCrcExtra, crc);
  v1.push_back(crc & 0xFF);
  v1.push_back(crc >> 8);

  Endpoint from;
  uint8_t frame[kMaxPacket];
  const size_t n = Encode(att, &from, frame);
  // Sign it: the flag changes the CRC (it covers the header), then 13 signature bytes follow.
  frame[2] = kIncompatSigned;
  crc = CrcAccumulate(frame + 1, n - 3, kCrcInit);
  crc = CrcAccumulate(Attitude::kCrcExtra, crc);
  frame[n - 2] = crc & 0xFF;
  frame[n - 1] = crc >> 8;
  std::vector<uint8_t> stream = v1;
  stream.insert(stream.end(), frame, frame + n);
  for (int i = 0; i < 13; ++i) stream.push_back(static_cast<uint8_t>(0xA0 + i));
  stream.insert(stream.end(), v1.begin(), v1.end());

  Parser parser;
  std::vector<Attitude> got;
  std::vector<bool> version1;
  parser.Feed(stream.data(), stream.size(), [&](const Packet& p) {
    got.push_back(p.As<Attitude>());
    version1.push_back(p.version1);
  });
  ASSERT_EQ(got.size(), 3u);
  for (const Attitude& a : got) {
    EXPECT_EQ(a.time_boot_ms, 1234u);
    EXPECT_EQ(a.yaw, 0.5f);
  }
  EXPECT_EQ(version1, (std::vector<bool>{true, false, true}));
  EXPECT_EQ(parser.stats().signed_packets, 1);
  EXPECT_EQ(parser.stats().garbage_bytes, 0);
}

// Damaged streams: every undamaged packet comes out, every damaged one is
// counted, none is handed out.
TEST(MavlinkFraming, GarbageBitFlipsAndTruncationsCostOnlyThemselves) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  Endpoint from{1, 1, 0};
  std::vector<uint8_t> stream;
  std::vector<Sent> good;
  int flipped = 0, truncated = 0;
  long long garbage = 0;
  for (int i = 0; i < 3000; ++i) {
    std::vector<uint8_t> one;
    std::vector<Sent> sent;
    AppendRandomMessage(rng, &from, &one, &sent);
    const uint32_t what = RandomIndex(rng, 10);
    if (what == 0) {  // one bit flipped anywhere after the magic
      const size_t at = 1 + RandomIndex(rng, static_cast<uint32_t>(one.size() - 1));
      one[at] ^= static_cast<uint8_t>(1u << RandomIndex(rng, 8));
      ++flipped;
    } else if (what == 1) {  // cut short
      one.resize(1 + RandomIndex(rng, static_cast<uint32_t>(one.size() - 1)));
      ++truncated;
    } else {
      good.push_back(sent[0]);
    }
    stream.insert(stream.end(), one.begin(), one.end());
    if (RandomIndex(rng, 4) == 0) {  // garbage, magic bytes included
      const uint32_t n = 1 + RandomIndex(rng, 40);
      for (uint32_t k = 0; k < n; ++k) {
        const uint32_t r = RandomIndex(rng, 16);
        stream.push_back(r == 0 ? kMagicV2 : r == 1 ? kMagicV1 : static_cast<uint8_t>(RandomU64(rng)));
      }
      garbage += n;
    }
  }
  Parser parser;
  const std::vector<Sent> got = ParseInPieces(stream, rng, &parser);
  // A flipped bit or garbage can, with probability ~2^-16 per try, form a
  // packet with a right CRC; with this seed none does, and a packet lost to
  // damage would show as a mismatch here.
  ASSERT_EQ(got.size(), good.size());
  for (size_t i = 0; i < good.size(); ++i) {
    EXPECT_EQ(got[i].id, good[i].id) << i;
    EXPECT_EQ(got[i].payload, good[i].payload) << i;
  }
  const ParserStats& s = parser.stats();
  EXPECT_GE(s.bad_crc + s.unknown_message + s.bad_flags, flipped / 2);
  EXPECT_GE(s.garbage_bytes, garbage / 2);
  EXPECT_GT(truncated, 100);
  EXPECT_GT(flipped, 100);
}

TEST(MavlinkFraming, UnknownMessagesAreCountedAndSkipped) {
  uint8_t payload[4] = {1, 2, 3, 4};
  Endpoint from;
  uint8_t frame[kMaxPacket];
  const size_t n = EncodeFrame(9999, 0, payload, 4, &from, frame);
  Heartbeat hb;
  uint8_t hb_frame[kMaxPacket];
  const size_t m = Encode(hb, &from, hb_frame);
  std::vector<uint8_t> stream(frame, frame + n);
  stream.insert(stream.end(), hb_frame, hb_frame + m);
  Parser parser;
  int heartbeats = 0;
  parser.Feed(stream.data(), stream.size(), [&](const Packet& p) { heartbeats += p.Is<Heartbeat>(); });
  EXPECT_EQ(heartbeats, 1);
  EXPECT_EQ(parser.stats().unknown_message, 1);
}

TEST(MavlinkFraming, EndOfDatagramDropsAPartialPacket) {
  Heartbeat hb;
  Endpoint from;
  uint8_t frame[kMaxPacket];
  const size_t n = Encode(hb, &from, frame);
  Parser parser;
  int packets = 0;
  auto count = [&](const Packet&) { ++packets; };
  parser.Feed(frame, n - 3, count);
  parser.EndOfDatagram();
  parser.Feed(frame, n, count);
  parser.EndOfDatagram();
  EXPECT_EQ(packets, 1);
  EXPECT_EQ(parser.stats().truncated, 1);
}

TEST(MavlinkFraming, RandomBytesNeverCrashAndRarelyMakePackets) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  std::vector<uint8_t> junk(4 << 20);
  for (uint8_t& b : junk) b = static_cast<uint8_t>(RandomU64(rng));
  Parser parser;
  long long packets = 0;
  parser.Feed(junk.data(), junk.size(), [&](const Packet&) { ++packets; });
  // 4 MiB of uniform bytes hold ~32k magics; each passes a 16-bit CRC with
  // probability 2^-16 only if its message id is one of the 11 known of 2^24
  // (v2) or 256 (v1): far below one packet expected.
  EXPECT_LE(packets, 1);
  EXPECT_GT(parser.stats().garbage_bytes, static_cast<long long>(junk.size()) / 2);
}

// ---- world (E, N, U; body x right, y forward, z up) -> NED / FRD -----------

// Worked by hand: a body heading grid east (yaw 90), level, with zero
// convergence. FRD forward = NED east, so the attitude is a +90 deg turn
// about down: q = (cos 45, 0, 0, sin 45). A point 3 m east, 4 m north and
// 5 m up of the origin is (4, 3, -5) in NED.
TEST(MavlinkLocalNed, HandCheckedEastHeading) {
  const LocalNed origin(Vec3(600000, 200000, 500), 46.9, 7.4, 500, 0.0);
  const Mat3 world_from_body = WorldFromBody({90, 0, 0});
  Quat q(origin.NedFromFrd(world_from_body));
  if (q.w() < 0) q.coeffs() *= -1;
  const double h = std::sqrt(0.5);
  EXPECT_NEAR(q.w(), h, 1e-12);
  EXPECT_NEAR(q.x(), 0, 1e-12);
  EXPECT_NEAR(q.y(), 0, 1e-12);
  EXPECT_NEAR(q.z(), h, 1e-12);
  const Vec3 ned = origin.NedFromWorld(Vec3(600003, 200004, 505));
  EXPECT_NEAR(ned.x(), 4, 1e-12);
  EXPECT_NEAR(ned.y(), 3, 1e-12);
  EXPECT_NEAR(ned.z(), -5, 1e-12);
  // Nose 10 deg up, heading north: FRD forward = (cos 10, 0, -sin 10) in NED.
  const Mat3 r = origin.NedFromFrd(WorldFromBody({0, 10, 0}));
  EXPECT_NEAR(r(0, 0), std::cos(DegToRad(10)), 1e-12);
  EXPECT_NEAR(r(2, 0), -std::sin(DegToRad(10)), 1e-12);
  // Right side 20 deg down, heading north: FRD right = (0, cos 20, sin 20) in NED.
  const Mat3 k = origin.NedFromFrd(WorldFromBody({0, 0, 20}));
  EXPECT_NEAR(k(1, 1), std::cos(DegToRad(20)), 1e-12);
  EXPECT_NEAR(k(2, 1), std::sin(DegToRad(20)), 1e-12);
}

// mavloc's yaw/pitch/roll (Rz(-yaw) Rx(pitch) Ry(roll), ENU/RFU) are the
// aerospace Z-Y-X angles of NED/FRD: the same numbers come back for random
// attitudes, the yaw less the convergence.
TEST(MavlinkLocalNed, RandomAttitudesKeepTheirAngles) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  for (int i = 0; i < 500; ++i) {
    const YawPitchRoll ypr{RandomUniform(rng, -179, 179), RandomUniform(rng, -80, 80), RandomUniform(rng, -170, 170)};
    const double convergence = DegToRad(RandomUniform(rng, -2, 2));
    const LocalNed origin(Vec3::Zero(), 47, 8, 400, convergence);
    const Vec3 rpy = RollPitchYawFromNedFrd(origin.NedFromFrd(WorldFromBody(ypr)));
    EXPECT_NEAR(RadToDeg(rpy.x()), ypr.roll_deg, 1e-9);
    EXPECT_NEAR(RadToDeg(rpy.y()), ypr.pitch_deg, 1e-9);
    EXPECT_NEAR(WrapDeg180(RadToDeg(rpy.z()) - (ypr.yaw_deg - RadToDeg(convergence))), 0, 1e-9);
    EXPECT_NEAR(origin.GridFromTrueYawDeg(origin.TrueFromGridYawRad(ypr.yaw_deg)), ypr.yaw_deg, 1e-9);
    // A world step along the true-north heading is pure NED x.
    const Vec3 north_world(std::sin(convergence), std::cos(convergence), 0);
    const Vec3 ned = origin.NedFromWorld(north_world);
    EXPECT_NEAR(ned.x(), 1, 1e-12);
    EXPECT_NEAR(ned.y(), 0, 1e-12);
  }
}

TEST(MavlinkLocalNed, CovarianceMapsAxesUnitsAndTheUpperTriangle) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  Eigen::Matrix4d a;
  for (int i = 0; i < 16; ++i) a(i / 4, i % 4) = RandomUniform(rng, -1, 1);
  const Mat4 c = a * a.transpose() + Mat4::Identity() * 0.1;  // E, N, U (m), yaw (deg)
  const double tilt = 3e-4;
  const Mat6 ned = NedPoseCovariance(c, 0.0, tilt);
  const double k = DegToRad(1.0);
  EXPECT_NEAR(ned(0, 0), c(1, 1), 1e-12);      // north = N
  EXPECT_NEAR(ned(1, 1), c(0, 0), 1e-12);      // east = E
  EXPECT_NEAR(ned(2, 2), c(2, 2), 1e-12);      // down = -U
  EXPECT_NEAR(ned(0, 1), c(1, 0), 1e-12);
  EXPECT_NEAR(ned(0, 2), -c(1, 2), 1e-12);
  EXPECT_NEAR(ned(2, 5), -c(2, 3) * k, 1e-12);  // m*deg -> m*rad, down = -U
  EXPECT_NEAR(ned(1, 5), c(0, 3) * k, 1e-12);
  EXPECT_NEAR(ned(5, 5), c(3, 3) * k * k, 1e-12);
  EXPECT_EQ(ned(3, 3), tilt);
  EXPECT_EQ(ned(4, 4), tilt);
  EXPECT_EQ(ned(3, 5), 0);
  // With a convergence the horizontal block rotates: trace and determinant stay.
  const Mat6 turned = NedPoseCovariance(c, DegToRad(0.8), tilt);
  const Eigen::Matrix2d turned_h = turned.topLeftCorner<2, 2>(), original_h = c.topLeftCorner<2, 2>();
  EXPECT_NEAR(turned_h.trace(), original_h.trace(), 1e-12);
  EXPECT_NEAR(turned_h.determinant(), original_h.determinant(), 1e-12);
  float upper[21];
  UpperTriangle(ned, upper);
  int index = 0;
  for (int i = 0; i < 6; ++i)
    for (int j = i; j < 6; ++j) EXPECT_EQ(upper[index++], static_cast<float>(ned(i, j))) << i << "," << j;
  EXPECT_EQ(upper[0], static_cast<float>(ned(0, 0)));
  EXPECT_EQ(upper[6], static_cast<float>(ned(1, 1)));
  EXPECT_EQ(upper[11], static_cast<float>(ned(2, 2)));
  EXPECT_EQ(upper[20], static_cast<float>(ned(5, 5)));
}

// The LV03 grid's north turns from true north east and west of Bern (the
// projection's centre): in Zurich, 1.1 deg of longitude east, true north
// points about 0.8 deg west of grid north; in Bern it is grid north.
TEST(MavlinkLocalNed, GridConvergenceOfLv03) {
  const Geodesy geodesy(kCrsLv03);
  const GeodesyWorldConversion conversion(geodesy);
  const double bern = RadToDeg(GridConvergenceRad(conversion, 46.9511, 7.4386, 550));
  const double zurich = RadToDeg(GridConvergenceRad(conversion, 47.3769, 8.5417, 410));
  EXPECT_NEAR(bern, 0.0, 0.01);
  EXPECT_GT(zurich, -1.0);
  EXPECT_LT(zurich, -0.6);
}

TEST(MavlinkPublisher, QualityFollowsTheLargestPositionSigma) {
  Mat4 c = Mat4::Zero();
  c(0, 0) = 0.25;  // 0.5 m east
  c(1, 1) = 1.0;   // 1 m north: the largest axis
  c(2, 2) = 0.04;
  c(3, 3) = 4;
  EXPECT_EQ(PoseQuality(c, 10), 90);
  c(1, 1) = 400;  // 20 m: worse than the profile's limit, still "worst", not "failed"
  EXPECT_EQ(PoseQuality(c, 10), 1);
  EXPECT_EQ(PoseQuality(Mat4::Zero(), 10), 100);
}

TEST(MavlinkPublisher, GpsWeekAndMilliseconds) {
  // 2024-01-01 00:00:00 UTC = UNIX 1704067200: GPS week 2295, Monday 00:00:18 GPS
  // (the week starts on Sunday; 86400 s + 18 leap seconds into it).
  uint16_t week = 0;
  uint32_t ms = 0;
  GpsWeekTime(1704067200.0, &week, &ms);
  EXPECT_EQ(week, 2295);
  EXPECT_EQ(ms, 86418000u);
}

// ---- the link over UDP on 127.0.0.1 ---------------------------------------------

// A stand-in autopilot: a socket that learns the link's address from its
// HEARTBEAT and sends packets back.
class LoopbackPeer {
 public:
  LoopbackPeer() {
    fd_ = ::socket(AF_INET, SOCK_DGRAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    EXPECT_EQ(::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    socklen_t n = sizeof a;
    ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &n);
    port_ = ntohs(a.sin_port);
  }
  ~LoopbackPeer() { ::close(fd_); }
  std::string Spec() const { return "udp:127.0.0.1:" + std::to_string(port_); }

  // Waits up to timeout_ms for datagrams; feeds them to the parser; the
  // first one tells where the link is.
  void Receive(int timeout_ms, std::vector<Sent>* got) {
    pollfd p{fd_, POLLIN, 0};
    uint8_t buffer[2048];
    while (::poll(&p, 1, timeout_ms) > 0) {
      sockaddr_in from{};
      socklen_t n = sizeof from;
      const ssize_t k = ::recvfrom(fd_, buffer, sizeof buffer, 0, reinterpret_cast<sockaddr*>(&from), &n);
      if (k <= 0) break;
      link_ = from;
      known_ = true;
      parser_.Feed(buffer, static_cast<size_t>(k), [&](const Packet& pk) {
        if (got) got->push_back({pk.message_id, DecodedFullPayload(pk), pk.sequence});
      });
      timeout_ms = 50;
    }
  }
  template <class M> void Send(const M& m) {
    ASSERT_TRUE(known_);
    uint8_t frame[kMaxPacket];
    const size_t n = Encode(m, &endpoint_, frame);
    ASSERT_EQ(::sendto(fd_, frame, n, 0, reinterpret_cast<const sockaddr*>(&link_), sizeof link_),
              static_cast<ssize_t>(n));
  }
  Endpoint endpoint_{9, 1, 0};

 private:
  int fd_ = -1, port_ = 0;
  bool known_ = false;
  sockaddr_in link_{};
  Parser parser_;
};

// Polls until the link's reader thread has handled what was sent (at most 5 s).
template <class F> void WaitUntil(F done) {
  for (int i = 0; i < 500 && !done(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_TRUE(done());
}

TEST(MavlinkLinkPriors, PairedByTheAutopilotClockAndReset) {
  LoopbackPeer autopilot;
  MavlinkLink link(OpenTransport(autopilot.Spec()), LinkOptions{});
  link.Start();
  autopilot.Receive(3000, nullptr);  // the link's first HEARTBEAT
  Heartbeat hb;
  hb.type = 2;        // quadrotor
  hb.autopilot = 12;  // PX4
  autopilot.Send(hb);
  auto attitude = [&](double t, double yaw) {
    Attitude a;
    a.time_boot_ms = static_cast<uint32_t>(std::lround(t * 1000));
    a.yaw = static_cast<float>(yaw);
    autopilot.Send(a);
  };
  auto gps = [&](double t, double lat) {
    GpsRawInt g;
    g.time_usec = static_cast<uint64_t>(std::llround(t * 1e6));
    g.fix_type = kGpsFixType3d;
    g.lat = static_cast<int32_t>(std::lround(lat * 1e7));
    g.lon = 85000000;
    g.alt = 450000;
    autopilot.Send(g);
  };
  // Yaw across +-pi: the interpolation takes the short way.
  attitude(10.0, 3.0);
  attitude(10.1, -3.0);
  gps(10.0, 47.0);
  gps(10.2, 47.0001);
  DistanceSensor d;
  d.time_boot_ms = 10040;
  d.min_distance = 20;
  d.max_distance = 4000;
  d.current_distance = 1234;
  d.orientation = kMavSensorRotationPitch270;
  autopilot.Send(d);
  d.time_boot_ms = 10060;
  d.orientation = 0;  // facing forward: not a height
  d.current_distance = 99;
  autopilot.Send(d);
  attitude(10.3, 0.0);  // the clock passes 10.05
  WaitUntil([&] { return link.counters().attitude_in == 3 && link.counters().distance_in == 2; });

  const AutopilotPriors p = link.PriorsAt(10.05, 2.0);
  ASSERT_TRUE(p.true_yaw_rad.has_value());
  const double short_way = 3.0 + 0.5 * (2 * kPi - 6.0);
  EXPECT_NEAR(std::remainder(*p.true_yaw_rad - short_way, 2 * kPi), 0, 1e-6);
  ASSERT_TRUE(p.lat_deg && p.lon_deg && p.alt_m);
  EXPECT_NEAR(*p.lat_deg, 47.000025, 1e-7);
  EXPECT_NEAR(*p.alt_m, 450.0, 1e-9);
  ASSERT_TRUE(p.agl_m.has_value());
  EXPECT_NEAR(*p.agl_m, 12.34, 1e-9);
  EXPECT_EQ(link.autopilot_system_id(), 9);
  const std::optional<double> t = link.AutopilotTimeOf(SteadyClock::now());
  ASSERT_TRUE(t.has_value());
  EXPECT_GT(*t, 10.2);  // the last stamp arrived before now

  // Too far from every sample: no prior.
  const AutopilotPriors far = link.PriorsAt(30.0, 0.0);
  EXPECT_FALSE(far.true_yaw_rad || far.lat_deg || far.agl_m);

  // The autopilot reboots: its old samples are forgotten.
  attitude(0.5, 1.0);
  WaitUntil([&] { return link.counters().attitude_in == 4; });
  const AutopilotPriors after = link.PriorsAt(10.05, 0.0);
  EXPECT_FALSE(after.true_yaw_rad || after.lat_deg);
  link.Stop();
  EXPECT_EQ(link.counters().reboots, 1);
  EXPECT_EQ(link.counters().attitude_in, 4);
  EXPECT_EQ(link.parser_stats().bad(), 0);
}

// A live camera without a log: frames stamped when they are read; every
// second frame already has a heading (from a log), which the link must keep.
class FakeLiveSource : public FrameSource {
 public:
  FrameRead Next(Frame* frame) override {
    frame->frame_id = next_;
    frame->t_s = 0.1 * static_cast<double>(next_);
    frame->captured = SteadyClock::now();
    frame->gps_lat_deg.reset();
    frame->gps_lon_deg.reset();
    frame->gps_height_m.reset();
    frame->agl_m.reset();
    frame->mag_yaw_deg.reset();
    if (next_ % 2 == 1) frame->mag_yaw_deg = 123.0;
    ++next_;
    return FrameRead::kFrame;
  }
  std::string Describe() const override { return "fake live camera"; }
  bool live() const override { return true; }

 private:
  long long next_ = 0;
};

TEST(MavlinkPriorSource, LiveFramesTakeTheSamplesOfTheirCaptureTime) {
  const Geodesy geodesy(kCrsLv03);
  const GeodesyWorldConversion conversion(geodesy);
  LoopbackPeer autopilot;
  MavlinkLink link(OpenTransport(autopilot.Spec()), LinkOptions{});
  link.Start();
  autopilot.Receive(3000, nullptr);
  LinkPriorSource source(std::make_unique<FakeLiveSource>(), link, conversion);
  // The autopilot has been up 100 s; its heading turns at 0.5 rad/s, its
  // GPS stands still in Zurich; ATTITUDE and GPS_RAW_INT at 50 Hz.
  const SteadyClock::time_point start = SteadyClock::now();
  auto boot_s = [&](SteadyClock::time_point t) { return 100.0 + std::chrono::duration<double>(t - start).count(); };
  std::atomic<bool> stop{false};
  std::thread stream([&] {
    while (!stop) {
      const double t = boot_s(SteadyClock::now());
      Attitude a;
      a.time_boot_ms = static_cast<uint32_t>(std::lround(t * 1000));
      a.yaw = static_cast<float>(0.5 * (t - 100.0));
      autopilot.Send(a);
      GpsRawInt g;
      g.time_usec = static_cast<uint64_t>(std::llround(t * 1e6));
      g.fix_type = kGpsFixType3d;
      g.lat = 473769000;
      g.lon = 85417000;
      g.alt = 410000;
      autopilot.Send(g);
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const double convergence_deg = RadToDeg(GridConvergenceRad(conversion, 47.3769, 8.5417, 410));
  Frame frame;
  for (int k = 0; k < 6; ++k) {
    ASSERT_EQ(source.Next(&frame), FrameRead::kFrame);
    ASSERT_TRUE(frame.gps_lat_deg && frame.mag_yaw_deg) << k;
    EXPECT_NEAR(*frame.gps_lat_deg, 47.3769, 1e-7);
    EXPECT_NEAR(*frame.gps_height_m, 410.0, 1e-9);
    if (k % 2 == 1) {
      EXPECT_EQ(*frame.mag_yaw_deg, 123.0);  // the frame's own value is kept
    } else {
      // The heading at the capture time (grid north), within the link's latency at 0.5 rad/s.
      const double expected = RadToDeg(0.5 * (boot_s(frame.captured) - 100.0)) + convergence_deg;
      EXPECT_NEAR(WrapDeg180(*frame.mag_yaw_deg - expected), 0, 2.0) << k;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  stop = true;
  stream.join();
  link.Stop();
  EXPECT_EQ(source.counters().frames, 6);
  EXPECT_EQ(source.counters().gps, 6);
  EXPECT_EQ(source.counters().yaw, 3);
}

PoseRecord RecordAt(long long k, const Vec3& position, const Geodesy& geodesy) {
  PoseRecord r;
  r.frame_id = k;
  r.t_s = 0.1 * static_cast<double>(k);
  r.status = PoseStatus::kOk;
  r.source = PoseSource::kGlobal;
  r.has_pose = true;
  r.world_from_cam.position = position;
  r.world_from_cam.world_from_cam = WorldFromCamFromBody(WorldFromBody({40, 3, -2}));
  const Vec3 wgs = geodesy.Wgs84FromWorld(position);
  r.lat_deg = wgs.x();
  r.lon_deg = wgs.y();
  r.yaw_deg = 40;
  r.covariance = Mat4::Identity() * 0.09;
  r.covariance(3, 3) = 1.0;
  return r;
}

TEST(MavlinkPublisher, OdometryFromPosesWithoutAllocating) {
  if (!alloc_counter::Available()) GTEST_SKIP() << "allocation counting is off (AddressSanitizer owns malloc)";
  const Geodesy geodesy(kCrsLv03);
  const GeodesyWorldConversion conversion(geodesy);
  LoopbackPeer autopilot;
  MavlinkLink link(OpenTransport(autopilot.Spec()), LinkOptions{});
  PosePublisher publisher(link, conversion, PublisherOptions{});
  link.Start();
  const Vec3 start(683000, 248000, 440);
  std::vector<PoseRecord> records;
  for (int k = 0; k < 60; ++k) records.push_back(RecordAt(k, start + Vec3(0.1 * k, 0.05 * k, 0), geodesy));
  records[40].world_from_cam.position += Vec3(50, 0, 0);  // a jump: the reset counter rises
  PreparedFrame frame(16);
  for (int k = 0; k < 60; ++k) {
    if (k == 5) alloc_counter::Start();
    frame.frame_id = k;
    frame.t_s = records[static_cast<size_t>(k)].t_s;
    frame.captured = SteadyClock::now();
    publisher.Publish(frame, records[static_cast<size_t>(k)], nullptr);
  }
  const long long allocations = alloc_counter::Stop();
  EXPECT_EQ(allocations, 0);
  std::vector<Sent> got;
  autopilot.Receive(1000, &got);
  link.Stop();

  std::vector<Odometry> odometry;
  int origins = 0;
  for (const Sent& s : got) {
    if (s.id == Odometry::kId) {
      Odometry o;
      DecodePayload(s.payload.data(), static_cast<int>(s.payload.size()), &o);
      odometry.push_back(o);
    }
    if (s.id == SetGpsGlobalOrigin::kId) {
      SetGpsGlobalOrigin o;
      DecodePayload(s.payload.data(), static_cast<int>(s.payload.size()), &o);
      EXPECT_EQ(o.latitude, static_cast<int32_t>(std::llround(records[0].lat_deg * 1e7)));
      EXPECT_EQ(o.altitude, 440000);
      ++origins;
    }
  }
  EXPECT_GE(origins, 1);
  ASSERT_EQ(odometry.size(), 60u);
  ASSERT_TRUE(publisher.origin().has_value());
  const LocalNed& origin = *publisher.origin();
  EXPECT_NEAR(RadToDeg(origin.convergence_rad), -0.81, 0.05);  // Zurich
  for (int k = 0; k < 60; ++k) {
    const Odometry& o = odometry[static_cast<size_t>(k)];
    const Vec3 ned = origin.NedFromWorld(records[static_cast<size_t>(k)].world_from_cam.position);
    EXPECT_NEAR(o.x, ned.x(), 1e-4);
    EXPECT_NEAR(o.y, ned.y(), 1e-4);
    EXPECT_NEAR(o.z, ned.z(), 1e-4);
    EXPECT_EQ(o.time_usec, static_cast<uint64_t>(std::llround(records[static_cast<size_t>(k)].t_s * 1e6)));
    EXPECT_EQ(o.frame_id, kMavFrameLocalFrd);
    EXPECT_EQ(o.child_frame_id, kMavFrameBodyFrd);
    EXPECT_EQ(o.estimator_type, kMavEstimatorTypeVision);
    EXPECT_EQ(o.quality, 97);  // 0.3 m of 10 m
    EXPECT_NEAR(o.pose_covariance[0], 0.09, 1e-7);
    EXPECT_NEAR(o.pose_covariance[20], DegToRad(1) * DegToRad(1), 1e-9);
    EXPECT_TRUE(std::isnan(o.velocity_covariance[0]));  // no tracker, no velocity
    const Vec3 rpy = RollPitchYawFromNedFrd(RotationFromQuaternion(o.q[0], o.q[1], o.q[2], o.q[3]));
    EXPECT_NEAR(RadToDeg(rpy.z()), 40 - RadToDeg(origin.convergence_rad), 1e-3);
    EXPECT_NEAR(RadToDeg(rpy.y()), 3, 1e-3);
    EXPECT_NEAR(RadToDeg(rpy.x()), -2, 1e-3);
    // The jump at 40 and the jump back at 41 each count.
    EXPECT_EQ(o.reset_counter, k < 40 ? 0 : k == 40 ? 1 : 2) << k;
  }
}

// ---- transports ------------------------------------------------------------------

TEST(MavlinkTransport, BadSpecsAreRefusedWithTheirReason) {
  for (const char* spec : {"udp:127.0.0.1", "udp::14550", "udp:127.0.0.1:99999", "tcp:127.0.0.1:5760",
                           "serial:/dev/ttyUSB0", "serial:/dev/ttyUSB0:12345", "serial:/nonexistent/tty:115200",
                           "udp:no-such-host.invalid:14550", "nonsense"}) {
    SCOPED_TRACE(spec);
    EXPECT_THROW(OpenTransport(spec), InputError);
  }
}

// The serial transport on a pseudo-terminal: 8N1 raw, bytes both ways.
TEST(MavlinkTransport, SerialRoundTripOnAPseudoTerminal) {
  const int master = ::posix_openpt(O_RDWR | O_NOCTTY);
  ASSERT_GE(master, 0);
  ASSERT_EQ(::grantpt(master), 0);
  ASSERT_EQ(::unlockpt(master), 0);
  const std::string slave = ::ptsname(master);
  std::unique_ptr<Transport> serial = OpenTransport("serial:" + slave + ":921600");
  EXPECT_FALSE(serial->datagrams());
  Heartbeat hb;
  hb.type = kMavTypeOnboardController;
  Endpoint from;
  uint8_t frame[kMaxPacket];
  const size_t n = Encode(hb, &from, frame);
  ASSERT_TRUE(serial->Send(frame, n));
  uint8_t got[64];
  size_t have = 0;
  pollfd p{master, POLLIN, 0};
  while (have < n && ::poll(&p, 1, 2000) > 0) {
    const ssize_t k = ::read(master, got + have, sizeof got - have);
    if (k <= 0) break;
    have += static_cast<size_t>(k);
  }
  ASSERT_EQ(have, n);
  EXPECT_EQ(0, std::memcmp(got, frame, n));  // raw: no byte translated
  ASSERT_EQ(::write(master, frame, n), static_cast<ssize_t>(n));
  Parser parser;
  int heartbeats = 0;
  for (int i = 0; i < 100 && heartbeats == 0; ++i) {
    uint8_t buffer[256];
    const long k = serial->Receive(buffer, sizeof buffer, 20);
    ASSERT_GE(k, 0);
    parser.Feed(buffer, static_cast<size_t>(k), [&](const Packet& pk) { heartbeats += pk.Is<Heartbeat>(); });
  }
  EXPECT_EQ(heartbeats, 1);
  ::close(master);
}

}  // namespace
}  // namespace mavloc::mavlink
