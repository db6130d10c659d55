#include "common/yaml_text.h"

#include <fstream>
#include <map>
#include <vector>

#include "common/error.h"

namespace mavloc {
namespace {

// Empty if the line is inside the subset's characters, else why; *column set.
std::string BadCharacter(const std::string& line, bool last_line, int* column) {
  bool in_comment = false, in_quotes = false;
  for (size_t i = 0; i < line.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(line[i]);
    if (c == '"') in_quotes = !in_quotes;
    if (c == '#' && !in_quotes) in_comment = true;
    *column = static_cast<int>(i) + 1;
    // OpenCV's reader takes a NUL for the end of its buffer and, inside a
    // comment, loops forever (found by fuzzing).
    if (c == 0) return "a NUL byte in the text";
    if (in_comment) continue;
    if (c == '\r' && i + 1 == line.size() && !last_line) continue;  // CR LF
    if (c == '\t') continue;
    if (c < 0x20 || c == 0x7F) return "control character " + std::to_string(c) + " in the text";
    if (c >= 0x80) return "a non-ASCII byte outside a comment";
  }
  return {};
}

// Change of the flow-collection depth ('[' '{' minus ']' '}') over a line,
// outside quotes and comments.
int FlowDepthChange(const std::string& line) {
  int depth = 0;
  bool in_quotes = false;
  for (const char c : line) {
    if (c == '"') in_quotes = !in_quotes;
    if (in_quotes) continue;
    if (c == '#') break;
    if (c == '[' || c == '{') ++depth;
    if (c == ']' || c == '}') --depth;
  }
  return depth;
}

}  // namespace

void CheckYamlText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return;
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  struct Mapping {
    size_t indent;
    std::map<std::string, int> keys;  // key -> line
  };
  std::vector<Mapping> open;  // the mappings enclosing the current line, outermost first
  bool content_seen = false;  // a line other than the directive, the marker, a comment or blank
  int flow_depth = 0;         // open [ ] / { } at the start of the line
  int number = 0;
  for (size_t from = 0; from < text.size();) {
    size_t to = text.find('\n', from);
    const bool last_line = to == std::string::npos;
    if (last_line) to = text.size();
    const std::string line = text.substr(from, to - from);
    from = to + 1;
    ++number;
    int column = 1;
    if (const std::string why = BadCharacter(line, last_line, &column); !why.empty())
      throw InputError(path, number, column, why);
    const size_t indent = line.find_first_not_of(' ');
    if (indent == std::string::npos || line[indent] == '#' || line[indent] == '\r') continue;
    if (line[0] == '%') {
      if (number != 1) throw InputError(path, number, 1, "a directive other than a first-line %YAML");
      continue;
    }
    if (line.compare(0, 3, "---") == 0 || line.compare(0, 3, "...") == 0) {
      std::string rest = line.substr(3);
      if (!rest.empty() && rest.back() == '\r') rest.pop_back();
      if (content_seen || !(rest.empty() || rest[0] == ' ' || rest[0] == '\t'))
        throw InputError(path, number, 1, "a document marker other than one '---' before the keys");
      continue;
    }
    content_seen = true;
    size_t colon = std::string::npos;
    for (size_t i = indent; i < line.size(); ++i) {
      const char c = line[i];
      if (c == ':' && (i + 1 == line.size() || line[i + 1] == ' ' || line[i + 1] == '\t' || line[i + 1] == '\r')) {
        colon = i;
        break;
      }
      if (c == ' ' || c == '"' || c == '\'' || c == '[' || c == '{' || c == '#') break;
    }
    const int depth_before = flow_depth;
    flow_depth += FlowDepthChange(line);
    if (flow_depth < 0) throw InputError(path, number, 1, "a ']' or '}' that closes nothing");
    if (colon == std::string::npos) {
      // Only a flow list's continuation may stand on a line without a key:
      // other text there hung OpenCV 4.6's parser (" a:[4,7]" then "Roc-",
      // found by fuzzing).
      if (depth_before == 0)
        throw InputError(path, number, static_cast<int>(indent) + 1,
                         "a line that is neither 'key: value' nor inside a [ ] list");
      continue;
    }
    while (!open.empty() && open.back().indent > indent) open.pop_back();
    if (open.empty() || open.back().indent < indent) open.push_back(Mapping{indent, {}});
    const std::string key = line.substr(indent, colon - indent);
    const auto [it, inserted] = open.back().keys.emplace(key, number);
    if (!inserted)
      throw InputError(path, number, static_cast<int>(indent) + 1,
                       "duplicated key '" + key + "' (first on line " + std::to_string(it->second) + ")");
  }
}

}  // namespace mavloc
