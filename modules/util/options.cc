#include "util/options.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>

namespace suitcap {

const char* OptionTypeName(OptionType type) {
  switch (type) {
    case OptionType::kBool:
      return "bool";
    case OptionType::kInt:
      return "int";
    case OptionType::kDouble:
      return "double";
    case OptionType::kString:
      return "string";
  }
  return "?";
}

bool ParseBool(const std::string& text, bool* value) {
  if (text == "true" || text == "True" || text == "1" || text == "yes") {
    *value = true;
    return true;
  }
  if (text == "false" || text == "False" || text == "0" || text == "no") {
    *value = false;
    return true;
  }
  return false;
}

bool ParseInt(const std::string& text, int* value) {
  if (text.empty()) return false;
  const char* begin = text.data();
  const char* end = text.data() + text.size();
  // from_chars takes no '+': skip one, but do not accept "+-3".
  if (*begin == '+' && (++begin == end || *begin == '-')) return false;
  int v = 0;
  auto [ptr, ec] = std::from_chars(begin, end, v);
  if (ec != std::errc() || ptr != end) return false;
  *value = v;
  return true;
}

bool ParseFiniteDouble(const std::string& text, double* value) {
  // std::from_chars, not strtod: strtod skips leading whitespace, reads hex
  // floats ("0x1p3") and depends on the C locale's decimal point.
  if (text.empty()) return false;
  const char* begin = text.data();
  const char* end = text.data() + text.size();
  if (*begin == '+' && (++begin == end || *begin == '-')) return false;
  double v = 0;
  auto [ptr, ec] = std::from_chars(begin, end, v, std::chars_format::general);
  if (ec != std::errc() || ptr != end || !std::isfinite(v)) return false;
  *value = v;
  return true;
}

std::string FormatDouble(double value) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.17g", value);
  // Prefer the shortest representation that round-trips.
  for (int precision = 1; precision <= 17; ++precision) {
    char shorter[64];
    std::snprintf(shorter, sizeof(shorter), "%.*g", precision, value);
    const bool exponent = std::string(shorter).find('e') != std::string::npos;
    const double mag = std::fabs(value);
    if (exponent && mag >= 1e-4 && mag < 1e15) continue;  // prefer 70 to 7e+01
    if (std::strtod(shorter, nullptr) == value) return shorter;
  }
  return buf;
}

}  // namespace suitcap
