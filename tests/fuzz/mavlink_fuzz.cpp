// Fuzz target: the MAVLink parser (runtime/mavlink/frame.h) on any bytes,
// fed in pieces whose sizes the first byte sets, every good packet decoded
// as the message its id names, datagram ends between pieces.
#include <algorithm>
#include <cstdlib>

#include "runtime/mavlink/frame.h"

namespace {

void Decode(const mavloc::mavlink::Packet& p) {
  using namespace mavloc::mavlink;
  if (p.payload_length < 0 || static_cast<size_t>(p.payload_length) > kMaxPayload) std::abort();
  if (p.Is<Heartbeat>()) (void)p.As<Heartbeat>();
  if (p.Is<GpsRawInt>()) (void)p.As<GpsRawInt>();
  if (p.Is<Attitude>()) (void)p.As<Attitude>();
  if (p.Is<GlobalPositionInt>()) (void)p.As<GlobalPositionInt>();
  if (p.Is<GpsGlobalOrigin>()) (void)p.As<GpsGlobalOrigin>();
  if (p.Is<DistanceSensor>()) (void)p.As<DistanceSensor>();
  if (p.Is<CommandLong>()) (void)p.As<CommandLong>();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const size_t piece = 1 + data[0] % 64;
  const bool datagrams = data[0] & 0x80;
  mavloc::mavlink::Parser parser;
  for (size_t at = 1; at < size; at += piece) {
    const size_t n = std::min(piece, size - at);
    parser.Feed(data + at, n, Decode);
    if (datagrams) parser.EndOfDatagram();
  }
  return 0;
}
