// Helpers shared by the GoogleTest suites: string and error assertions and
// scratch directories. Only tests include this header (it pulls in
// <gtest/gtest.h>); no library or tool may depend on it.
//
// Inside namespace suitcap, `testing::` names this namespace: refer to
// GoogleTest as `::testing::`.
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <exception>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <random>
#include <string>
#include <system_error>
#include <vector>

#include "util/error.h"

namespace suitcap::testing {

// EXPECT_TRUE(Contains(text, part)) with both strings shown on failure.
inline ::testing::AssertionResult Contains(const std::string& text, const std::string& part) {
  if (text.find(part) != std::string::npos) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "'" << text << "' does not contain '" << part << "'";
}

// Expects `f` to throw suitcap::Error and returns its message. Any other
// exception, or none, is a test failure and gives "".
template <class F>
std::string ErrorOf(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "threw a non-suitcap exception: " << e.what();
    return "";
  }
  ADD_FAILURE() << "did not throw";
  return "";
}

// A fresh, empty directory under the system temp dir, unique to this process
// and call (suitcap-test-<name>-<pid>-<random>). The caller removes it, if at
// all.
// Removes every MakeTempDir directory when the test process exits.
class TempDirRegistry {
 public:
  static TempDirRegistry& Get() {
    static TempDirRegistry registry;
    return registry;
  }
  void Add(const std::filesystem::path& dir) {
    std::lock_guard<std::mutex> lock(mutex_);
    dirs_.push_back(dir);
  }
  ~TempDirRegistry() {
    std::error_code ec;
    for (const auto& d : dirs_) std::filesystem::remove_all(d, ec);
  }

 private:
  std::mutex mutex_;
  std::vector<std::filesystem::path> dirs_;
};

inline std::filesystem::path MakeTempDir(const std::string& name) {
  std::random_device rd;
  const auto dir = std::filesystem::temp_directory_path() /
                   ("suitcap-test-" + name + "-" + std::to_string(::getpid()) + "-" + std::to_string(rd()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  TempDirRegistry::Get().Add(dir);
  return dir;
}

// Fixture base: a fresh, empty directory per test
// (suitcap-test-<suite>-<test>-<pid> under the system temp dir), removed in
// TearDown. A subclass overriding SetUp / TearDown must call these.
class ScratchDirTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    // Parameterised suites and tests have '/' in their names.
    std::string leaf = std::string("suitcap-test-") + info->test_suite_name() + "-" + info->name() + "-" +
                       std::to_string(::getpid());
    std::replace(leaf.begin(), leaf.end(), '/', '_');
    dir_ = std::filesystem::temp_directory_path() / leaf;
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }

  const std::filesystem::path& dir() const { return dir_; }

  // Writes `text` to dir() / name and returns that path.
  std::filesystem::path WriteText(const std::string& name, const std::string& text) const {
    const std::filesystem::path p = dir_ / name;
    std::ofstream(p) << text;
    return p;
  }

 private:
  std::filesystem::path dir_;
};

}  // namespace suitcap::testing
