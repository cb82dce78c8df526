// suitcap error handling.
//
// suitcap throws instead of aborting so that Python callers (through pybind11)
// and the headless binary both get a readable message and can exit non-zero.
// Every message about bad input names the file and the field it came from and
// what was expected, e.g.
//   configs/x.yaml: corner_detector.block_size: expected an odd integer >= 3, got 4
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

namespace suitcap {

// The one exception type suitcap throws for bad input or failed stages.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

// Builds "<file>: <field>: <message>" (empty parts are left out).
std::string FormatError(const std::string& file, const std::string& field, const std::string& message);

// Throws Error(FormatError(file, field, message)).
[[noreturn]] void ThrowInputError(const std::string& file, const std::string& field,
                                  const std::string& message);

}  // namespace suitcap

// THROW_CHECK(cond) << "message": throws suitcap::Error when cond is false.
// The streamed message is only built when the check fails.
#define SUITCAP_CHECK(cond) \
  if (cond) {               \
  } else                    \
    ::suitcap::internal::ErrorThrower(__FILE__, __LINE__, #cond).stream()

namespace suitcap::internal {
class ErrorThrower {
 public:
  ErrorThrower(const char* file, int line, const char* cond);
  [[noreturn]] ~ErrorThrower() noexcept(false);
  std::ostream& stream() { return stream_; }

 private:
  std::ostringstream stream_;
  std::string where_;
};
}  // namespace suitcap::internal
