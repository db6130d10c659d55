#include "runtime/profile.h"

#include <array>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>

#include <opencv2/core.hpp>

#include "common/error.h"
#include "common/yaml_text.h"

namespace mavloc {
namespace {

#define MAVLOC_PROFILE_ROW(group, type, key, value, range, unit, meaning) \
  ProfileField{group, #key, &RuntimeProfile::key, range, unit, meaning},
const ProfileField kFields[] = {MAVLOC_PROFILE_FIELDS(MAVLOC_PROFILE_ROW)};
#undef MAVLOC_PROFILE_ROW

// A number in fixed notation with the fewest decimals that read back to the
// same value (as a float when as_float).
std::string NumberText(double v, bool as_float = false) {
  if (!std::isfinite(v)) return v != v ? "nan" : (v > 0 ? "inf" : "-inf");
  char text[64];
  for (int decimals = 0; decimals <= 20; ++decimals) {
    std::snprintf(text, sizeof text, "%.*f", decimals, v);
    if (as_float ? std::strtof(text, nullptr) == static_cast<float>(v) : std::strtod(text, nullptr) == v) break;
  }
  return text;
}

// Empty if the value is valid for the field, else the reason.
std::string RangeError(const ProfileField& f, const RuntimeProfile& p) {
  const ProfileRange& r = f.range;
  const bool ok = std::visit(
      [&](auto member) {
        const auto& v = p.*member;
        using T = std::decay_t<decltype(v)>;
        if constexpr (std::is_same_v<T, std::string>) return r.Allows(v);
        else if constexpr (std::is_same_v<T, bool> || std::is_same_v<T, uint64_t>) return true;
        else return r.Contains(static_cast<double>(v));
      },
      f.member);
  if (ok) return {};
  const std::string range = r.Text();
  const char* lead = r.choices ? "one of " : (range[0] == '[' || range[0] == '(') ? "in " : "";
  return std::string(f.key) + " must be " + lead + range + ", not " + f.ValueText(p);
}

// Reads one node into a field of the given type; throws on a type mismatch.
void ReadNode(const cv::FileNode& n, const std::string& path, const char* key, double* v) {
  if (!n.isReal() && !n.isInt()) throw InputError(path, std::string("key '") + key + "' must be a number");
  *v = static_cast<double>(n);
}
void ReadNode(const cv::FileNode& n, const std::string& path, const char* key, float* v) {
  double d = 0;
  ReadNode(n, path, key, &d);
  *v = static_cast<float>(d);
}
void ReadNode(const cv::FileNode& n, const std::string& path, const char* key, int* v) {
  if (!n.isInt()) throw InputError(path, std::string("key '") + key + "' must be an integer");
  *v = static_cast<int>(n);
}
void ReadNode(const cv::FileNode& n, const std::string& path, const char* key, uint64_t* v) {
  // FileStorage integers are 32-bit: a seed is written as a decimal string
  // or an int; both are accepted.
  if (n.isInt()) {
    const int i = static_cast<int>(n);
    if (i < 0) throw InputError(path, std::string("key '") + key + "' must be >= 0");
    *v = static_cast<uint64_t>(i);
    return;
  }
  if (n.isString()) {
    // Digits only: no sign, no blanks (strtoull would wrap "-5" to 2^64 - 5).
    const std::string s = static_cast<std::string>(n);
    uint64_t u = 0;
    const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), u);
    if (!s.empty() && ec == std::errc() && ptr == s.data() + s.size()) {
      *v = u;
      return;
    }
  }
  throw InputError(path, std::string("key '") + key + "' must be a non-negative integer");
}
void ReadNode(const cv::FileNode& n, const std::string& path, const char* key, std::string* v) {
  if (!n.isString()) throw InputError(path, std::string("key '") + key + "' must be a string");
  *v = static_cast<std::string>(n);
}
void ReadNode(const cv::FileNode& n, const std::string& path, const char* key, bool* v) {
  // YAML true/false reach FileStorage as strings; 0/1 as integers.
  if (n.isInt()) {
    const int i = static_cast<int>(n);
    if (i == 0 || i == 1) {
      *v = i == 1;
      return;
    }
  } else if (n.isString()) {
    const std::string s = static_cast<std::string>(n);
    if (s == "true" || s == "false") {
      *v = s == "true";
      return;
    }
  }
  throw InputError(path, std::string("key '") + key + "' must be true or false");
}

// The value as YAML: strings and the seed quoted, reals with a decimal point.
std::string YamlValue(const ProfileField& f, const RuntimeProfile& p) {
  return std::visit(
      [&](auto member) {
        using T = std::decay_t<decltype(p.*member)>;
        std::string text = f.ValueText(p);
        if constexpr (std::is_same_v<T, std::string> || std::is_same_v<T, uint64_t>) return "\"" + text + "\"";
        else if constexpr (std::is_floating_point_v<T>) {
          if (text.find('.') == std::string::npos) text += ".0";
          return text;
        } else return text;
      },
      f.member);
}

}  // namespace

bool ProfileRange::Contains(double v) const {
  if (!std::isfinite(v)) return false;
  if (lo_open ? !(v > lo) : !(v >= lo)) return false;
  if (hi_open ? !(v < hi) : !(v <= hi)) return false;
  return true;
}

bool ProfileRange::Allows(const std::string& choice) const {
  if (choices == nullptr) return true;
  std::string_view rest = choices;
  while (true) {
    const size_t bar = rest.find('|');
    if (rest.substr(0, bar) == choice) return true;
    if (bar == std::string_view::npos) return false;
    rest.remove_prefix(bar + 1);
  }
}

std::string ProfileRange::Text() const {
  if (choices) {
    std::string t = choices;
    for (size_t i = t.find('|'); i != std::string::npos; i = t.find('|', i + 2)) t.replace(i, 1, ", ");
    return t;
  }
  const bool low = std::isfinite(lo), high = std::isfinite(hi);
  if (!low && !high) return lo_open && hi_open ? "finite" : "any";
  if (!high) return std::string(lo_open ? "> " : ">= ") + NumberText(lo);
  if (!low) return std::string(hi_open ? "< " : "<= ") + NumberText(hi);
  return std::string(lo_open ? "(" : "[") + NumberText(lo) + ", " + NumberText(hi) + (hi_open ? ")" : "]");
}

std::string ProfileField::ValueText(const RuntimeProfile& p) const {
  return std::visit(
      [&](auto m) -> std::string {
        const auto& v = p.*m;
        using T = std::decay_t<decltype(v)>;
        if constexpr (std::is_same_v<T, std::string>) return v;
        else if constexpr (std::is_same_v<T, bool>) return v ? "true" : "false";
        else if constexpr (std::is_same_v<T, uint64_t> || std::is_same_v<T, int>) return std::to_string(v);
        else if constexpr (std::is_same_v<T, float>) return NumberText(v, true);
        else return NumberText(v);
      },
      member);
}

std::span<const ProfileField> ProfileFields() { return kFields; }

std::string RuntimeProfile::Check() const {
  for (const ProfileField& f : kFields) {
    const std::string why = RangeError(f, *this);
    if (!why.empty()) return why;
  }
  // Rules between fields.
  if (global_candidates > max_candidates) return "global_candidates must be <= max_candidates";
  if (min_inliers > max_matches) return "min_inliers must be <= max_matches";
  if (pnp_lo_max_points != 0 && (pnp_lo_max_points < 6 || pnp_lo_max_points > max_matches))
    return "pnp_lo_max_points must be 0 (all inliers) or in [6, max_matches]";
  if (monte_carlo_subset_size > min_inliers) return "monte_carlo_subset_size must be <= min_inliers";
  if (verify_min_matches > max_matches) return "verify_min_matches must be <= max_matches";
  if (monte_carlo_subsets > 0 && monte_carlo_min_valid > monte_carlo_subsets)
    return "monte_carlo_min_valid must be <= monte_carlo_subsets (or monte_carlo_subsets 0)";
  if (vo_min_inliers > max_keypoints) return "vo_min_inliers must be <= max_keypoints";
  if (!(max_height_above_ground_m > min_height_above_ground_m))
    return "max_height_above_ground_m must be > min_height_above_ground_m";
  return {};
}

RuntimeProfile RuntimeProfile::Load(const std::string& path) {
  {
    std::ifstream probe(path);
    if (!probe) throw InputError(path, "cannot open the profile");
  }
  CheckYamlText(path);
  cv::FileStorage fs;
  try {
    fs.open(path, cv::FileStorage::READ | cv::FileStorage::FORMAT_YAML);
  } catch (const cv::Exception& e) {
    throw InputError(path, std::string("not valid YAML: ") + e.err);
  } catch (const std::exception& e) {  // OpenCV's parser also fails with std::length_error (found by fuzzing)
    throw InputError(path, std::string("not valid YAML (") + e.what() + ")");
  }
  if (!fs.isOpened()) throw InputError(path, "not valid YAML");
  // A root that is no mapping makes every key lookup an OpenCV assertion.
  if (!fs.root().isMap()) throw InputError(path, "not a YAML mapping of keys");
  RuntimeProfile p;
  for (const ProfileField& f : kFields) {
    const cv::FileNode n = fs[f.key];
    if (n.empty() || n.isNone()) continue;  // absent: the default
    std::visit([&](auto member) { ReadNode(n, path, f.key, &(p.*member)); }, f.member);
  }
  const cv::FileNode root = fs.root();
  for (auto it = root.begin(); it != root.end(); ++it) {
    const std::string name = (*it).name();
    bool known = false;
    for (const ProfileField& f : kFields) known = known || name == f.key;
    if (!known) throw InputError(path, "unknown key '" + name + "' (see firmware_cfg/README.md)");
  }
  const std::string why = p.Check();
  if (!why.empty()) throw InputError(path, why);
  return p;
}

namespace {
template <typename T>
bool ParseWhole(const std::string& text, T* v) {
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), end, *v);
  return !text.empty() && ec == std::errc() && ptr == end;
}
}  // namespace

std::string RuntimeProfile::Set(const std::string& key, const std::string& text) {
  for (const ProfileField& f : kFields) {
    if (key != f.key) continue;
    return std::visit(
        [&](auto member) -> std::string {
          using T = std::decay_t<decltype(this->*member)>;
          if constexpr (std::is_same_v<T, std::string>) {
            this->*member = text;
          } else if constexpr (std::is_same_v<T, bool>) {
            if (text != "true" && text != "false") return key + " must be true or false, not '" + text + "'";
            this->*member = text == "true";
          } else if constexpr (std::is_floating_point_v<T>) {
            T v = 0;
            if (!ParseWhole(text, &v) || !std::isfinite(v)) return key + " must be a finite number, not '" + text + "'";
            this->*member = v;
          } else {
            T v = 0;  // int, or the uint64_t seed (from_chars refuses a sign for unsigned)
            if (!ParseWhole(text, &v))
              return key + " must be " + (std::is_signed_v<T> ? "an integer" : "a non-negative integer") +
                     " in the type's range, not '" + text + "'";
            this->*member = v;
          }
          const std::string why = RangeError(f, *this);
          return why;
        },
        f.member);
  }
  return "unknown profile field '" + key + "'";
}

ProfileMemory ProfileMemoryBytes(const RuntimeProfile& p, int width, int height) {
  // Per-unit bytes: measured (see profile.h), rounded up.
  constexpr double kPerMatch = 240, kPerKeypoint = 350, kPerKeypointPerSlot = 90, kPerPixel = 32;
  constexpr double kProgram = 64.0 * (1 << 20);
  ProfileMemory m;
  m.candidate_spans = 2.0 * sizeof(float) * p.max_candidates * static_cast<double>(p.max_db_features_per_cutout);
  m.matches = kPerMatch * p.max_matches;
  m.keypoints = (kPerKeypoint + kPerKeypointPerSlot * p.ring_slots) * p.max_keypoints;
  m.images = kPerPixel * static_cast<double>(width) * height;
  m.program = kProgram;
  return m;
}

std::string ProfileMemory::Largest() const {
  const std::pair<double, const char*> terms[] = {
      {candidate_spans, "max_candidates x max_db_features_per_cutout"},
      {matches, "max_matches"},
      {keypoints, "max_keypoints x ring_slots"},
      {images, "the camera's image size"}};
  const auto* largest = &terms[0];
  for (const auto& t : terms)
    if (t.first > largest->first) largest = &t;
  return largest->second;
}

std::string CheckProfileMemory(const RuntimeProfile& p, int width, int height) {
  const ProfileMemory m = ProfileMemoryBytes(p, width, height);
  const double mib = m.total() / (1 << 20);
  if (mib <= p.max_memory_mb) return {};
  char text[256];
  std::snprintf(text, sizeof text, "the maxima need about %.0f MiB at start-up, above max_memory_mb %d (mostly %s)",
                mib, p.max_memory_mb, m.Largest().c_str());
  return text;
}

std::string RuntimeProfile::ToYaml() const {
  std::ostringstream o;
  o << "%YAML:1.0\n---\n"
       "# mavloc-localize runtime profile. Keys left out keep their default; unknown\n"
       "# keys are refused. Every field, its range, unit and meaning: runtime/profile.h\n"
       "# and firmware_cfg/README.md.\n";
  const char* group = "";
  for (const ProfileField& f : kFields) {
    if (std::strcmp(group, f.group) != 0) {
      group = f.group;
      o << "\n# ---- " << group << " ----\n";
    }
    std::string line = std::string(f.key) + ": " + YamlValue(f, *this);
    // FileStorage reads true/false as text up to the end of the line: no comment after a flag.
    if (!std::holds_alternative<bool RuntimeProfile::*>(f.member)) {
      line.resize(std::max<size_t>(line.size() + 1, 44), ' ');
      line += "# " + f.range.Text() + (*f.unit ? std::string(" ") + f.unit : std::string());
    }
    o << line << "\n";
  }
  return o.str();
}

std::string ProfileMarkdownTable() {
  const RuntimeProfile defaults;
  std::ostringstream o;
  o << "| field | default | range | unit | meaning |\n|---|---|---|---|---|\n";
  for (const ProfileField& f : kFields)
    o << "| `" << f.key << "` | " << f.ValueText(defaults) << " | " << f.range.Text() << " | " << f.unit << " | "
      << f.meaning << " |\n";
  return o.str();
}

}  // namespace mavloc
