#pragma once
// One way to spell an enum in text: a constexpr table of {value, name} pairs
// beside the enum's user, read both ways. A value may appear more than once
// (aliases accepted on input); to_name gives its first name.
//
//   constexpr EnumNames<Mode, 3> kModeNames{{{Mode::kA, "a"}, {Mode::kB, "b"}, {Mode::kB, "bee"}}};
//   kModeNames.to_name(Mode::kB)       -> "b"
//   kModeNames.from_name("bee")        -> Mode::kB
//   kModeNames.list(", ", " or ")      -> "a, b or bee"
#include <array>
#include <cstddef>
#include <optional>
#include <string>
#include <string_view>

namespace waymark {

template <typename Enum>
struct EnumName {
  Enum value;
  std::string_view name;
};

template <typename Enum, std::size_t N>
struct EnumNames {
  std::array<EnumName<Enum>, N> entries;

  // The first name of `value`, or `fallback` when the table lacks it.
  constexpr std::string_view to_name(Enum value, std::string_view fallback = "unknown") const {
    for (const EnumName<Enum>& e : entries)
      if (e.value == value) return e.name;
    return fallback;
  }

  constexpr std::optional<Enum> from_name(std::string_view name) const {
    for (const EnumName<Enum>& e : entries)
      if (e.name == name) return e.value;
    return std::nullopt;
  }

  // The names for a message: "a, b or c" with (", ", " or ").
  std::string list(std::string_view separator, std::string_view last_separator) const {
    std::string text;
    for (std::size_t i = 0; i < N; ++i) {
      if (i > 0) text += i + 1 == N ? last_separator : separator;
      text += entries[i].name;
    }
    return text;
  }
};

}  // namespace waymark
