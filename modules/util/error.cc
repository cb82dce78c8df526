#include "util/error.h"

namespace suitcap {

std::string FormatError(const std::string& file, const std::string& field, const std::string& message) {
  std::string out;
  if (!file.empty()) out += file + ": ";
  if (!field.empty()) out += field + ": ";
  out += message;
  return out;
}

void ThrowInputError(const std::string& file, const std::string& field, const std::string& message) {
  throw Error(FormatError(file, field, message));
}

namespace internal {

ErrorThrower::ErrorThrower(const char* file, int line, const char* cond) {
  std::ostringstream where;
  where << "check failed (" << cond << ") at " << file << ":" << line;
  where_ = where.str();
}

ErrorThrower::~ErrorThrower() noexcept(false) {
  const std::string message = stream_.str();
  throw Error(message.empty() ? where_ : message + " [" + where_ + "]");
}

}  // namespace internal
}  // namespace suitcap
