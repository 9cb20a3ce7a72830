#pragma once
// A small command-line parser for the `waymark` subcommands: each command
// declares its flags and options, then reads them back by name. Bad usage
// throws UsageError, which main() turns into exit code 2.
#include <limits>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace waymark::cli {

class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class ArgParser {
 public:
  ArgParser(std::string command, std::string synopsis);

  // --name (no value).
  ArgParser& flag(const std::string& name, const std::string& help);
  // --name VALUE or --name=VALUE; `fallback` is used when absent.
  ArgParser& option(const std::string& name, const std::string& help,
                    std::optional<std::string> fallback = std::nullopt);
  // --name NUMBER, refused at parse time (a UsageError naming the flag and
  // the range) unless a finite number within [min, max]. Every numeric
  // option is declared this way, so no value can make the work explode.
  ArgParser& number(const std::string& name, const std::string& help,
                    std::optional<std::string> fallback, double min, double max);
  // --name INTEGER within [min, max].
  ArgParser& integer(const std::string& name, const std::string& help,
                     std::optional<std::string> fallback, long min, long max);
  // --name VALUE, one of `choices`.
  ArgParser& choice(const std::string& name, const std::string& help,
                    std::optional<std::string> fallback, std::vector<std::string> choices);
  // Positional arguments are checked against [min, max].
  ArgParser& positionals(std::size_t min, std::size_t max, const std::string& names);

  // Parses args (without the program and command names). Throws UsageError.
  void parse(const std::vector<std::string>& args);

  bool has(const std::string& name) const;
  std::optional<std::string> get(const std::string& name) const;
  std::string require(const std::string& name) const;
  double get_double(const std::string& name, double fallback) const;
  long get_int(const std::string& name, long fallback) const;
  const std::vector<std::string>& positional() const { return positional_; }

  bool help_requested() const { return help_; }
  std::string usage() const;

 private:
  enum class Kind { kFlag, kText, kNumber, kInteger, kChoice };
  struct Spec {
    Kind kind = Kind::kText;
    std::string help;
    std::optional<std::string> fallback;
    double min = 0.0;
    double max = 0.0;
    std::vector<std::string> choices;
  };

  ArgParser& add(const std::string& name, Spec spec);
  void check_value(const std::string& name, const Spec& spec, const std::string& value) const;
  static std::string describe(const Spec& spec);

  std::string command_;
  std::string synopsis_;
  std::string positional_names_;
  std::size_t min_positional_ = 0;
  std::size_t max_positional_ = 0;
  std::map<std::string, Spec> specs_;
  std::vector<std::string> spec_order_;
  std::map<std::string, std::string> values_;
  std::vector<std::string> positional_;
  bool help_ = false;
};

}  // namespace waymark::cli
