// The names of an enum's values: the only place a choice's strings live. Specialise with
// CRITIQ_ENUM_NAMES(Type, {Type::kA, "a"}, ...) in the header that declares the enum.
#pragma once

#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace critiq {

template <typename E>
struct EnumNames;  // static const std::vector<std::pair<E, const char*>>& Get();

#define CRITIQ_ENUM_NAMES(E, ...)                                              \
  template <>                                                                  \
  struct EnumNames<E> {                                                        \
    static const std::vector<std::pair<E, const char*>>& Get() {               \
      static const std::vector<std::pair<E, const char*>> kNames = {__VA_ARGS__}; \
      return kNames;                                                           \
    }                                                                          \
  }

template <typename E>
const char* NameOf(E e) {
  for (const auto& [value, name] : EnumNames<E>::Get()) {
    if (value == e) return name;
  }
  return "?";
}

// "a, b, c"
template <typename E>
std::string EnumChoices() {
  std::string s;
  for (const auto& [value, name] : EnumNames<E>::Get()) s += (s.empty() ? "" : ", ") + std::string(name);
  return s;
}

// Throws std::invalid_argument "unknown <what> 'x' (expected a, b)".
template <typename E>
E ParseEnum(const std::string& text, const std::string& what) {
  for (const auto& [value, name] : EnumNames<E>::Get()) {
    if (text == name) return value;
  }
  throw std::invalid_argument("unknown " + what + " '" + text + "' (expected " + EnumChoices<E>() + ")");
}

}  // namespace critiq
