#include "common/yaml_keys.h"

#include <fstream>
#include <map>
#include <vector>

#include "common/error.h"

namespace mavloc {

void RefuseDuplicateYamlKeys(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return;
  struct Mapping {
    size_t indent;
    std::map<std::string, int> keys;  // key -> line
  };
  std::vector<Mapping> open;  // the mappings enclosing the current line, outermost first
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    const size_t indent = line.find_first_not_of(' ');
    if (indent == std::string::npos || line[indent] == '#' || line[indent] == '%' || line[indent] == '-' ||
        line.compare(indent, 3, "...") == 0)
      continue;
    size_t colon = std::string::npos;
    for (size_t i = indent; i < line.size(); ++i) {
      const char c = line[i];
      if (c == ':' && (i + 1 == line.size() || line[i + 1] == ' ' || line[i + 1] == '\t' || line[i + 1] == '\r')) {
        colon = i;
        break;
      }
      if (c == ' ' || c == '"' || c == '\'' || c == '[' || c == '{' || c == '#') break;
    }
    if (colon == std::string::npos) continue;  // a continuation or a flow value, not a key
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
