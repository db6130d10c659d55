// Errors of bad input: one message that names the file, the place and the
// problem. Library code throws InputError; programs catch it, print what()
// and decide (skip the item, or refuse to start). The per-frame runtime path
// never throws: it uses status codes instead.
#pragma once

#include <stdexcept>
#include <string>

namespace mavloc {

class InputError : public std::runtime_error {
 public:
  // file: the offending file; line/column: 1-based, 0 when not applicable.
  InputError(const std::string& file, int line, int column, const std::string& what);
  InputError(const std::string& file, const std::string& what) : InputError(file, 0, 0, what) {}

  const std::string& file() const { return file_; }
  int line() const { return line_; }
  int column() const { return column_; }
  // The problem alone, without the "file:line:col: " prefix.
  const std::string& problem() const { return problem_; }

 private:
  std::string file_;
  int line_;
  int column_;
  std::string problem_;
};

}  // namespace mavloc
