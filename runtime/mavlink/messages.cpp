#include "runtime/mavlink/messages.h"

namespace mavloc::mavlink {
namespace {

template <class... M> int CrcExtraAmong(uint32_t id) {
  int extra = -1;
  ((id == M::kId ? (extra = M::kCrcExtra, 0) : 0), ...);
  return extra;
}

}  // namespace

int CrcExtraOf(uint32_t message_id) {
  return CrcExtraAmong<Heartbeat, GpsRawInt, Attitude, GlobalPositionInt, SetGpsGlobalOrigin, GpsGlobalOrigin,
                       CommandLong, VisionPositionEstimate, DistanceSensor, GpsInput, Odometry>(message_id);
}

}  // namespace mavloc::mavlink
