// MAVLink packets: the MAVLink 2 frame mavloc sends, and a streaming
// parser of what comes back (MAVLink 2, and MAVLink 1 from older links).
//
// MAVLink 2 frame: 0xFD, payload length, incompat_flags, compat_flags,
// sequence, system id, component id, message id (3 bytes, little-endian),
// payload (trailing zeros trimmed), CRC-16/MCRF4XX of everything after the
// magic plus the message's CRC_EXTRA (little-endian), and a 13-byte
// signature when incompat_flags has bit 0 (read past, not checked).
// MAVLink 1: 0xFE, length, sequence, system, component, message id (1
// byte), payload, CRC.
//
// The parser takes bytes in any pieces and hands out whole packets whose
// CRC is right. Whatever else arrives (bytes between packets, a packet
// whose CRC is wrong, a packet cut short, an unknown incompat flag, a
// message id without a known CRC_EXTRA) is counted and skipped; after a bad
// packet the search for the next one restarts at the byte after the bad
// one's magic, so a truncated packet costs only itself. Fixed buffers, no
// allocation, never throws.
#pragma once

#include <cstddef>
#include <cstdint>

#include "runtime/mavlink/messages.h"
#include "runtime/mavlink/wire.h"

namespace mavloc::mavlink {

constexpr uint8_t kMagicV2 = 0xFD;
constexpr uint8_t kMagicV1 = 0xFE;
constexpr size_t kHeaderV2 = 10;  // magic .. message id
constexpr size_t kHeaderV1 = 6;
constexpr size_t kSignatureLength = 13;
constexpr uint8_t kIncompatSigned = 0x01;
constexpr size_t kMaxPacket = kHeaderV2 + kMaxPayload + 2 + kSignatureLength;  // 280

// Who sends: the system and component ids of the frames, and the sequence.
struct Endpoint {
  uint8_t system_id = 1;
  uint8_t component_id = kMavCompIdVio;
  uint8_t sequence = 0;  // incremented by every encoded frame
};

// Writes one MAVLink 2 frame of a payload into out (room for kMaxPacket);
// returns its length. Advances from->sequence.
size_t EncodeFrame(uint32_t message_id, uint8_t crc_extra, const uint8_t* payload, int payload_length,
                   Endpoint* from, uint8_t* out);

template <class M> size_t Encode(const M& message, Endpoint* from, uint8_t* out) {
  uint8_t payload[kMaxPayload];
  const int n = EncodePayload(message, payload);
  return EncodeFrame(M::kId, M::kCrcExtra, payload, n, from, out);
}

// One received packet; payload points into the parser (valid until the next Feed()).
struct Packet {
  uint32_t message_id = 0;
  uint8_t system_id = 0, component_id = 0, sequence = 0;
  bool version1 = false;
  const uint8_t* payload = nullptr;
  int payload_length = 0;

  template <class M> bool Is() const { return message_id == M::kId; }
  // Decodes the payload as M (call after Is<M>()).
  template <class M> M As() const {
    M m;
    DecodePayload(payload, payload_length, &m);
    return m;
  }
};

struct ParserStats {
  long long packets = 0;          // good packets handed out
  long long garbage_bytes = 0;    // bytes that started no packet
  long long bad_crc = 0;          // packets whose CRC did not match (corrupt or cut short)
  long long unknown_message = 0;  // good framing, message id without a known CRC_EXTRA
  long long bad_flags = 0;        // MAVLink 2 packets with an unknown incompat flag
  long long signed_packets = 0;   // signed packets (accepted, signature not checked)
  long long truncated = 0;        // a datagram ended inside a packet
  long long bad() const { return bad_crc + unknown_message + bad_flags + truncated; }
};

class Parser {
 public:
  // Parses bytes; calls on_packet(const Packet&) for each good packet.
  template <class F> void Feed(const uint8_t* bytes, size_t n, F&& on_packet) {
    for (size_t i = 0; i < n; ++i) {
      buffer_[size_++] = bytes[i];
      Drain(on_packet);
    }
  }
  // A datagram transport ends a datagram: a packet still incomplete was cut
  // short (MAVLink over UDP sends whole packets per datagram).
  void EndOfDatagram();
  const ParserStats& stats() const { return stats_; }

 private:
  enum class Step { kNeedMore, kPacket, kBad, kSkipped };
  // Looks at buffer_[0..size_): needs more bytes, a whole good packet of
  // packet_length_ bytes, a bad start (drop one byte and look again), or
  // garbage skipped up to the next magic (look again).
  Step Examine();
  template <class F> void Drain(F& on_packet) {
    for (;;) {
      if (size_ == 0) return;
      const Step step = Examine();
      if (step == Step::kNeedMore) return;
      if (step == Step::kPacket) {
        on_packet(packet_);
        Consume(packet_length_);
      } else if (step == Step::kBad) {
        Consume(1);
      }
    }
  }
  void Consume(size_t n);
  size_t SkipToMagic();

  uint8_t buffer_[kMaxPacket + 1];
  size_t size_ = 0;
  size_t packet_length_ = 0;
  Packet packet_;
  ParserStats stats_;
};

}  // namespace mavloc::mavlink
