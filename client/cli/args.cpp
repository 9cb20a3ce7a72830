#include "args.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <sstream>

namespace waymark::cli {

ArgParser::ArgParser(std::string command, std::string synopsis)
    : command_(std::move(command)), synopsis_(std::move(synopsis)) {}

namespace {

std::optional<double> parse_number(const std::string& text) {
  if (text.empty()) return std::nullopt;
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(text.c_str(), &end);
  if (*end != '\0' || errno != 0 || !std::isfinite(v)) return std::nullopt;
  return v;
}

std::optional<long> parse_integer(const std::string& text) {
  if (text.empty()) return std::nullopt;
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(text.c_str(), &end, 10);
  if (*end != '\0' || errno != 0) return std::nullopt;
  return v;
}

// Shortest text that reads back as `v` (ranges in help and messages).
std::string shown(double v) {
  std::ostringstream out;
  out << v;
  return out.str();
}

std::string joined(const std::vector<std::string>& items) {
  std::string out;
  for (const std::string& item : items) out += (out.empty() ? "" : ", ") + item;
  return out;
}

}  // namespace

ArgParser& ArgParser::add(const std::string& name, Spec spec) {
  if (specs_.count(name) == 0) spec_order_.push_back(name);
  specs_[name] = std::move(spec);
  return *this;
}

ArgParser& ArgParser::flag(const std::string& name, const std::string& help) {
  return add(name, Spec{Kind::kFlag, help, std::nullopt});
}

ArgParser& ArgParser::option(const std::string& name, const std::string& help,
                             std::optional<std::string> fallback) {
  return add(name, Spec{Kind::kText, help, std::move(fallback)});
}

ArgParser& ArgParser::number(const std::string& name, const std::string& help,
                             std::optional<std::string> fallback, double min, double max) {
  return add(name, Spec{Kind::kNumber, help, std::move(fallback), min, max});
}

ArgParser& ArgParser::integer(const std::string& name, const std::string& help,
                              std::optional<std::string> fallback, long min, long max) {
  return add(name, Spec{Kind::kInteger, help, std::move(fallback), static_cast<double>(min),
                        static_cast<double>(max)});
}

ArgParser& ArgParser::choice(const std::string& name, const std::string& help,
                             std::optional<std::string> fallback,
                             std::vector<std::string> choices) {
  Spec spec{Kind::kChoice, help, std::move(fallback)};
  spec.choices = std::move(choices);
  return add(name, std::move(spec));
}

std::string ArgParser::describe(const Spec& spec) {
  switch (spec.kind) {
    case Kind::kNumber:
      return "a number from " + shown(spec.min) + " to " + shown(spec.max);
    case Kind::kInteger:
      return "an integer from " + shown(spec.min) + " to " + shown(spec.max);
    case Kind::kChoice:
      return "one of " + joined(spec.choices);
    default:
      return "a value";
  }
}

void ArgParser::check_value(const std::string& name, const Spec& spec,
                            const std::string& value) const {
  bool ok = true;
  if (spec.kind == Kind::kNumber) {
    const auto v = parse_number(value);
    ok = v && *v >= spec.min && *v <= spec.max;
  } else if (spec.kind == Kind::kInteger) {
    const auto v = parse_integer(value);
    ok = v && static_cast<double>(*v) >= spec.min && static_cast<double>(*v) <= spec.max;
  } else if (spec.kind == Kind::kChoice) {
    ok = std::find(spec.choices.begin(), spec.choices.end(), value) != spec.choices.end();
  }
  if (!ok) throw UsageError("--" + name + " expects " + describe(spec) + ", got '" + value + "'");
}

ArgParser& ArgParser::positionals(std::size_t min, std::size_t max, const std::string& names) {
  min_positional_ = min;
  max_positional_ = max;
  positional_names_ = names;
  return *this;
}

void ArgParser::parse(const std::vector<std::string>& args) {
  bool only_positional = false;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (only_positional || arg.size() < 2 || arg.rfind("--", 0) != 0) {
      if (arg == "-h" && !only_positional) {
        help_ = true;
        continue;
      }
      positional_.push_back(arg);
      continue;
    }
    if (arg == "--") {
      only_positional = true;
      continue;
    }
    std::string name = arg.substr(2);
    std::optional<std::string> inline_value;
    if (const auto eq = name.find('='); eq != std::string::npos) {
      inline_value = name.substr(eq + 1);
      name = name.substr(0, eq);
    }
    if (name == "help") {
      help_ = true;
      continue;
    }
    const auto spec = specs_.find(name);
    if (spec == specs_.end()) throw UsageError("unknown option --" + name);
    if (spec->second.kind == Kind::kFlag) {
      if (inline_value) throw UsageError("--" + name + " takes no value");
      values_[name] = "1";
      continue;
    }
    if (inline_value) {
      values_[name] = *inline_value;
    } else if (i + 1 < args.size()) {
      values_[name] = args[++i];
    } else {
      throw UsageError("--" + name + " needs a value");
    }
  }
  if (help_) return;
  for (const auto& [name, value] : values_) check_value(name, specs_.at(name), value);
  if (positional_.size() < min_positional_) {
    throw UsageError("missing argument: expected " + positional_names_);
  }
  if (positional_.size() > max_positional_) {
    throw UsageError("too many arguments: unexpected '" + positional_[max_positional_] + "'");
  }
}

bool ArgParser::has(const std::string& name) const {
  return values_.count(name) != 0;
}

std::optional<std::string> ArgParser::get(const std::string& name) const {
  if (const auto it = values_.find(name); it != values_.end()) return it->second;
  if (const auto spec = specs_.find(name); spec != specs_.end()) return spec->second.fallback;
  return std::nullopt;
}

std::string ArgParser::require(const std::string& name) const {
  const auto value = get(name);
  if (!value) throw UsageError("missing required option --" + name);
  return *value;
}

double ArgParser::get_double(const std::string& name, double fallback) const {
  const auto value = get(name);
  if (!value) return fallback;
  if (specs_.at(name).kind != Kind::kNumber && specs_.at(name).kind != Kind::kInteger) {
    throw std::logic_error("--" + name + " is read as a number but not declared as one");
  }
  const auto v = parse_number(*value);
  if (!v) throw UsageError("--" + name + " expects a number, got '" + *value + "'");
  return *v;
}

long ArgParser::get_int(const std::string& name, long fallback) const {
  const auto value = get(name);
  if (!value) return fallback;
  if (specs_.at(name).kind != Kind::kInteger) {
    throw std::logic_error("--" + name + " is read as an integer but not declared as one");
  }
  const auto v = parse_integer(*value);
  if (!v) throw UsageError("--" + name + " expects an integer, got '" + *value + "'");
  return *v;
}

std::string ArgParser::usage() const {
  std::ostringstream out;
  out << "usage: waymark " << command_ << " " << synopsis_ << "\n";
  for (const std::string& name : spec_order_) {
    const Spec& spec = specs_.at(name);
    out << "  --" << name << (spec.kind == Kind::kFlag ? "" : " VALUE") << "\n      " << spec.help;
    if (spec.kind != Kind::kFlag && spec.kind != Kind::kText) out << "; " << describe(spec);
    if (spec.fallback) out << " (default: " << *spec.fallback << ")";
    out << "\n";
  }
  return out.str();
}

}  // namespace waymark::cli
