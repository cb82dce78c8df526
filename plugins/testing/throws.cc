// A corner detector that throws from Detect (and from creation when asked):
// the SDK must turn both into error messages, never a crash.
#include "stages/plugin_sdk.h"

namespace {
class Throws : public suitcap::CornerDetector {
 public:
  struct Options {
    bool fail_create = false;
    int must_be_positive = 1;
    bool Check(std::string* error) const {
      if (must_be_positive <= 0) {
        *error = "'must_be_positive': must be > 0";
        return false;
      }
      return true;
    }
  };
  static suitcap::OptionBinder<Options> Binder() {
    suitcap::OptionBinder<Options> b;
    b.Add("fail_create", &Options::fail_create, "throw from the constructor")
        .Add("must_be_positive", &Options::must_be_positive, "a checked option");
    return b;
  }
  explicit Throws(const Options& o) {
    if (o.fail_create) throw std::runtime_error("deliberate failure in constructor");
  }
  std::vector<suitcap::Corner> Detect(const cv::Mat&) override {
    throw suitcap::Error("deliberate failure in Detect");
  }
};
}  // namespace

SUITCAP_CORNER_DETECTOR_PLUGIN(Throws, "test_throws", "0.0.1", "throws from Detect")
