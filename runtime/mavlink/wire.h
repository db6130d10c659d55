// The MAVLink 2 wire rules for one message payload, written from the
// protocol's definition (mavlink.io "Serialization", message_definitions
// common.xml / minimal.xml):
//
// - Fields are sent little-endian in "wire order": the base fields sorted
//   by the size of their element type, largest first (a stable sort, so
//   fields of one size keep their definition order; an array counts by its
//   element type), then the extension fields in definition order.
// - CRC_EXTRA seeds each message's checksum so that two ends with different
//   definitions refuse each other: X.25 CRC of "NAME " and, for every base
//   field in wire order, "type name " plus the array length as one byte for
//   an array; extensions do not take part. CRC_EXTRA = low byte ^ high byte.
// - The CRC is CRC-16/MCRF4XX (X.25: polynomial 0x1021 reflected, initial
//   0xFFFF, no final xor).
//
// A message is a struct that lists its fields in definition order through
// a static template Fields(message, visitor) (see messages.h); the layout (offsets
// in the wire order) is derived from that list once per message type and
// kept in a fixed array. Nothing here allocates.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <type_traits>

namespace mavloc::mavlink {

// ---- CRC-16/MCRF4XX ---------------------------------------------------------

constexpr uint16_t kCrcInit = 0xFFFF;

constexpr uint16_t CrcAccumulate(uint8_t byte, uint16_t crc) {
  uint8_t t = static_cast<uint8_t>(byte ^ static_cast<uint8_t>(crc & 0xFF));
  t = static_cast<uint8_t>(t ^ static_cast<uint8_t>(t << 4));
  return static_cast<uint16_t>((crc >> 8) ^ (static_cast<uint16_t>(t) << 8) ^ (static_cast<uint16_t>(t) << 3) ^
                               (static_cast<uint16_t>(t) >> 4));
}

constexpr uint16_t CrcAccumulate(const uint8_t* bytes, size_t n, uint16_t crc) {
  for (size_t i = 0; i < n; ++i) crc = CrcAccumulate(bytes[i], crc);
  return crc;
}

constexpr uint16_t CrcAccumulate(const char* text, uint16_t crc) {
  for (; *text; ++text) crc = CrcAccumulate(static_cast<uint8_t>(*text), crc);
  return crc;
}

// ---- field types ------------------------------------------------------------

// The definition's name of a scalar field type (as CRC_EXTRA spells it).
template <class T> constexpr const char* TypeName();
template <> constexpr const char* TypeName<uint8_t>() { return "uint8_t"; }
template <> constexpr const char* TypeName<int8_t>() { return "int8_t"; }
template <> constexpr const char* TypeName<uint16_t>() { return "uint16_t"; }
template <> constexpr const char* TypeName<int16_t>() { return "int16_t"; }
template <> constexpr const char* TypeName<uint32_t>() { return "uint32_t"; }
template <> constexpr const char* TypeName<int32_t>() { return "int32_t"; }
template <> constexpr const char* TypeName<uint64_t>() { return "uint64_t"; }
template <> constexpr const char* TypeName<int64_t>() { return "int64_t"; }
template <> constexpr const char* TypeName<float>() { return "float"; }
template <> constexpr const char* TypeName<double>() { return "double"; }

template <class T> struct FieldShape {
  using Element = T;
  static constexpr int kCount = 1;
  static constexpr bool kArray = false;
};
template <class T, size_t N> struct FieldShape<T[N]> {
  using Element = T;
  static constexpr int kCount = static_cast<int>(N);
  static constexpr bool kArray = true;
};

// Little-endian scalar copy (the build machines and the drone's CPUs are
// little-endian; the static_assert keeps a big-endian port from silently
// sending garbage).
static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "MAVLink framing assumes a little-endian CPU");
template <class T> inline void PutScalar(uint8_t* out, T v) { std::memcpy(out, &v, sizeof(T)); }
template <class T> inline T GetScalar(const uint8_t* in) {
  T v;
  std::memcpy(&v, in, sizeof(T));
  return v;
}

// ---- layout ---------------------------------------------------------------------

constexpr int kMaxFields = 32;
constexpr size_t kMaxPayload = 255;

struct FieldSlot {
  const char* name = nullptr;
  const char* type = nullptr;
  int element_size = 0;
  int count = 0;  // array length, 1 for a scalar
  bool array = false;
  bool extension = false;
  int offset = 0;  // in the payload, wire order
};

// A message's fields in definition order and their wire offsets.
struct Layout {
  FieldSlot fields[kMaxFields];  // definition order
  int num_fields = 0;
  int wire_order[kMaxFields] = {};  // indices into fields, in wire order
  int payload_length = 0;          // all fields, extensions included
  int base_length = 0;             // without the extensions (MAVLink 1 length)
  uint8_t crc_extra = 0;           // computed from the fields (see above)
};

// Collects the field list of a message (visitor of Fields()).
class LayoutCollector {
 public:
  explicit LayoutCollector(Layout* layout) : layout_(layout) {}
  void Extensions() { extension_ = true; }
  template <class T> void operator()(const char* name, const T&) {
    using Shape = FieldShape<T>;
    FieldSlot& s = layout_->fields[layout_->num_fields++];
    s.name = name;
    s.type = TypeName<typename Shape::Element>();
    s.element_size = static_cast<int>(sizeof(typename Shape::Element));
    s.count = Shape::kCount;
    s.array = Shape::kArray;
    s.extension = extension_;
  }

 private:
  Layout* layout_;
  bool extension_ = false;
};

// Sorts, places and computes CRC_EXTRA of a collected field list.
void FinishLayout(const char* message_name, Layout* layout);

// The layout of message type M, computed on first use (thread-safe static).
template <class M> const Layout& LayoutOf() {
  static const Layout layout = [] {
    Layout l;
    const M m{};
    LayoutCollector collect(&l);
    M::Fields(m, collect);
    FinishLayout(M::kName, &l);
    return l;
  }();
  return layout;
}

// ---- payload encode / decode ----------------------------------------------------

class PayloadWriter {
 public:
  PayloadWriter(const Layout& layout, uint8_t* payload) : layout_(layout), payload_(payload) {}
  void Extensions() {}
  template <class T> void operator()(const char*, const T& value) {
    using Shape = FieldShape<T>;
    using E = typename Shape::Element;
    uint8_t* out = payload_ + layout_.fields[index_++].offset;
    if constexpr (Shape::kArray) {
      for (int i = 0; i < Shape::kCount; ++i) PutScalar<E>(out + i * sizeof(E), value[i]);
    } else {
      PutScalar<E>(out, value);
    }
  }

 private:
  const Layout& layout_;
  uint8_t* payload_;
  int index_ = 0;
};

class PayloadReader {
 public:
  PayloadReader(const Layout& layout, const uint8_t* payload) : layout_(layout), payload_(payload) {}
  void Extensions() {}
  template <class T> void operator()(const char*, T& value) {
    using Shape = FieldShape<T>;
    using E = typename Shape::Element;
    const uint8_t* in = payload_ + layout_.fields[index_++].offset;
    if constexpr (Shape::kArray) {
      for (int i = 0; i < Shape::kCount; ++i) value[i] = GetScalar<E>(in + i * sizeof(E));
    } else {
      value = GetScalar<E>(in);
    }
  }

 private:
  const Layout& layout_;
  const uint8_t* payload_;
  int index_ = 0;
};

// Writes m's payload (full length, wire order) into payload[0..kMaxPayload);
// returns the length after trailing-zero truncation (at least 1 byte).
template <class M> int EncodePayload(const M& m, uint8_t* payload) {
  const Layout& layout = LayoutOf<M>();
  std::memset(payload, 0, static_cast<size_t>(layout.payload_length));
  PayloadWriter w(layout, payload);
  M::Fields(m, w);
  int n = layout.payload_length;
  while (n > 1 && payload[n - 1] == 0) --n;
  return n;
}

// Reads m from a received payload of `length` bytes: a truncated payload is
// zero-extended, bytes past the known fields (a newer definition's
// extensions) are ignored.
template <class M> void DecodePayload(const uint8_t* payload, int length, M* m) {
  const Layout& layout = LayoutOf<M>();
  uint8_t full[kMaxPayload];
  const int n = length < layout.payload_length ? length : layout.payload_length;
  std::memcpy(full, payload, static_cast<size_t>(n));
  std::memset(full + n, 0, static_cast<size_t>(layout.payload_length - n));
  PayloadReader r(layout, full);
  M::Fields(*m, r);
}

}  // namespace mavloc::mavlink
