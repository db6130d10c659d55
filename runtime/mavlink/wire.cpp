#include "runtime/mavlink/wire.h"

#include <initializer_list>

namespace mavloc::mavlink {

void FinishLayout(const char* message_name, Layout* layout) {
  const int n = layout->num_fields;
  // Wire order: base fields by element size, largest first, stable; then
  // the extensions in definition order.
  int k = 0;
  for (int size : {8, 4, 2, 1})
    for (int i = 0; i < n; ++i)
      if (!layout->fields[i].extension && layout->fields[i].element_size == size) layout->wire_order[k++] = i;
  for (int i = 0; i < n; ++i)
    if (layout->fields[i].extension) layout->wire_order[k++] = i;

  int offset = 0;
  uint16_t crc = CrcAccumulate(message_name, kCrcInit);
  crc = CrcAccumulate(static_cast<uint8_t>(' '), crc);
  for (int w = 0; w < n; ++w) {
    FieldSlot& f = layout->fields[layout->wire_order[w]];
    f.offset = offset;
    offset += f.element_size * f.count;
    if (f.extension) continue;
    layout->base_length = offset;
    crc = CrcAccumulate(f.type, crc);
    crc = CrcAccumulate(static_cast<uint8_t>(' '), crc);
    crc = CrcAccumulate(f.name, crc);
    crc = CrcAccumulate(static_cast<uint8_t>(' '), crc);
    if (f.array) crc = CrcAccumulate(static_cast<uint8_t>(f.count), crc);
  }
  layout->payload_length = offset;
  layout->crc_extra = static_cast<uint8_t>((crc & 0xFF) ^ (crc >> 8));
}

}  // namespace mavloc::mavlink
