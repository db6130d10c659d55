// The MAVLink messages mavloc sends and reads, written from the official
// definitions (message_definitions/v1.0 minimal.xml, standard.xml,
// common.xml). Each struct lists its fields in definition order, extensions
// after Extensions(); wire.h derives the wire order and CRC_EXTRA from that
// list. kCrcExtra is the value stated by the definitions' generators; a test
// checks it against the one computed from the fields.
//
// Out: HEARTBEAT, ODOMETRY, VISION_POSITION_ESTIMATE, GPS_INPUT,
// SET_GPS_GLOBAL_ORIGIN, COMMAND_LONG (MAV_CMD_REQUEST_MESSAGE for the EKF
// origin). In: HEARTBEAT, GPS_RAW_INT, GLOBAL_POSITION_INT, ATTITUDE,
// DISTANCE_SENSOR, GPS_GLOBAL_ORIGIN.
#pragma once

#include <cstdint>

namespace mavloc::mavlink {

// ---- enum values used (minimal.xml / common.xml) ----------------------------
constexpr uint8_t kMavTypeGcs = 6;                  // MAV_TYPE_GCS
constexpr uint8_t kMavTypeOnboardController = 18;   // MAV_TYPE_ONBOARD_CONTROLLER
constexpr uint8_t kMavAutopilotInvalid = 8;         // MAV_AUTOPILOT_INVALID
constexpr uint8_t kMavStateStandby = 3;             // MAV_STATE_STANDBY
constexpr uint8_t kMavStateActive = 4;              // MAV_STATE_ACTIVE
constexpr uint8_t kMavCompIdVio = 197;              // MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY
constexpr uint8_t kMavFrameBodyFrd = 12;            // MAV_FRAME_BODY_FRD
constexpr uint8_t kMavFrameLocalFrd = 20;           // MAV_FRAME_LOCAL_FRD
constexpr uint8_t kMavEstimatorTypeVision = 2;      // MAV_ESTIMATOR_TYPE_VISION
constexpr uint8_t kMavSensorRotationPitch270 = 25;  // MAV_SENSOR_ROTATION_PITCH_270: facing down
constexpr uint16_t kMavCmdRequestMessage = 512;     // MAV_CMD_REQUEST_MESSAGE
constexpr uint8_t kGpsFixTypeNoFix = 1;             // GPS_FIX_TYPE_NO_FIX
constexpr uint8_t kGpsFixType2d = 2;                // GPS_FIX_TYPE_2D_FIX
constexpr uint8_t kGpsFixType3d = 3;                // GPS_FIX_TYPE_3D_FIX
// GPS_INPUT_IGNORE_FLAGS
constexpr uint16_t kGpsInputIgnoreVelHoriz = 8;
constexpr uint16_t kGpsInputIgnoreVelVert = 16;
constexpr uint16_t kGpsInputIgnoreSpeedAccuracy = 32;
constexpr uint8_t kMavlinkVersion = 3;  // HEARTBEAT.mavlink_version of MAVLink 2 senders

// ---- minimal.xml ---------------------------------------------------------------

struct Heartbeat {
  static constexpr uint32_t kId = 0;
  static constexpr uint8_t kCrcExtra = 50;
  static constexpr const char* kName = "HEARTBEAT";
  uint8_t type = 0;
  uint8_t autopilot = 0;
  uint8_t base_mode = 0;
  uint32_t custom_mode = 0;
  uint8_t system_status = 0;
  uint8_t mavlink_version = kMavlinkVersion;  // uint8_t_mavlink_version: a uint8_t on the wire and in CRC_EXTRA
  template <class S, class V> static void Fields(S& m, V& v) {
    v("type", m.type);
    v("autopilot", m.autopilot);
    v("base_mode", m.base_mode);
    v("custom_mode", m.custom_mode);
    v("system_status", m.system_status);
    v("mavlink_version", m.mavlink_version);
  }
};

// ---- standard.xml / common.xml -------------------------------------------------

struct GpsRawInt {
  static constexpr uint32_t kId = 24;
  static constexpr uint8_t kCrcExtra = 24;
  static constexpr const char* kName = "GPS_RAW_INT";
  uint64_t time_usec = 0;  // us, UNIX epoch or since boot (told apart by magnitude)
  uint8_t fix_type = 0;
  int32_t lat = 0, lon = 0;  // degE7
  int32_t alt = 0;           // mm above mean sea level
  uint16_t eph = UINT16_MAX, epv = UINT16_MAX, vel = UINT16_MAX, cog = UINT16_MAX;
  uint8_t satellites_visible = UINT8_MAX;
  int32_t alt_ellipsoid = 0;
  uint32_t h_acc = 0, v_acc = 0, vel_acc = 0, hdg_acc = 0;
  uint16_t yaw = 0;
  template <class S, class V> static void Fields(S& m, V& v) {
    v("time_usec", m.time_usec);
    v("fix_type", m.fix_type);
    v("lat", m.lat);
    v("lon", m.lon);
    v("alt", m.alt);
    v("eph", m.eph);
    v("epv", m.epv);
    v("vel", m.vel);
    v("cog", m.cog);
    v("satellites_visible", m.satellites_visible);
    v.Extensions();
    v("alt_ellipsoid", m.alt_ellipsoid);
    v("h_acc", m.h_acc);
    v("v_acc", m.v_acc);
    v("vel_acc", m.vel_acc);
    v("hdg_acc", m.hdg_acc);
    v("yaw", m.yaw);
  }
};

struct Attitude {
  static constexpr uint32_t kId = 30;
  static constexpr uint8_t kCrcExtra = 39;
  static constexpr const char* kName = "ATTITUDE";
  uint32_t time_boot_ms = 0;
  float roll = 0, pitch = 0, yaw = 0;  // rad, NED (yaw from true north)
  float rollspeed = 0, pitchspeed = 0, yawspeed = 0;
  template <class S, class V> static void Fields(S& m, V& v) {
    v("time_boot_ms", m.time_boot_ms);
    v("roll", m.roll);
    v("pitch", m.pitch);
    v("yaw", m.yaw);
    v("rollspeed", m.rollspeed);
    v("pitchspeed", m.pitchspeed);
    v("yawspeed", m.yawspeed);
  }
};

struct GlobalPositionInt {
  static constexpr uint32_t kId = 33;
  static constexpr uint8_t kCrcExtra = 104;
  static constexpr const char* kName = "GLOBAL_POSITION_INT";
  uint32_t time_boot_ms = 0;
  int32_t lat = 0, lon = 0;  // degE7
  int32_t alt = 0;           // mm above mean sea level
  int32_t relative_alt = 0;  // mm above home
  int16_t vx = 0, vy = 0, vz = 0;  // cm/s
  uint16_t hdg = UINT16_MAX;       // cdeg
  template <class S, class V> static void Fields(S& m, V& v) {
    v("time_boot_ms", m.time_boot_ms);
    v("lat", m.lat);
    v("lon", m.lon);
    v("alt", m.alt);
    v("relative_alt", m.relative_alt);
    v("vx", m.vx);
    v("vy", m.vy);
    v("vz", m.vz);
    v("hdg", m.hdg);
  }
};

struct SetGpsGlobalOrigin {
  static constexpr uint32_t kId = 48;
  static constexpr uint8_t kCrcExtra = 41;
  static constexpr const char* kName = "SET_GPS_GLOBAL_ORIGIN";
  uint8_t target_system = 0;
  int32_t latitude = 0, longitude = 0;  // degE7
  int32_t altitude = 0;                 // mm above mean sea level
  uint64_t time_usec = 0;
  template <class S, class V> static void Fields(S& m, V& v) {
    v("target_system", m.target_system);
    v("latitude", m.latitude);
    v("longitude", m.longitude);
    v("altitude", m.altitude);
    v.Extensions();
    v("time_usec", m.time_usec);
  }
};

struct GpsGlobalOrigin {
  static constexpr uint32_t kId = 49;
  static constexpr uint8_t kCrcExtra = 39;
  static constexpr const char* kName = "GPS_GLOBAL_ORIGIN";
  int32_t latitude = 0, longitude = 0;  // degE7
  int32_t altitude = 0;                 // mm above mean sea level
  uint64_t time_usec = 0;
  template <class S, class V> static void Fields(S& m, V& v) {
    v("latitude", m.latitude);
    v("longitude", m.longitude);
    v("altitude", m.altitude);
    v.Extensions();
    v("time_usec", m.time_usec);
  }
};

struct CommandLong {
  static constexpr uint32_t kId = 76;
  static constexpr uint8_t kCrcExtra = 152;
  static constexpr const char* kName = "COMMAND_LONG";
  uint8_t target_system = 0, target_component = 0;
  uint16_t command = 0;
  uint8_t confirmation = 0;
  float param1 = 0, param2 = 0, param3 = 0, param4 = 0, param5 = 0, param6 = 0, param7 = 0;
  template <class S, class V> static void Fields(S& m, V& v) {
    v("target_system", m.target_system);
    v("target_component", m.target_component);
    v("command", m.command);
    v("confirmation", m.confirmation);
    v("param1", m.param1);
    v("param2", m.param2);
    v("param3", m.param3);
    v("param4", m.param4);
    v("param5", m.param5);
    v("param6", m.param6);
    v("param7", m.param7);
  }
};

struct VisionPositionEstimate {
  static constexpr uint32_t kId = 102;
  static constexpr uint8_t kCrcExtra = 158;
  static constexpr const char* kName = "VISION_POSITION_ESTIMATE";
  uint64_t usec = 0;
  float x = 0, y = 0, z = 0;           // m, local NED
  float roll = 0, pitch = 0, yaw = 0;  // rad
  float covariance[21] = {};           // upper triangle of (x, y, z, roll, pitch, yaw), row-major
  uint8_t reset_counter = 0;
  template <class S, class V> static void Fields(S& m, V& v) {
    v("usec", m.usec);
    v("x", m.x);
    v("y", m.y);
    v("z", m.z);
    v("roll", m.roll);
    v("pitch", m.pitch);
    v("yaw", m.yaw);
    v.Extensions();
    v("covariance", m.covariance);
    v("reset_counter", m.reset_counter);
  }
};

struct DistanceSensor {
  static constexpr uint32_t kId = 132;
  static constexpr uint8_t kCrcExtra = 85;
  static constexpr const char* kName = "DISTANCE_SENSOR";
  uint32_t time_boot_ms = 0;
  uint16_t min_distance = 0, max_distance = 0, current_distance = 0;  // cm
  uint8_t type = 0, id = 0, orientation = 0, covariance = UINT8_MAX;
  float horizontal_fov = 0, vertical_fov = 0;
  float quaternion[4] = {};
  uint8_t signal_quality = 0;
  template <class S, class V> static void Fields(S& m, V& v) {
    v("time_boot_ms", m.time_boot_ms);
    v("min_distance", m.min_distance);
    v("max_distance", m.max_distance);
    v("current_distance", m.current_distance);
    v("type", m.type);
    v("id", m.id);
    v("orientation", m.orientation);
    v("covariance", m.covariance);
    v.Extensions();
    v("horizontal_fov", m.horizontal_fov);
    v("vertical_fov", m.vertical_fov);
    v("quaternion", m.quaternion);
    v("signal_quality", m.signal_quality);
  }
};

struct GpsInput {
  static constexpr uint32_t kId = 232;
  static constexpr uint8_t kCrcExtra = 151;
  static constexpr const char* kName = "GPS_INPUT";
  uint64_t time_usec = 0;
  uint8_t gps_id = 0;
  uint16_t ignore_flags = 0;
  uint32_t time_week_ms = 0;
  uint16_t time_week = 0;
  uint8_t fix_type = 0;
  int32_t lat = 0, lon = 0;  // degE7
  float alt = 0;             // m above mean sea level
  float hdop = 0, vdop = 0;
  float vn = 0, ve = 0, vd = 0;  // m/s
  float speed_accuracy = 0, horiz_accuracy = 0, vert_accuracy = 0;
  uint8_t satellites_visible = 0;
  uint16_t yaw = 0;  // cdeg from true north, 0 = not available, 36000 = north
  template <class S, class V> static void Fields(S& m, V& v) {
    v("time_usec", m.time_usec);
    v("gps_id", m.gps_id);
    v("ignore_flags", m.ignore_flags);
    v("time_week_ms", m.time_week_ms);
    v("time_week", m.time_week);
    v("fix_type", m.fix_type);
    v("lat", m.lat);
    v("lon", m.lon);
    v("alt", m.alt);
    v("hdop", m.hdop);
    v("vdop", m.vdop);
    v("vn", m.vn);
    v("ve", m.ve);
    v("vd", m.vd);
    v("speed_accuracy", m.speed_accuracy);
    v("horiz_accuracy", m.horiz_accuracy);
    v("vert_accuracy", m.vert_accuracy);
    v("satellites_visible", m.satellites_visible);
    v.Extensions();
    v("yaw", m.yaw);
  }
};

struct Odometry {
  static constexpr uint32_t kId = 331;
  static constexpr uint8_t kCrcExtra = 91;
  static constexpr const char* kName = "ODOMETRY";
  uint64_t time_usec = 0;
  uint8_t frame_id = 0, child_frame_id = 0;
  float x = 0, y = 0, z = 0;
  float q[4] = {1, 0, 0, 0};  // w, x, y, z
  float vx = 0, vy = 0, vz = 0;
  float rollspeed = 0, pitchspeed = 0, yawspeed = 0;
  float pose_covariance[21] = {};
  float velocity_covariance[21] = {};
  uint8_t reset_counter = 0;
  uint8_t estimator_type = 0;
  int8_t quality = 0;
  template <class S, class V> static void Fields(S& m, V& v) {
    v("time_usec", m.time_usec);
    v("frame_id", m.frame_id);
    v("child_frame_id", m.child_frame_id);
    v("x", m.x);
    v("y", m.y);
    v("z", m.z);
    v("q", m.q);
    v("vx", m.vx);
    v("vy", m.vy);
    v("vz", m.vz);
    v("rollspeed", m.rollspeed);
    v("pitchspeed", m.pitchspeed);
    v("yawspeed", m.yawspeed);
    v("pose_covariance", m.pose_covariance);
    v("velocity_covariance", m.velocity_covariance);
    v.Extensions();
    v("reset_counter", m.reset_counter);
    v("estimator_type", m.estimator_type);
    v("quality", m.quality);
  }
};

// The CRC_EXTRA of a received message id, or -1 for an id mavloc does not
// know (such packets are counted and skipped: their CRC cannot be checked).
int CrcExtraOf(uint32_t message_id);

}  // namespace mavloc::mavlink
