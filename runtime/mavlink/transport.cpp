#include "runtime/mavlink/transport.h"

#include <cerrno>
#include <cstring>

#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

#include "common/error.h"

namespace mavloc::mavlink {
namespace {

long PollRead(int fd, uint8_t* buffer, size_t capacity, int timeout_ms, bool datagram) {
  pollfd p{fd, POLLIN, 0};
  const int r = ::poll(&p, 1, timeout_ms);
  if (r < 0) return errno == EINTR ? 0 : -1;
  if (r == 0) return 0;
  if (p.revents & (POLLERR | POLLNVAL)) return -1;
  const ssize_t n = datagram ? ::recv(fd, buffer, capacity, 0) : ::read(fd, buffer, capacity);
  if (n < 0) return (errno == EAGAIN || errno == EINTR || errno == ECONNREFUSED) ? 0 : -1;
  if (n == 0 && !datagram) return (p.revents & POLLHUP) ? -1 : 0;
  return static_cast<long>(n);
}

class UdpTransport : public Transport {
 public:
  UdpTransport(const std::string& spec, const std::string& host, const std::string& port) : spec_(spec) {
    addrinfo hints{};
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_DGRAM;
    addrinfo* found = nullptr;
    const int rc = ::getaddrinfo(host.c_str(), port.c_str(), &hints, &found);
    if (rc != 0) throw InputError(spec, std::string("cannot resolve the address: ") + ::gai_strerror(rc));
    std::memcpy(&peer_, found->ai_addr, found->ai_addrlen);
    peer_length_ = found->ai_addrlen;
    fd_ = ::socket(found->ai_family, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    ::freeaddrinfo(found);
    if (fd_ < 0) throw InputError(spec, std::string("cannot open a UDP socket: ") + std::strerror(errno));
  }
  ~UdpTransport() override { ::close(fd_); }

  bool Send(const uint8_t* bytes, size_t n) override {
    return ::sendto(fd_, bytes, n, MSG_DONTWAIT, reinterpret_cast<const sockaddr*>(&peer_), peer_length_) ==
           static_cast<ssize_t>(n);
  }
  long Receive(uint8_t* buffer, size_t capacity, int timeout_ms) override {
    return PollRead(fd_, buffer, capacity, timeout_ms, true);
  }
  bool datagrams() const override { return true; }
  std::string Describe() const override { return spec_; }

 private:
  std::string spec_;
  int fd_ = -1;
  sockaddr_storage peer_{};
  socklen_t peer_length_ = 0;
};

speed_t BaudConstant(long baud) {
  switch (baud) {
    case 9600: return B9600;
    case 19200: return B19200;
    case 38400: return B38400;
    case 57600: return B57600;
    case 115200: return B115200;
    case 230400: return B230400;
    case 460800: return B460800;
    case 500000: return B500000;
    case 921600: return B921600;
    case 1000000: return B1000000;
    case 1500000: return B1500000;
    case 2000000: return B2000000;
    case 3000000: return B3000000;
  }
  return 0;
}

class SerialTransport : public Transport {
 public:
  SerialTransport(const std::string& spec, const std::string& device, long baud) : spec_(spec) {
    const speed_t speed = BaudConstant(baud);
    if (speed == 0) throw InputError(spec, "unsupported baud rate " + std::to_string(baud));
    fd_ = ::open(device.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd_ < 0) throw InputError(device, std::string("cannot open the serial port: ") + std::strerror(errno));
    termios t{};
    if (::tcgetattr(fd_, &t) != 0) {
      const int e = errno;
      ::close(fd_);
      throw InputError(device, std::string("not a serial port: ") + std::strerror(e));
    }
    ::cfmakeraw(&t);  // 8 data bits, no parity, no echo, no line editing
    t.c_cflag &= ~static_cast<tcflag_t>(CSTOPB | CRTSCTS | PARENB);
    t.c_cflag |= CLOCAL | CREAD | CS8;
    t.c_iflag &= ~static_cast<tcflag_t>(IXON | IXOFF | IXANY);
    t.c_cc[VMIN] = 0;
    t.c_cc[VTIME] = 0;
    ::cfsetispeed(&t, speed);
    ::cfsetospeed(&t, speed);
    if (::tcsetattr(fd_, TCSANOW, &t) != 0) {
      const int e = errno;
      ::close(fd_);
      throw InputError(device, std::string("cannot set 8N1 at ") + std::to_string(baud) + ": " + std::strerror(e));
    }
    ::tcflush(fd_, TCIOFLUSH);
  }
  ~SerialTransport() override { ::close(fd_); }

  // A frame written in part would corrupt the stream for the receiver only
  // until its parser resynchronises; the rest is given 20 ms to fit.
  bool Send(const uint8_t* bytes, size_t n) override {
    size_t done = 0;
    while (done < n) {
      const ssize_t k = ::write(fd_, bytes + done, n - done);
      if (k > 0) {
        done += static_cast<size_t>(k);
        continue;
      }
      if (k < 0 && errno != EAGAIN && errno != EINTR) return false;
      pollfd p{fd_, POLLOUT, 0};
      if (::poll(&p, 1, 20) <= 0) return false;
    }
    return true;
  }
  long Receive(uint8_t* buffer, size_t capacity, int timeout_ms) override {
    return PollRead(fd_, buffer, capacity, timeout_ms, false);
  }
  bool datagrams() const override { return false; }
  std::string Describe() const override { return spec_; }

 private:
  std::string spec_;
  int fd_ = -1;
};

}  // namespace

std::unique_ptr<Transport> OpenTransport(const std::string& spec) {
  const size_t colon = spec.find(':');
  const size_t last = spec.rfind(':');
  if (colon == std::string::npos || last == colon || last + 1 >= spec.size())
    throw InputError(spec, "expected udp:HOST:PORT or serial:DEVICE:BAUD");
  const std::string kind = spec.substr(0, colon);
  const std::string where = spec.substr(colon + 1, last - colon - 1);
  const std::string number = spec.substr(last + 1);
  char* end = nullptr;
  const long value = std::strtol(number.c_str(), &end, 10);
  if (*end != '\0' || value <= 0 || where.empty())
    throw InputError(spec, "expected udp:HOST:PORT or serial:DEVICE:BAUD");
  if (kind == "udp") {
    if (value > 65535) throw InputError(spec, "port out of range 1..65535");
    return std::make_unique<UdpTransport>(spec, where, number);
  }
  if (kind == "serial") return std::make_unique<SerialTransport>(spec, where, value);
  throw InputError(spec, "unknown link kind '" + kind + "' (udp or serial)");
}

}  // namespace mavloc::mavlink
