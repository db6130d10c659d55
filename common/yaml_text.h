// Checks of YAML text made before OpenCV's FileStorage reads it, for what
// that reader gets wrong: a key given twice in one mapping (it silently
// keeps one, so a camera or profile file would mean something else than it
// reads), and text outside the plain subset the files of docs/dataset.md and
// firmware_cfg/ use, on which it can loop forever (a fuzzed camera.yaml with
// a document marker followed by text, "---%:1", hung OpenCV 4.6's parser).
//
// The subset: printable ASCII, tabs, LF line ends (CR only before LF), any
// bytes but NUL inside comments (a NUL in a comment, too, hung the parser); an optional first line "%YAML:1.0" (or another
// version) and an optional "---" line right after it, no other directive
// or document marker. Every other line is a key (a line's first token
// ending in ':' followed by a space or the line end; its mapping is the
// nearest less indented key above) or continues a [ ] / { } flow value
// opened on a line above (text outside both hung the parser too).
#pragma once

#include <string>

namespace mavloc {

// Throws InputError(path, line, column, what) for the first problem. Reads
// the file; a file that cannot be read is left to the YAML reader to report.
void CheckYamlText(const std::string& path);

}  // namespace mavloc
