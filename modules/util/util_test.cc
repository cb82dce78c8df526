// Unit tests of the util module: OptionBinder and the strict parsers behind
// it, FormatDouble, atomic files, ReadFile, Progress lines, error formatting.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "util/atomic_file.h"
#include "util/error.h"
#include "util/options.h"
#include "util/progress.h"
#include "util/testing.h"

namespace suitcap {
namespace {

namespace fs = std::filesystem;
using suitcap::testing::Contains;
using suitcap::testing::ErrorOf;

// A fresh, empty directory per test, removed afterwards.
class TempDir {
 public:
  TempDir() : path_(testing::MakeTempDir("util")) {}
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const fs::path& path() const { return path_; }
  // Names of everything directly in `dir`.
  static std::vector<std::string> List(const fs::path& dir) {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    return names;
  }

 private:
  fs::path path_;
};

std::string Slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// ---------------------------------------------------------------------------
// OptionBinder

struct DemoOptions {
  int block_size = 5;     // odd, >= 3
  double quality = 0.01;  // in (0, 1]
  double scale = 70;      // formats as "70", not "7e+01"
  bool refine = true;
  std::string mode = "fast";

  bool Check(std::string* error) const {
    if (block_size < 3 || block_size % 2 == 0) {
      *error = "'block_size': expected an odd integer >= 3, got " + std::to_string(block_size);
      return false;
    }
    if (!(quality > 0 && quality <= 1)) {
      *error = "'quality': must be in (0, 1]";
      return false;
    }
    return true;
  }
};

OptionBinder<DemoOptions> DemoBinder() {
  OptionBinder<DemoOptions> b;
  b.Add("block_size", &DemoOptions::block_size, "window size")
      .Add("quality", &DemoOptions::quality, "quality level")
      .Add("scale", &DemoOptions::scale, "scale factor")
      .Add("refine", &DemoOptions::refine, "sub-pixel refinement")
      .Add("mode", &DemoOptions::mode, "speed mode");
  return b;
}

TEST(OptionBinder, DescribeListsFieldsInOrderWithDefaults) {
  const std::vector<OptionDesc> d = DemoBinder().Describe();
  ASSERT_EQ(d.size(), 5u);
  EXPECT_EQ(d[0].name, "block_size");
  EXPECT_EQ(d[0].type, OptionType::kInt);
  EXPECT_EQ(d[0].default_value, "5");
  EXPECT_EQ(d[0].help, "window size");
  EXPECT_EQ(d[1].name, "quality");
  EXPECT_EQ(d[1].type, OptionType::kDouble);
  EXPECT_EQ(d[1].default_value, "0.01");
  EXPECT_EQ(d[2].default_value, "70");
  EXPECT_EQ(d[3].type, OptionType::kBool);
  EXPECT_EQ(d[3].default_value, "true");
  EXPECT_EQ(d[4].type, OptionType::kString);
  EXPECT_EQ(d[4].default_value, "fast");
  EXPECT_STREQ(OptionTypeName(OptionType::kDouble), "double");
  EXPECT_STREQ(OptionTypeName(OptionType::kBool), "bool");
}

TEST(OptionBinder, EmptyValuesGiveDefaults) {
  const DemoOptions o = DemoBinder().Parse({});
  EXPECT_EQ(o.block_size, 5);
  EXPECT_EQ(o.quality, 0.01);
  EXPECT_TRUE(o.refine);
  EXPECT_EQ(o.mode, "fast");
}

TEST(OptionBinder, ParsesEveryType) {
  const DemoOptions o = DemoBinder().Parse({{"block_size", "7"},
                                            {"quality", "0.25"},
                                            {"scale", "-1.5e3"},
                                            {"refine", "false"},
                                            {"mode", "slow x"}});
  EXPECT_EQ(o.block_size, 7);
  EXPECT_EQ(o.quality, 0.25);
  EXPECT_EQ(o.scale, -1500.0);
  EXPECT_FALSE(o.refine);
  EXPECT_EQ(o.mode, "slow x");
  // Later values for the same key win (a --set after the file).
  EXPECT_EQ(DemoBinder().Parse({{"block_size", "7"}, {"block_size", "9"}}).block_size, 9);
  for (const char* t : {"true", "True", "1", "yes"}) {
    EXPECT_TRUE(DemoBinder().Parse({{"refine", "false"}, {"refine", t}}).refine) << t;
  }
  for (const char* f : {"false", "False", "0", "no"}) {
    EXPECT_FALSE(DemoBinder().Parse({{"refine", f}}).refine) << f;
  }
}

TEST(OptionBinder, UnknownKeyNamesKeyAndListsKnownKeys) {
  const std::string m = ErrorOf([] { DemoBinder().Parse({{"blok_size", "5"}}); });
  EXPECT_TRUE(Contains(m, "option 'blok_size'"));
  EXPECT_TRUE(Contains(m, "unknown option"));
  EXPECT_TRUE(Contains(m, "known: block_size, quality, scale, refine, mode"));
  // A binder without fields says so.
  const std::string none = ErrorOf([] { OptionBinder<DemoOptions>().Parse({{"x", "1"}}); });
  EXPECT_TRUE(Contains(none, "known: none"));
}

TEST(OptionBinder, BadValueNamesKeyExpectationAndText) {
  EXPECT_TRUE(Contains(ErrorOf([] {
                         DemoBinder().Parse({{"block_size", "abc"}});
                       }),
                       "option 'block_size': expected an integer, got 'abc'"));
  EXPECT_TRUE(Contains(ErrorOf([] {
                         DemoBinder().Parse({{"block_size", "5.0"}});
                       }),
                       "expected an integer, got '5.0'"));
  EXPECT_TRUE(Contains(ErrorOf([] {
                         DemoBinder().Parse({{"quality", "0.1x"}});
                       }),
                       "option 'quality': expected a finite number, got '0.1x'"));
  EXPECT_TRUE(Contains(ErrorOf([] {
                         DemoBinder().Parse({{"refine", "maybe"}});
                       }),
                       "option 'refine': expected true or false, got 'maybe'"));
}

TEST(OptionBinder, RejectsNanAndInfinity) {
  for (const char* text : {"nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e999"}) {
    EXPECT_TRUE(Contains(ErrorOf([&] {
                           DemoBinder().Parse({{"scale", text}});
                         }),
                         "expected a finite number, got '" + std::string(text) + "'"))
        << text;
  }
}

TEST(OptionBinder, CheckFailureMessageIsPropagated) {
  EXPECT_EQ(ErrorOf([] {
              DemoBinder().Parse({{"block_size", "4"}});
            }),
            "option 'block_size': expected an odd integer >= 3, got 4");
  EXPECT_TRUE(Contains(ErrorOf([] {
                         DemoBinder().Parse({{"quality", "0"}});
                       }),
                       "'quality': must be in (0, 1]"));
}

// ---------------------------------------------------------------------------
// Strict parsers

TEST(ParseInt, AcceptsWholeIntegersOnly) {
  int v = 123;
  EXPECT_TRUE(ParseInt("42", &v));
  EXPECT_EQ(v, 42);
  EXPECT_TRUE(ParseInt("-7", &v));
  EXPECT_EQ(v, -7);
  EXPECT_TRUE(ParseInt("+8", &v));
  EXPECT_EQ(v, 8);
  EXPECT_TRUE(ParseInt("2147483647", &v));
  EXPECT_EQ(v, 2147483647);
  v = 99;
  for (const char* bad : {"", " 1", "1 ", "1x", "0x10", "1.0", "1e3", "abc", "+", "-", "+-3", "--3",
                          "2147483648", "-2147483649"}) {
    EXPECT_FALSE(ParseInt(bad, &v)) << "'" << bad << "'";
  }
  EXPECT_EQ(v, 99) << "a failed parse must not change the value";
}

TEST(ParseFiniteDouble, AcceptsWholeFiniteNumbersOnly) {
  double v = 0;
  EXPECT_TRUE(ParseFiniteDouble("0.5", &v));
  EXPECT_EQ(v, 0.5);
  EXPECT_TRUE(ParseFiniteDouble("-2e-3", &v));
  EXPECT_EQ(v, -2e-3);
  EXPECT_TRUE(ParseFiniteDouble("3", &v));
  EXPECT_EQ(v, 3.0);
  EXPECT_TRUE(ParseFiniteDouble("+1.25", &v));
  EXPECT_EQ(v, 1.25);
  v = 99;
  for (const char* bad :
       {"", " 1", "1 ", "1.5.2", "1,5", "abc", "nan", "inf", "-inf", "1e400", "0x1p3", "+-1"}) {
    EXPECT_FALSE(ParseFiniteDouble(bad, &v)) << "'" << bad << "'";
  }
  EXPECT_EQ(v, 99) << "a failed parse must not change the value";
}

TEST(ParseBool, RejectsOtherWords) {
  bool b = true;
  for (const char* bad : {"", "TRUE", "on", "2", " true", "y"}) {
    EXPECT_FALSE(ParseBool(bad, &b)) << "'" << bad << "'";
  }
}

// ---------------------------------------------------------------------------
// FormatDouble

TEST(FormatDouble, ShortestForms) {
  EXPECT_EQ(FormatDouble(70), "70");
  EXPECT_EQ(FormatDouble(0.01), "0.01");
  EXPECT_EQ(FormatDouble(0.1), "0.1");
  EXPECT_EQ(FormatDouble(-2.5), "-2.5");
  EXPECT_EQ(FormatDouble(0), "0");
  EXPECT_EQ(FormatDouble(3600), "3600");
  EXPECT_EQ(FormatDouble(123456789), "123456789");
  EXPECT_EQ(FormatDouble(1.0 / 3.0), "0.3333333333333333");  // 16 digits round-trip
  // Very small / large magnitudes do use an exponent.
  EXPECT_EQ(FormatDouble(1e-7), "1e-07");
  EXPECT_EQ(FormatDouble(1e20), "1e+20");
}

TEST(FormatDouble, RoundTripsExactly) {
  std::mt19937_64 rng(12345);
  std::uniform_real_distribution<double> mantissa(-10, 10);
  std::uniform_int_distribution<int> exponent(-30, 30);
  for (int i = 0; i < 2000; ++i) {
    const double x = mantissa(rng) * std::pow(10.0, exponent(rng));
    const std::string s = FormatDouble(x);
    double back = 0;
    ASSERT_TRUE(ParseFiniteDouble(s, &back)) << s;
    EXPECT_EQ(back, x) << s;  // bit-exact: the point of the function
    if (std::fabs(x) >= 1e-4 && std::fabs(x) < 1e15) {
      EXPECT_EQ(s.find('e'), std::string::npos) << s;
    }
  }
  for (double x : {std::numeric_limits<double>::max(), std::numeric_limits<double>::min(),
                   std::numeric_limits<double>::denorm_min(), 0.1 + 0.2}) {
    double back = 0;
    ASSERT_TRUE(ParseFiniteDouble(FormatDouble(x), &back)) << FormatDouble(x);
    EXPECT_EQ(back, x);
  }
}

// ---------------------------------------------------------------------------
// Atomic files

TEST(WriteFileAtomic, WritesContentCreatesParentsLeavesNoTemp) {
  TempDir dir;
  const fs::path target = dir.path() / "a" / "b" / "out.json";
  std::string contents = "{\"x\": 1}\n";
  contents.push_back('\0');  // binary-safe
  contents += "tail";
  WriteFileAtomic(target, contents);
  EXPECT_EQ(Slurp(target), contents);
  EXPECT_EQ(TempDir::List(target.parent_path()), std::vector<std::string>{"out.json"});
  // Overwriting replaces the whole file (shorter content, no leftovers).
  WriteFileAtomic(target, "new");
  EXPECT_EQ(Slurp(target), "new");
  EXPECT_EQ(ReadFile(target), "new");
  EXPECT_EQ(TempDir::List(target.parent_path()), std::vector<std::string>{"out.json"});
  // Empty content is a valid, empty file.
  WriteFileAtomic(dir.path() / "empty", "");
  EXPECT_TRUE(fs::exists(dir.path() / "empty"));
  EXPECT_EQ(fs::file_size(dir.path() / "empty"), 0u);
}

TEST(WriteFileAtomicWith, WriterGetsTempPathInSameDirectory) {
  TempDir dir;
  const fs::path target = dir.path() / "sub" / "data.c3d";
  fs::path seen;
  WriteFileAtomicWith(target, [&](const fs::path& tmp) {
    seen = tmp;
    EXPECT_EQ(tmp.parent_path(), target.parent_path());
    EXPECT_NE(tmp, target);
    EXPECT_FALSE(fs::exists(target)) << "target must not appear before the rename";
    std::ofstream(tmp, std::ios::binary) << "payload";
  });
  EXPECT_FALSE(seen.empty());
  EXPECT_FALSE(fs::exists(seen));
  EXPECT_EQ(Slurp(target), "payload");
  EXPECT_EQ(TempDir::List(target.parent_path()), std::vector<std::string>{"data.c3d"});
}

TEST(WriteFileAtomicWith, ThrowingWriterLeavesNothingNew) {
  TempDir dir;
  const fs::path fresh = dir.path() / "fresh.bin";
  EXPECT_THROW(WriteFileAtomicWith(fresh,
                                   [](const fs::path& tmp) {
                                     std::ofstream(tmp) << "half";
                                     throw Error("writer failed");
                                   }),
               Error);
  EXPECT_FALSE(fs::exists(fresh));
  EXPECT_TRUE(TempDir::List(dir.path()).empty());

  // An existing target survives a failed rewrite untouched.
  const fs::path existing = dir.path() / "keep.txt";
  WriteFileAtomic(existing, "original");
  EXPECT_THROW(WriteFileAtomicWith(existing,
                                   [](const fs::path& tmp) {
                                     std::ofstream(tmp) << "clobbered";
                                     throw std::runtime_error("boom");
                                   }),
               std::runtime_error);
  EXPECT_EQ(Slurp(existing), "original");
  EXPECT_EQ(TempDir::List(dir.path()), std::vector<std::string>{"keep.txt"});
}

TEST(WriteFileAtomic, UncreatableParentNamesThePath) {
  TempDir dir;
  const fs::path blocker = dir.path() / "plainfile";
  WriteFileAtomic(blocker, "x");
  const std::string m = ErrorOf([&] { WriteFileAtomic(blocker / "child.txt", "y"); });
  EXPECT_TRUE(Contains(m, blocker.string()));
}

TEST(ReadFile, MissingFileErrorNamesPath) {
  TempDir dir;
  const fs::path missing = dir.path() / "no-such-file.yaml";
  const std::string m = ErrorOf([&] { ReadFile(missing); });
  EXPECT_TRUE(Contains(m, missing.string()));
  EXPECT_TRUE(Contains(m, "cannot open"));
}

// ---------------------------------------------------------------------------
// Progress and errors

TEST(Progress, FormatLine) {
  EXPECT_EQ(Progress::FormatLine("corners", 12, 48, 4.0), "corners: 12/48 (25.0%) 3.0/s ETA 12.0s");
  EXPECT_EQ(Progress::FormatLine("corners", 48, 48, 16.0), "corners: 48/48 (100.0%) 3.0/s in 16.0s");
  EXPECT_EQ(Progress::FormatLine("x", 0, 10, 0.0), "x: 0/10 (0.0%) 0.0/s");
  EXPECT_EQ(Progress::FormatLine("x", 0, 0, 2.0), "x: 0/0 0.0/s in 2.0s");
  EXPECT_EQ(Progress::FormatLine("img", 1, 3, 0.5), "img: 1/3 (33.3%) 2.0/s ETA 1.0s");
}

TEST(Progress, QuietPrintsNothing) {
  ::testing::internal::CaptureStderr();
  {
    Progress p("quiet", 3, /*quiet=*/true, 0.0);
    p.Advance(3);
  }
  EXPECT_EQ(::testing::internal::GetCapturedStderr(), "");
  ::testing::internal::CaptureStderr();
  {
    Progress p("loud", 2, /*quiet=*/false, /*min_interval_s=*/1e9);
    p.Advance(2);
    p.Finish();
    p.Finish();  // once only
  }
  const std::string out = ::testing::internal::GetCapturedStderr();
  EXPECT_TRUE(Contains(out, "loud: 2/2 (100.0%)"));
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1);
}

TEST(Error, FormatAndCheck) {
  EXPECT_EQ(FormatError("cfg.yaml", "run.fps", "must be > 0"), "cfg.yaml: run.fps: must be > 0");
  EXPECT_EQ(FormatError("", "run.fps", "bad"), "run.fps: bad");
  EXPECT_EQ(FormatError("f", "", "bad"), "f: bad");
  EXPECT_EQ(ErrorOf([] { ThrowInputError("a.json", "codes[3]", "oops"); }), "a.json: codes[3]: oops");
  const int n = 4;
  const std::string m = ErrorOf([&] { SUITCAP_CHECK(n == 3) << "n is " << n; });
  EXPECT_TRUE(Contains(m, "n is 4"));
  EXPECT_TRUE(Contains(m, "n == 3"));
  EXPECT_NO_THROW({ SUITCAP_CHECK(n == 4) << "unused"; });
}

}  // namespace
}  // namespace suitcap
