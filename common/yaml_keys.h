// A check of YAML text that OpenCV's FileStorage does not make: a key given
// twice in the same mapping (FileStorage silently keeps one of them, so a
// camera or profile file would mean something else than it reads). Block
// mappings only (the files of docs/dataset.md and firmware_cfg/): a key is
// a line's first token ending in ':' at that line's indentation, and the
// mapping it belongs to is the nearest less indented key above it.
#pragma once

#include <string>

namespace mavloc {

// Throws InputError(path, line, column, "duplicated key ...") for the first
// key given twice in one mapping. Reads the file; a file that cannot be
// read is left to the YAML reader to report.
void RefuseDuplicateYamlKeys(const std::string& path);

}  // namespace mavloc
