// Typed, validated plugin options.
//
// Every stage plugin has an `Options` struct whose fields are commented and a
// `bool Check(std::string* error) const` that explains a bad value (Ceres
// `Solver::Options::IsValid` style). An OptionBinder maps the struct's fields
// to the string key/value pairs that come from a YAML config block or
// `--set stage.key=value`, so that:
//   * the plugin can describe its options (name, type, default, help) without
//     running, for manifests and `suitcap-run --list-plugins`;
//   * unknown keys and unparsable values are rejected with the key's name;
//   * NaN and infinity are never accepted for a number.
#pragma once

#include <string>
#include <utility>
#include <variant>
#include <vector>

#include "util/error.h"

namespace suitcap {

enum class OptionType { kBool, kInt, kDouble, kString };

const char* OptionTypeName(OptionType type);

// Describes one option: what --list-plugins prints and manifests store.
struct OptionDesc {
  std::string name;
  OptionType type = OptionType::kString;
  std::string default_value;  // formatted as it would be written in YAML
  std::string help;
};

// Key/value pairs exactly as written in the config (values unparsed).
using OptionValues = std::vector<std::pair<std::string, std::string>>;

// Strict parsers: the whole string must be consumed. Return false on failure.
bool ParseBool(const std::string& text, bool* value);
bool ParseInt(const std::string& text, int* value);
bool ParseFiniteDouble(const std::string& text, double* value);
std::string FormatDouble(double value);

template <class Opts>
class OptionBinder {
 public:
  OptionBinder& Add(std::string name, bool Opts::*field, std::string help) {
    fields_.push_back({std::move(name), field, std::move(help)});
    return *this;
  }
  OptionBinder& Add(std::string name, int Opts::*field, std::string help) {
    fields_.push_back({std::move(name), field, std::move(help)});
    return *this;
  }
  OptionBinder& Add(std::string name, double Opts::*field, std::string help) {
    fields_.push_back({std::move(name), field, std::move(help)});
    return *this;
  }
  OptionBinder& Add(std::string name, std::string Opts::*field, std::string help) {
    fields_.push_back({std::move(name), field, std::move(help)});
    return *this;
  }

  // Name, type, default (from a default-constructed Opts) and help per field.
  std::vector<OptionDesc> Describe() const {
    const Opts defaults{};
    std::vector<OptionDesc> out;
    for (const Field& f : fields_) {
      OptionDesc d;
      d.name = f.name;
      d.help = f.help;
      std::visit(
          [&](auto member) {
            using T = std::remove_cvref_t<decltype(defaults.*member)>;
            const T& v = defaults.*member;
            if constexpr (std::is_same_v<T, bool>) {
              d.type = OptionType::kBool;
              d.default_value = v ? "true" : "false";
            } else if constexpr (std::is_same_v<T, int>) {
              d.type = OptionType::kInt;
              d.default_value = std::to_string(v);
            } else if constexpr (std::is_same_v<T, double>) {
              d.type = OptionType::kDouble;
              d.default_value = FormatDouble(v);
            } else {
              d.type = OptionType::kString;
              d.default_value = v;
            }
          },
          f.member);
      out.push_back(std::move(d));
    }
    return out;
  }

  // Starts from the defaults, applies `values`, then runs Opts::Check().
  // Throws Error "option 'key': ..." for an unknown key, a value of the wrong
  // type, or a value Check() rejects.
  Opts Parse(const OptionValues& values) const {
    Opts opts{};
    for (const auto& [key, text] : values) {
      const Field* field = Find(key);
      if (field == nullptr) {
        std::string known;
        for (const Field& f : fields_) known += (known.empty() ? "" : ", ") + f.name;
        throw Error("option '" + key + "': unknown option (known: " + (known.empty() ? "none" : known) + ")");
      }
      std::visit(
          [&](auto member) {
            using T = std::remove_cvref_t<decltype(opts.*member)>;
            T& v = opts.*member;
            bool ok = true;
            const char* expected = "";
            if constexpr (std::is_same_v<T, bool>) {
              ok = ParseBool(text, &v);
              expected = "true or false";
            } else if constexpr (std::is_same_v<T, int>) {
              ok = ParseInt(text, &v);
              expected = "an integer";
            } else if constexpr (std::is_same_v<T, double>) {
              ok = ParseFiniteDouble(text, &v);
              expected = "a finite number";
            } else {
              v = text;
            }
            if (!ok) {
              throw Error("option '" + key + "': expected " + expected + ", got '" + text + "'");
            }
          },
          field->member);
    }
    std::string error;
    if (!opts.Check(&error)) throw Error("option " + error);
    return opts;
  }

 private:
  struct Field {
    std::string name;
    std::variant<bool Opts::*, int Opts::*, double Opts::*, std::string Opts::*> member;
    std::string help;
  };
  const Field* Find(const std::string& key) const {
    for (const Field& f : fields_)
      if (f.name == key) return &f;
    return nullptr;
  }
  std::vector<Field> fields_;
};

}  // namespace suitcap
