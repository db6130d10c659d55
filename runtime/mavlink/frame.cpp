#include "runtime/mavlink/frame.h"

#include <cstring>

namespace mavloc::mavlink {

size_t EncodeFrame(uint32_t message_id, uint8_t crc_extra, const uint8_t* payload, int payload_length,
                   Endpoint* from, uint8_t* out) {
  out[0] = kMagicV2;
  out[1] = static_cast<uint8_t>(payload_length);
  out[2] = 0;  // incompat_flags: not signed
  out[3] = 0;  // compat_flags
  out[4] = from->sequence++;
  out[5] = from->system_id;
  out[6] = from->component_id;
  out[7] = static_cast<uint8_t>(message_id & 0xFF);
  out[8] = static_cast<uint8_t>((message_id >> 8) & 0xFF);
  out[9] = static_cast<uint8_t>((message_id >> 16) & 0xFF);
  std::memcpy(out + kHeaderV2, payload, static_cast<size_t>(payload_length));
  const size_t end = kHeaderV2 + static_cast<size_t>(payload_length);
  uint16_t crc = CrcAccumulate(out + 1, end - 1, kCrcInit);
  crc = CrcAccumulate(crc_extra, crc);
  out[end] = static_cast<uint8_t>(crc & 0xFF);
  out[end + 1] = static_cast<uint8_t>(crc >> 8);
  return end + 2;
}

Parser::Step Parser::Examine() {
  const uint8_t magic = buffer_[0];
  if (magic != kMagicV2 && magic != kMagicV1) {
    stats_.garbage_bytes += static_cast<long long>(SkipToMagic());
    return Step::kSkipped;
  }
  const bool v1 = magic == kMagicV1;
  const size_t header = v1 ? kHeaderV1 : kHeaderV2;
  if (!v1 && size_ >= 3 && (buffer_[2] & ~kIncompatSigned) != 0) {
    ++stats_.bad_flags;
    return Step::kBad;
  }
  if (size_ < header) return Step::kNeedMore;
  const size_t length = buffer_[1];
  const bool is_signed = !v1 && (buffer_[2] & kIncompatSigned) != 0;
  const size_t total = header + length + 2 + (is_signed ? kSignatureLength : 0);
  if (size_ < total) return Step::kNeedMore;

  const uint32_t id = v1 ? buffer_[5]
                         : static_cast<uint32_t>(buffer_[7]) | (static_cast<uint32_t>(buffer_[8]) << 8) |
                               (static_cast<uint32_t>(buffer_[9]) << 16);
  const int extra = CrcExtraOf(id);
  if (extra < 0) {
    ++stats_.unknown_message;
    return Step::kBad;
  }
  uint16_t crc = CrcAccumulate(buffer_ + 1, header + length - 1, kCrcInit);
  crc = CrcAccumulate(static_cast<uint8_t>(extra), crc);
  const uint16_t sent =
      static_cast<uint16_t>(buffer_[header + length] | (static_cast<uint16_t>(buffer_[header + length + 1]) << 8));
  if (crc != sent) {
    ++stats_.bad_crc;
    return Step::kBad;
  }
  packet_.message_id = id;
  packet_.version1 = v1;
  packet_.sequence = buffer_[v1 ? 2 : 4];
  packet_.system_id = buffer_[v1 ? 3 : 5];
  packet_.component_id = buffer_[v1 ? 4 : 6];
  packet_.payload = buffer_ + header;
  packet_.payload_length = static_cast<int>(length);
  packet_length_ = total;
  ++stats_.packets;
  if (is_signed) ++stats_.signed_packets;
  return Step::kPacket;
}

size_t Parser::SkipToMagic() {
  size_t k = 0;
  while (k < size_ && buffer_[k] != kMagicV2 && buffer_[k] != kMagicV1) ++k;
  Consume(k);
  return k;
}

void Parser::Consume(size_t n) {
  if (n >= size_) {
    size_ = 0;
    return;
  }
  std::memmove(buffer_, buffer_ + n, size_ - n);
  size_ -= n;
}

void Parser::EndOfDatagram() {
  if (size_ == 0) return;
  ++stats_.truncated;
  size_ = 0;
}

}  // namespace mavloc::mavlink
