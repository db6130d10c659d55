// Byte transports to the autopilot: a UDP socket (datagrams to HOST:PORT,
// whatever comes back read on the same socket) or a serial port (raw 8N1,
// no flow control). Opened at start-up (the only place that allocates or
// resolves names); Send and Receive are system calls on fixed buffers.
//
// Threads: Receive is called by one thread (the link's reader); Send may be
// called from any thread, one call at a time (the link serialises them).
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

namespace mavloc::mavlink {

class Transport {
 public:
  virtual ~Transport() = default;
  // Sends all n bytes or none that matter: false if the transport refused
  // them (a full serial buffer past a short wait, a network error).
  virtual bool Send(const uint8_t* bytes, size_t n) = 0;
  // Waits up to timeout_ms for bytes; returns how many were read into
  // buffer (0 on timeout), or -1 on an error that ends the link.
  virtual long Receive(uint8_t* buffer, size_t capacity, int timeout_ms) = 0;
  // True if every Receive returns one whole datagram (UDP).
  virtual bool datagrams() const = 0;
  virtual std::string Describe() const = 0;
};

// "udp:HOST:PORT" or "serial:DEVICE:BAUD" (DEVICE may contain ':', BAUD
// is the part after the last one). Throws InputError(spec, problem) for a
// malformed spec, an unknown host, a missing device or an unsupported baud.
std::unique_ptr<Transport> OpenTransport(const std::string& spec);

}  // namespace mavloc::mavlink
