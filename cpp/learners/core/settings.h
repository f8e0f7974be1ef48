// Settings declared once. A config is an X-macro list of fields,
//   X(type, name, default, "one-line doc", spec)
// from which come the struct (CRITIQ_DECLARE_FIELD), the table here (CRITIQ_FIELD_ENTRY) and
// from the table the flags and their help (apps/cli.h), JSON in and out, and validation. A
// field's flag is --name with '_' -> '-' unless its spec names another; choices are enums
// whose strings live in their EnumNames table only.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "core/enum_names.h"

namespace critiq {

constexpr double kInf = std::numeric_limits<double>::infinity();

// What a field accepts and how its flag is spelt. Numbers (and each element of a list) must lie
// in the range; floats must be finite unless allow_inf.
struct Spec {
  double lo = -kInf, hi = kInf;
  bool lo_open = false, hi_open = false;
  bool allow_inf = false;       // +inf is a value (JSON null), e.g. "no clip"
  bool nonempty = false;        // lists
  std::string flag;             // the flag's name without "--" when not the field's
  std::string negation;         // bools: the flag that sets false (default "no-<flag>")
  const std::vector<std::string>& (*choices)() = nullptr;  // strings: one of these
  bool hidden = false;          // test hooks: not in --help
  bool or_recommended = false;  // -1 too, outside the range: "the method's recommended"

  Spec& Flag(std::string f) { flag = std::move(f); return *this; }
  Spec& Negation(std::string f) { negation = std::move(f); return *this; }
  Spec& AllowInf() { allow_inf = true; return *this; }
  Spec& NonEmpty() { nonempty = true; return *this; }
  Spec& Choices(const std::vector<std::string>& (*f)()) { choices = f; return *this; }
  Spec& Hidden() { hidden = true; return *this; }
  Spec& OrRecommended() { or_recommended = true; return *this; }
};
inline Spec Any() { return {}; }
inline Spec AtLeast(double lo) { Spec s; s.lo = lo; return s; }
inline Spec Above(double lo) { Spec s; s.lo = lo; s.lo_open = true; return s; }
inline Spec In(double lo, double hi) { Spec s; s.lo = lo; s.hi = hi; return s; }
inline Spec InOpen(double lo, double hi) { Spec s = In(lo, hi); s.lo_open = s.hi_open = true; return s; }
inline Spec InLeftOpen(double lo, double hi) { Spec s = In(lo, hi); s.lo_open = true; return s; }
inline Spec OneOf(const std::vector<std::string>& (*f)()) { return Any().Choices(f); }

namespace settings_detail {

inline std::string Num(double v) {
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.10g", v);
  return buf;
}

// "must be in 1..256" / "must be >= 1" / "must be in (0, 1]"; empty when unbounded.
template <typename T>
std::string RangeText(const Spec& s) {
  const bool has_lo = std::isfinite(s.lo), has_hi = std::isfinite(s.hi);
  if (!has_lo && !has_hi) return "";
  if (std::is_integral<T>::value) {
    if (has_lo && has_hi) return "must be in " + Num(s.lo) + ".." + Num(s.hi);
    return has_lo ? "must be >= " + Num(s.lo) : "must be <= " + Num(s.hi);
  }
  if (has_lo && has_hi) {
    return std::string("must be in ") + (s.lo_open ? "(" : "[") + Num(s.lo) + ", " + Num(s.hi) +
           (s.hi_open ? ")" : "]");
  }
  if (has_lo) return std::string("must be ") + (s.lo_open ? "> " : ">= ") + Num(s.lo);
  return std::string("must be ") + (s.hi_open ? "< " : "<= ") + Num(s.hi);
}

// The shortest text that reads back to the same value in T (0.3f shows as 0.3, not as the
// 0.3000000119 of its double), in plain notation below 10^7 (floats) or 10^10 (doubles).
template <typename T>
std::string ShortestFloat(T v) {
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  const bool is_float = std::is_same<T, float>::value;
  char buf[40];
  for (int digits = is_float ? 7 : 10; digits <= 17; ++digits) {
    std::snprintf(buf, sizeof(buf), "%.*g", digits, static_cast<double>(v));
    if (static_cast<T>(is_float ? std::strtof(buf, nullptr) : std::strtod(buf, nullptr)) == v) break;
  }
  return buf;
}

template <typename T>
std::string ShowNumber(T v) {
  if constexpr (std::is_floating_point<T>::value) return ShortestFloat(v);
  return std::is_unsigned<T>::value ? std::to_string(static_cast<uint64_t>(v))
                                    : std::to_string(static_cast<long long>(v));
}

template <typename T>
void CheckNumber(T v, const Spec& s, const std::string& name) {
  const double d = static_cast<double>(v);
  bool ok = !std::isnan(d) && (s.lo_open ? d > s.lo : d >= s.lo) && (s.hi_open ? d < s.hi : d <= s.hi);
  if (std::is_floating_point<T>::value && std::isinf(d) && !(s.allow_inf && d > 0)) ok = false;
  if (ok || (s.or_recommended && d == -1.0)) return;
  std::string range = RangeText<T>(s);
  if (range.empty()) range = s.allow_inf ? "must be a number (or +inf)" : "must be finite";
  else if (std::is_floating_point<T>::value && !s.allow_inf) range += " and finite";
  if (s.or_recommended) range += ", or -1 (the method's recommended)";
  throw std::invalid_argument(name + " " + range + ", got " + ShowNumber(v));
}

template <typename E, typename = void>
struct IsNamedEnum : std::false_type {};
template <typename E>
struct IsNamedEnum<E, std::void_t<decltype(EnumNames<E>::Get())>> : std::true_type {};

// How one type is read from a flag, shown, stored in JSON and checked.
template <typename T, typename = void>
struct Codec;

template <typename T>
struct Codec<T, std::enable_if_t<std::is_arithmetic<T>::value && !std::is_same<T, bool>::value>> {
  static T Parse(const std::string& text, const std::string& flag) {
    const char* kind = std::is_integral<T>::value ? "an integer" : "a number";
    try {
      size_t used = 0;
      T v;
      if (std::is_floating_point<T>::value) {
        v = static_cast<T>(std::stod(text, &used));
      } else if (std::is_unsigned<T>::value) {
        if (!text.empty() && text[0] == '-') throw std::invalid_argument("negative");
        v = static_cast<T>(std::stoull(text, &used));
      } else {
        const long long ll = std::stoll(text, &used);
        if (ll < static_cast<long long>(std::numeric_limits<T>::min()) ||
            ll > static_cast<long long>(std::numeric_limits<T>::max())) {
          throw std::out_of_range("range");
        }
        v = static_cast<T>(ll);
      }
      if (used != text.size()) throw std::invalid_argument("trailing");
      return v;
    } catch (const std::logic_error&) {
      throw std::invalid_argument(flag + ": '" + text + "' is not " + kind);
    }
  }
  static std::string Show(T v) { return ShowNumber(v); }
  static std::string TypeName() { return std::is_integral<T>::value ? "INT" : "FLOAT"; }
  static nlohmann::json ToJson(T v) {
    if (std::is_floating_point<T>::value && std::isinf(static_cast<double>(v))) return nullptr;
    return v;
  }
  static T FromJson(const nlohmann::json& j, const std::string&) {
    if (std::is_floating_point<T>::value && j.is_null()) return std::numeric_limits<T>::infinity();
    if (std::is_integral<T>::value && !j.is_number_integer()) throw std::invalid_argument("not an integer");
    if (!j.is_number()) throw std::invalid_argument("not a number");
    return j.get<T>();
  }
  static void Check(T v, const Spec& s, const std::string& name) { CheckNumber(v, s, name); }
};

template <>
struct Codec<bool> {
  static bool Parse(const std::string& text, const std::string& flag) {
    if (text == "true" || text == "1") return true;
    if (text == "false" || text == "0") return false;
    throw std::invalid_argument(flag + ": '" + text + "' is not true or false");
  }
  static std::string Show(bool v) { return v ? "on" : "off"; }
  static std::string TypeName() { return ""; }
  static nlohmann::json ToJson(bool v) { return v; }
  static bool FromJson(const nlohmann::json& j, const std::string&) {
    if (!j.is_boolean()) throw std::invalid_argument("not true or false");
    return j.get<bool>();
  }
  static void Check(bool, const Spec&, const std::string&) {}
};

template <>
struct Codec<std::string> {
  static std::string Parse(const std::string& text, const std::string&) { return text; }
  static std::string Show(const std::string& v) { return v.empty() ? "\"\"" : v; }
  static std::string TypeName() { return "TEXT"; }
  static nlohmann::json ToJson(const std::string& v) { return v; }
  static std::string FromJson(const nlohmann::json& j, const std::string&) {
    if (!j.is_string()) throw std::invalid_argument("not a string");
    return j.get<std::string>();
  }
  static void Check(const std::string& v, const Spec& s, const std::string& name) {
    if (!s.choices) return;
    std::string all;
    for (const auto& c : s.choices()) {
      if (c == v) return;
      all += (all.empty() ? "" : ", ") + c;
    }
    throw std::invalid_argument("unknown " + name + " '" + v + "' (expected " + all + ")");
  }
};

template <typename E>
struct Codec<E, std::enable_if_t<IsNamedEnum<E>::value>> {
  static E Parse(const std::string& text, const std::string& what) { return ParseEnum<E>(text, what); }
  static std::string Show(E v) { return NameOf(v); }
  static std::string TypeName() {
    std::string names = EnumChoices<E>();
    names.erase(std::remove(names.begin(), names.end(), ' '), names.end());
    return "{" + names + "}";
  }
  static nlohmann::json ToJson(E v) { return NameOf(v); }
  static E FromJson(const nlohmann::json& j, const std::string& what) {
    if (!j.is_string()) throw std::invalid_argument("not a string");
    return ParseEnum<E>(j.get<std::string>(), what);
  }
  static void Check(E, const Spec&, const std::string&) {}
};

template <typename T>
struct Codec<std::vector<T>> {
  static std::vector<T> Parse(const std::string& text, const std::string& flag) {
    std::vector<T> v;
    size_t start = 0;
    while (start <= text.size()) {
      const size_t comma = text.find(',', start);
      const size_t end = comma == std::string::npos ? text.size() : comma;
      v.push_back(Codec<T>::Parse(text.substr(start, end - start), flag));
      if (comma == std::string::npos) break;
      start = comma + 1;
    }
    return v;
  }
  static std::string TypeName() { return Codec<T>::TypeName() + ",..."; }
  static std::string Show(const std::vector<T>& v) {
    std::string s;
    for (const T& x : v) s += (s.empty() ? "" : ",") + Codec<T>::Show(x);
    return s;
  }
  static nlohmann::json ToJson(const std::vector<T>& v) {
    nlohmann::json j = nlohmann::json::array();
    for (const T& x : v) j.push_back(Codec<T>::ToJson(x));
    return j;
  }
  static std::vector<T> FromJson(const nlohmann::json& j, const std::string& what) {
    if (!j.is_array()) throw std::invalid_argument("not a list");
    std::vector<T> v;
    for (const auto& x : j) v.push_back(Codec<T>::FromJson(x, what));
    return v;
  }
  static void Check(const std::vector<T>& v, const Spec& s, const std::string& name) {
    if (s.nonempty && v.empty()) throw std::invalid_argument(name + " needs at least one entry");
    for (const T& x : v) Codec<T>::Check(x, s, name + " entries");
  }
};

}  // namespace settings_detail

// One setting of config C, type-erased.
template <typename C>
struct Field {
  std::string name;   // JSON key
  std::string group;  // JSON object it sits in ("" = top level), e.g. "sac"
  std::string doc;
  Spec spec;
  bool is_bool = false;
  std::string choices;    // enums: "a, b"
  std::string type_name;  // what --help shows for its value: INT, FLOAT, TEXT, {a,b}, INT,...
  std::function<void(C&, const std::string& text, const std::string& flag)> parse;
  std::function<void(C&, bool)> set_bool;
  std::function<std::string(const C&)> show;
  std::function<nlohmann::json(const C&)> to_json;
  std::function<void(C&, const nlohmann::json&)> from_json;
  std::function<void(const C&)> check;

  std::string flag() const {
    std::string f = spec.flag.empty() ? name : spec.flag;
    for (char& ch : f) ch = ch == '_' ? '-' : ch;
    return "--" + f;
  }
  std::string negation() const { return spec.negation.empty() ? "--no-" + flag().substr(2) : "--" + spec.negation; }
};

template <typename C>
using FieldTable = std::vector<Field<C>>;

template <typename C, typename T>
Field<C> MakeField(const char* name, T C::*member, const char* doc, Spec spec) {
  using Codec = settings_detail::Codec<T>;
  Field<C> f;
  f.name = name;
  f.doc = doc;
  f.spec = std::move(spec);
  f.is_bool = std::is_same<T, bool>::value;
  if constexpr (settings_detail::IsNamedEnum<T>::value) f.choices = EnumChoices<T>();
  f.type_name = Codec::TypeName();
  if (f.spec.choices) {
    std::string names;
    for (const std::string& c : f.spec.choices()) names += (names.empty() ? "" : ",") + c;
    f.type_name = "{" + names + "}";
  }
  const std::string n = name;
  f.parse = [member, n](C& c, const std::string& text, const std::string& flag) {
    // Enums name the setting ("unknown method 'x'"), numbers the flag ("--steps: 'x' is not").
    c.*member = Codec::Parse(text, settings_detail::IsNamedEnum<T>::value ? n : flag);
  };
  f.set_bool = [member](C& c, bool v) {
    if constexpr (std::is_same<T, bool>::value) {
      c.*member = v;
    } else {
      (void)member, (void)c, (void)v;
    }
  };
  f.show = [member](const C& c) { return Codec::Show(c.*member); };
  f.to_json = [member](const C& c) { return Codec::ToJson(c.*member); };
  f.from_json = [member, n](C& c, const nlohmann::json& j) { c.*member = Codec::FromJson(j, n); };
  const Spec s = f.spec;
  f.check = [member, s, n](const C& c) { Codec::Check(c.*member, s, n); };
  return f;
}

// The fields of a nested config S (C::*sub), stored in JSON under `group`.
template <typename C, typename S>
FieldTable<C> Nest(const char* group, S C::*sub, const FieldTable<S>& fields) {
  FieldTable<C> out;
  for (const Field<S>& g : fields) {
    Field<C> f;
    f.name = g.name;
    f.group = group;
    f.doc = g.doc;
    f.spec = g.spec;
    f.is_bool = g.is_bool;
    f.choices = g.choices;
    f.type_name = g.type_name;
    f.parse = [g, sub](C& c, const std::string& t, const std::string& flag) { g.parse(c.*sub, t, flag); };
    f.set_bool = [g, sub](C& c, bool v) { g.set_bool(c.*sub, v); };
    f.show = [g, sub](const C& c) { return g.show(c.*sub); };
    f.to_json = [g, sub](const C& c) { return g.to_json(c.*sub); };
    f.from_json = [g, sub](C& c, const nlohmann::json& j) { g.from_json(c.*sub, j); };
    f.check = [g, sub](const C& c) { g.check(c.*sub); };
    out.push_back(std::move(f));
  }
  return out;
}

// The struct's members, from the X-macro list.
#define CRITIQ_DECLARE_FIELD(type, name, def, doc, spec) type name = def;
// The table's entries; `Config` must name the struct where the list is expanded.
#define CRITIQ_FIELD_ENTRY(type, name, def, doc, spec) MakeField(#name, &Config::name, doc, spec),

template <typename C>
nlohmann::json FieldsToJson(const FieldTable<C>& fields, const C& c, int version) {
  nlohmann::json j = nlohmann::json::object();
  j["version"] = version;
  for (const Field<C>& f : fields) {
    if (f.group.empty()) {
      j[f.name] = f.to_json(c);
    } else {
      j[f.group][f.name] = f.to_json(c);
    }
  }
  return j;
}

// Every field must be present (migrate older versions first); unknown keys are refused.
template <typename C>
C FieldsFromJson(const FieldTable<C>& fields, const nlohmann::json& j, const std::string& what) {
  auto fail = [&](const std::string& problem) { throw std::invalid_argument(what + ": " + problem); };
  if (!j.is_object()) fail("not a JSON object");
  C c;
  std::set<std::string> keys = {"version"}, groups;  // keys: "name" or "group.name"
  for (const Field<C>& f : fields) {
    const nlohmann::json* obj = &j;
    if (!f.group.empty()) {
      if (!j.contains(f.group) || !j.at(f.group).is_object()) fail("missing object '" + f.group + "'");
      obj = &j.at(f.group);
      groups.insert(f.group);
    }
    const std::string key = (f.group.empty() ? "" : f.group + ".") + f.name;
    keys.insert(key);
    if (!obj->contains(f.name)) fail("missing setting '" + key + "'");
    try {
      f.from_json(c, obj->at(f.name));
    } catch (const std::exception& e) {
      fail("setting '" + key + "': " + e.what());
    }
  }
  for (const auto& item : j.items()) {
    if (groups.count(item.key())) {
      for (const auto& sub : item.value().items()) {
        if (!keys.count(item.key() + "." + sub.key())) fail("unknown setting '" + item.key() + "." + sub.key() + "'");
      }
    } else if (!keys.count(item.key())) {
      fail("unknown setting '" + item.key() + "'");
    }
  }
  return c;
}

// Each field's own range and choices; throws std::invalid_argument naming the field.
template <typename C>
void CheckFields(const FieldTable<C>& fields, const C& c) {
  for (const Field<C>& f : fields) f.check(c);
}

// A named set of settings applied before the flags (flags override it).
template <typename C>
struct Preset {
  const char* name;
  const char* doc;
  void (*apply)(C&);
};

// Applies the preset called `name`; throws std::invalid_argument naming it and the known ones.
template <typename C>
void ApplyNamedPreset(const std::vector<Preset<C>>& presets, const std::string& name, C* c) {
  std::string known;
  for (const auto& p : presets) {
    if (name == p.name) return p.apply(*c);
    known += (known.empty() ? "" : ", ") + std::string(p.name);
  }
  throw std::invalid_argument("unknown preset '" + name + "' (expected " + known + ")");
}

}  // namespace critiq
