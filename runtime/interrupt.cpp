#include "runtime/interrupt.h"

#include <csignal>
#include <cstdlib>

namespace mavloc {
namespace {

std::atomic<int> g_received{0};
static_assert(std::atomic<int>::is_always_lock_free, "the flag is set in a signal handler");

void OnSignal(int number) {
  int expected = 0;
  g_received.compare_exchange_strong(expected, number);
  std::signal(number, SIG_DFL);
}

}  // namespace

void InterruptFlag::Install() {
  struct sigaction action = {};
  action.sa_handler = OnSignal;
  sigemptyset(&action.sa_mask);
  action.sa_flags = 0;  // no SA_RESTART: a blocking wait for a camera frame returns
  for (const int number : {SIGINT, SIGTERM, SIGHUP}) sigaction(number, &action, nullptr);
  std::signal(SIGXFSZ, SIG_IGN);
}

const std::atomic<int>& InterruptFlag::received() { return g_received; }

void InterruptFlag::RaiseAgain() {
  const int number = g_received.load();
  if (number != 0) {
    std::signal(number, SIG_DFL);
    std::raise(number);
  }
  std::_Exit(1);
}

}  // namespace mavloc
