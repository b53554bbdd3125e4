#pragma once
// Field reflection for options structs.
//
// Every options struct that appears in the YAML configuration has a member template
//
//   template <class V> void visit_fields(V& v) {
//     v.field("pitch_m", pitch_m, "Segment pitch, flat to flat, on M1 [m].");
//     v.section("noise", noise, "Detector and photon noise.");   // nested options struct
//   }
//
// (and a const overload, usually written once as a static template taking Self&). The io
// module walks these to read YAML (reporting unknown keys and wrong types), to print the
// fully resolved configuration, to hash the normalised configuration and to generate the
// configuration reference. Field types: bool, int, double, std::string, std::vector<int>,
// std::vector<double>, std::vector<std::string>, and enum classes that have
// `std::string_view to_string(E)` and `bool parse(std::string_view, E&)` found by ADL plus
// `std::vector<std::string_view> enum_names(E)` (the allowed spellings).
//
// Defaults are the in-class initialisers and equal the baseline of DESIGN.md section 2.
#include <string>
#include <string_view>
#include <vector>

namespace srtc {

/// Helper for enum round trips: a table of (value, name) pairs.
template <class E>
struct EnumName {
  E value;
  std::string_view name;
};

template <class E, std::size_t N>
std::string_view enum_to_string(E value, const EnumName<E> (&table)[N]) {
  for (const auto& e : table)
    if (e.value == value) return e.name;
  return "?";
}
template <class E, std::size_t N>
bool enum_parse(std::string_view text, E& out, const EnumName<E> (&table)[N]) {
  for (const auto& e : table)
    if (e.name == text) {
      out = e.value;
      return true;
    }
  return false;
}
template <class E, std::size_t N>
std::vector<std::string_view> enum_names_of(const EnumName<E> (&table)[N]) {
  std::vector<std::string_view> names;
  for (const auto& e : table) names.push_back(e.name);
  return names;
}

}  // namespace srtc
