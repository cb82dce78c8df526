#include "util/options.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>

namespace suitcap {

const char* OptionTypeName(OptionType type) {
  switch (type) {
    case OptionType::kBool: return "bool";
    case OptionType::kInt: return "int";
    case OptionType::kDouble: return "double";
    case OptionType::kString: return "string";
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
  if (*begin == '+') ++begin;
  auto [ptr, ec] = std::from_chars(begin, end, *value);
  return ec == std::errc() && ptr == end;
}

bool ParseFiniteDouble(const std::string& text, double* value) {
  if (text.empty()) return false;
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (end != text.c_str() + text.size() || !std::isfinite(v)) return false;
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
