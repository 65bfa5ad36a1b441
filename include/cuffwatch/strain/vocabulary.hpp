// The rotator-cuff vocabulary used in the API, files and UI: the 8 tendon elements, the 4 tendons, `cuff`, the
// aggregate rules, name lookups with clear errors, and which model muscle each element is.
#pragma once

#include <array>
#include <cstddef>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "cuffwatch/model/model.hpp"

namespace cuffwatch::strain {

// In this order everywhere (arrays indexed by element hold them in this order).
enum class Element : int {
  supraspinatus_a, supraspinatus_p, infraspinatus_s, infraspinatus_i,
  teres_minor, subscapularis_s, subscapularis_m, subscapularis_i,
};
inline constexpr std::size_t element_count = 8;

enum class Tendon : int { supraspinatus, infraspinatus, subscapularis, teres_minor };
inline constexpr std::size_t tendon_count = 4;

// How a tendon or `cuff` value is made from its elements' strains: the maximum (default, DESIGN.md §3) or the
// sum (some of the authors' maps use it).
enum class Aggregate { max, sum };

inline constexpr std::array<Element, element_count> all_elements{
    Element::supraspinatus_a, Element::supraspinatus_p, Element::infraspinatus_s, Element::infraspinatus_i,
    Element::teres_minor,     Element::subscapularis_s, Element::subscapularis_m, Element::subscapularis_i};
inline constexpr std::array<Tendon, tendon_count> all_tendons{Tendon::supraspinatus, Tendon::infraspinatus,
                                                              Tendon::subscapularis, Tendon::teres_minor};

inline constexpr std::size_t index_of(Element e) { return static_cast<std::size_t>(e); }
inline constexpr std::size_t index_of(Tendon t) { return static_cast<std::size_t>(t); }

// The vocabulary's spelling ("Supraspinatus_A", "supraspinatus", "max"); the element names are also the
// OpenSim model's muscle names.
std::string_view name(Element e);
std::string_view name(Tendon t);
std::string_view name(Aggregate a);
inline constexpr std::string_view cuff_name = "cuff";

// Which tendon an element belongs to, and a tendon's elements (in element order).
Tendon tendon_of(Element e);
std::span<const Element> elements_of(Tendon t);

// Lookups by exact name; common::Error (invalid_input, code "unknown_element" / "unknown_tendon" /
// "unknown_aggregate", field `field`) listing the accepted names otherwise.
Element element_from_name(std::string_view s, const std::string& field = "element");
Tendon tendon_from_name(std::string_view s, const std::string& field = "tendon");
Aggregate aggregate_from_name(std::string_view s, const std::string& field = "aggregate");

// What a name in the API means: one element, a tendon, or `cuff` — and the elements it covers.
struct StrainTarget {
  enum class Kind { element, tendon, cuff } kind = Kind::cuff;
  Element element = Element::supraspinatus_a;   // kind == element
  Tendon tendon = Tendon::supraspinatus;        // kind == tendon
  std::vector<Element> elements;                // covered elements, in element order
  std::string name;                             // as spelled in the vocabulary
};
// common::Error (invalid_input, code "unknown_element") naming every accepted name when `s` is none of them.
StrainTarget target_from_name(std::string_view s, const std::string& field = "element");

// Model muscle index of each element (in the given order). model::ModelError naming the model and the element
// when the model has no muscle of that name.
std::vector<int> model_muscle_indices(const model::Model& m, std::span<const Element> elements);

}  // namespace cuffwatch::strain
