#include "cuffwatch/strain/vocabulary.hpp"

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/model/osim_reader.hpp"

namespace cuffwatch::strain {
namespace {

constexpr std::array<std::string_view, element_count> element_names{
    "Supraspinatus_A", "Supraspinatus_P", "Infraspinatus_S", "Infraspinatus_I",
    "TeresMinor",      "Subscapularis_S", "Subscapularis_M", "Subscapularis_I"};
constexpr std::array<std::string_view, tendon_count> tendon_names{"supraspinatus", "infraspinatus", "subscapularis",
                                                                  "teres_minor"};

constexpr std::array<Element, 2> supraspinatus_elements{Element::supraspinatus_a, Element::supraspinatus_p};
constexpr std::array<Element, 2> infraspinatus_elements{Element::infraspinatus_s, Element::infraspinatus_i};
constexpr std::array<Element, 3> subscapularis_elements{Element::subscapularis_s, Element::subscapularis_m,
                                                        Element::subscapularis_i};
constexpr std::array<Element, 1> teres_minor_elements{Element::teres_minor};

template <std::size_t N>
std::string listing(const std::array<std::string_view, N>& names) {
  std::string out;
  for (auto n : names) out += (out.empty() ? "" : ", ") + std::string(n);
  return out;
}

common::Error unknown(const char* code, const std::string& field, std::string_view s, const std::string& what,
                      const std::string& accepted) {
  return common::Error(common::ErrorKind::invalid_input, code,
                       "'" + field + "': unknown " + what + " '" + std::string(s) + "' (accepted: " + accepted + ")", field);
}

}  // namespace

std::string_view name(Element e) { return element_names[index_of(e)]; }
std::string_view name(Tendon t) { return tendon_names[index_of(t)]; }
std::string_view name(Aggregate a) { return a == Aggregate::max ? "max" : "sum"; }

Tendon tendon_of(Element e) {
  switch (e) {
    case Element::supraspinatus_a:
    case Element::supraspinatus_p: return Tendon::supraspinatus;
    case Element::infraspinatus_s:
    case Element::infraspinatus_i: return Tendon::infraspinatus;
    case Element::teres_minor: return Tendon::teres_minor;
    default: return Tendon::subscapularis;
  }
}

std::span<const Element> elements_of(Tendon t) {
  switch (t) {
    case Tendon::supraspinatus: return supraspinatus_elements;
    case Tendon::infraspinatus: return infraspinatus_elements;
    case Tendon::subscapularis: return subscapularis_elements;
    default: return teres_minor_elements;
  }
}

Element element_from_name(std::string_view s, const std::string& field) {
  for (Element e : all_elements)
    if (name(e) == s) return e;
  throw unknown("unknown_element", field, s, "element", listing(element_names));
}

Tendon tendon_from_name(std::string_view s, const std::string& field) {
  for (Tendon t : all_tendons)
    if (name(t) == s) return t;
  throw unknown("unknown_tendon", field, s, "tendon", listing(tendon_names));
}

Aggregate aggregate_from_name(std::string_view s, const std::string& field) {
  if (s == "max") return Aggregate::max;
  if (s == "sum") return Aggregate::sum;
  throw unknown("unknown_aggregate", field, s, "aggregate", "max, sum");
}

StrainTarget target_from_name(std::string_view s, const std::string& field) {
  StrainTarget t;
  t.name = std::string(s);
  if (s == cuff_name) {
    t.kind = StrainTarget::Kind::cuff;
    t.elements.assign(all_elements.begin(), all_elements.end());
    return t;
  }
  for (Element e : all_elements)
    if (name(e) == s) {
      t.kind = StrainTarget::Kind::element, t.element = e, t.tendon = tendon_of(e);
      t.elements = {e};
      return t;
    }
  for (Tendon d : all_tendons)
    if (name(d) == s) {
      t.kind = StrainTarget::Kind::tendon, t.tendon = d;
      const auto es = elements_of(d);
      t.elements.assign(es.begin(), es.end());
      return t;
    }
  throw unknown("unknown_element", field, s, "element, tendon or cuff",
                listing(element_names) + "; " + listing(tendon_names) + "; cuff");
}

std::vector<int> model_muscle_indices(const model::Model& m, std::span<const Element> elements) {
  std::vector<int> out;
  for (Element e : elements) {
    const int i = m.muscle_index(std::string(name(e)));
    if (i < 0)
      throw model::ModelError("model '" + m.name + "' (" + m.source_file + ") has no muscle '" + std::string(name(e)) +
                              "' for the rotator-cuff element of that name");
    out.push_back(i);
  }
  return out;
}

}  // namespace cuffwatch::strain
