#include "common/error.h"

namespace mavloc {
namespace {
std::string Format(const std::string& file, int line, int column, const std::string& what) {
  std::string s = file;
  if (line > 0) s.append(":").append(std::to_string(line));
  if (column > 0) s.append(":").append(std::to_string(column));
  s.append(": ").append(what);
  return s;
}
}  // namespace

InputError::InputError(const std::string& file, int line, int column, const std::string& what)
    : std::runtime_error(Format(file, line, column, what)),
      file_(file), line_(line), column_(column), problem_(what) {}

}  // namespace mavloc
