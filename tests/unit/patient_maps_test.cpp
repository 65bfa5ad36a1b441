// A patient's view of strain-map slices (issue 5, "Patient-specific maps"): with every multiplier 1 it is the
// plain map bit for bit; a multiplier on one tendon scales that tendon's element and tendon values and changes the
// cuff only where that tendon becomes (or is) the largest; per-tendon thresholds move the zones as a clinician
// expects; invalid settings are refused with the settings' own error. The maps are the generic model's, built
// on three AR slices of the standard PE × SE axes.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <string>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/maps/render.hpp"
#include "cuffwatch/maps/zones.hpp"
#include "cuffwatch/model/osim_reader.hpp"
#include "cuffwatch/strain/map_builder.hpp"
#include "cuffwatch/strain/patient_live_strain.hpp"
#include "cuffwatch/strain/patient_maps.hpp"

using namespace cuffwatch;
using namespace cuffwatch::strain;

namespace {

const common::PoseGrid kGrid({-50, 48, 3}, {-20, 4, 45}, {0, 4, 36});   // AR −50, −2, 46

class PatientMaps : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const std::string shared = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/";
    model_ = std::make_unique<model::Model>(model::read_osim_file(shared + "models/ThoracoscapularShoulderModel.osim"));
    MapBuildOptions o;
    o.grid = kGrid;
    o.threads = 2;
    max_ = std::make_unique<MapBuildResult>(build_strain_maps(*model_, o));
    o.aggregate = Aggregate::sum;
    sum_ = std::make_unique<MapBuildResult>(build_strain_maps(*model_, o));
  }
  static void TearDownTestSuite() { max_.reset(), sum_.reset(), model_.reset(); }

  static ElementMaps element_maps(const MapBuildResult& r) {
    ElementMaps m{};
    for (Element e : all_elements) m[index_of(e)] = &r.map(name(e));
    return m;
  }
  // Copies of the element slices at one AR index, and the pointer array over them.
  struct Slices {
    std::array<maps::MapSlice, element_count> own;
    ElementSlices ptr{};
  };
  static std::unique_ptr<Slices> element_slices(const MapBuildResult& r, int i_ar) {
    auto s = std::make_unique<Slices>();
    for (Element e : all_elements) {
      s->own[index_of(e)] = maps::slice_of(r.map(name(e)), i_ar);
      s->ptr[index_of(e)] = &s->own[index_of(e)];
    }
    return s;
  }
  static std::vector<std::string> all_names() {
    std::vector<std::string> n;
    for (Element e : all_elements) n.emplace_back(name(e));
    for (Tendon t : all_tendons) n.emplace_back(name(t));
    n.emplace_back(cuff_name);
    return n;
  }

  static std::unique_ptr<model::Model> model_;
  static std::unique_ptr<MapBuildResult> max_, sum_;
};
std::unique_ptr<model::Model> PatientMaps::model_;
std::unique_ptr<MapBuildResult> PatientMaps::max_, PatientMaps::sum_;

bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

int count(const std::vector<std::uint8_t>& mask) { return static_cast<int>(std::count(mask.begin(), mask.end(), 1)); }

TEST_F(PatientMaps, MultiplierOneEverywhereIsThePlainMapBitForBit) {
  const PatientStrainSettings plain;   // multipliers 1, default thresholds
  for (const auto* built : {max_.get(), sum_.get()}) {
    const Aggregate rule = built == max_.get() ? Aggregate::max : Aggregate::sum;
    const ElementMaps em = element_maps(*built);
    for (int i = 0; i < kGrid.ar.count; ++i) {
      const auto es = element_slices(*built, i);
      for (const std::string& n : all_names()) {
        const maps::MapSlice stored = maps::slice_of(built->map(n), i);
        maps::MapSlice from_maps, from_slices;
        patient_slice(em, i, 0, target_from_name(n), rule, plain, from_maps);
        patient_slice(es->ptr, target_from_name(n), rule, plain, from_slices);
        EXPECT_TRUE(same_bits(from_maps.values, stored.values)) << n << " AR index " << i << " " << name(rule);
        EXPECT_TRUE(same_bits(from_slices.values, stored.values)) << n << " AR index " << i;
        EXPECT_EQ(from_maps.pe_count, stored.pe_count);
        EXPECT_EQ(from_maps.se_start_deg, stored.se_start_deg);
        if (n != cuff_name) {
          maps::MapSlice scaled;
          scale_for_patient(stored, n, plain, scaled);
          EXPECT_TRUE(same_bits(scaled.values, stored.values)) << n;
        }
      }
    }
  }
}

TEST_F(PatientMaps, MultiplierTwoOnSupraspinatusDoublesItAndChangesCuffOnlyWhereItIsTheLargest) {
  PatientStrainSettings s;
  s.multiplier[index_of(Tendon::supraspinatus)] = 2.0;
  const ElementMaps em = element_maps(*max_);
  int changed = 0, unchanged = 0, ss_was_max = 0;
  for (int i = 0; i < kGrid.ar.count; ++i) {
    for (const std::string& n : all_names()) {
      if (n == cuff_name) continue;
      const StrainTarget t = target_from_name(n);
      const bool ss = t.kind == StrainTarget::Kind::element ? tendon_of(t.element) == Tendon::supraspinatus
                                                            : t.tendon == Tendon::supraspinatus;
      const maps::MapSlice stored = maps::slice_of(max_->map(n), i);
      maps::MapSlice p;
      patient_slice(em, i, 0, t, Aggregate::max, s, p);
      for (std::size_t q = 0; q < p.values.size(); ++q)
        ASSERT_EQ(p.values[q], ss ? 2.0 * stored.values[q] : stored.values[q]) << n << " node " << q;
      maps::MapSlice scaled;   // the stored tendon map scaled: the same bits under the max rule
      scale_for_patient(stored, n, s, scaled);
      EXPECT_TRUE(same_bits(scaled.values, p.values)) << n;
    }
    // cuff: max(2·SS, the other seven); it changes exactly where 2·SS exceeds all the others.
    const maps::MapSlice cuff = maps::slice_of(max_->map("cuff"), i), ss = maps::slice_of(max_->map("supraspinatus"), i);
    std::vector<double> others(cuff.values.size(), 0.0);
    for (Element e : all_elements)
      if (tendon_of(e) != Tendon::supraspinatus) {
        const maps::MapSlice es = maps::slice_of(max_->map(name(e)), i);
        for (std::size_t q = 0; q < others.size(); ++q) others[q] = std::max(others[q], es.values[q]);
      }
    maps::MapSlice p;
    patient_slice(em, i, 0, target_from_name("cuff"), Aggregate::max, s, p);
    for (std::size_t q = 0; q < p.values.size(); ++q) {
      ASSERT_EQ(p.values[q], std::max(2.0 * ss.values[q], others[q])) << "node " << q;
      const bool ss_largest = 2.0 * ss.values[q] > others[q];
      if (ss_largest) {
        ++changed;
        EXPECT_EQ(p.values[q], 2.0 * ss.values[q]);
        if (ss.values[q] >= others[q]) ++ss_was_max;
      } else {
        ++unchanged;
        EXPECT_EQ(p.values[q], cuff.values[q]) << "node " << q << ": changed where supraspinatus is not the largest";
      }
    }
  }
  std::printf("cuff with supraspinatus × 2: %d nodes changed (%d where it was already the largest), %d unchanged\n", changed,
              ss_was_max, unchanged);
  EXPECT_GT(changed, 0);
  EXPECT_GT(unchanged, 0);
  EXPECT_LT(ss_was_max, changed);   // some nodes changed only because doubling made SS the largest
  // Never the cuff map times one multiplier: refused as a whole.
  maps::MapSlice out;
  try {
    scale_for_patient(maps::slice_of(max_->map("cuff"), 1), "cuff", s, out);
    FAIL() << "the cuff slice was scaled as a whole";
  } catch (const common::Error& e) {
    EXPECT_EQ(e.code(), "cuff_needs_elements");
  }
}

TEST_F(PatientMaps, LowerUnsafeThresholdGrowsTheZoneAndStillHoldsEveryCellAboveIt) {
  const int i = 1;   // AR −2°
  const auto es = element_slices(*max_, i);
  const StrainTarget ss = target_from_name("supraspinatus");
  PatientStrainSettings plain, strict;
  strict.thresholds[index_of(Tendon::supraspinatus)] = {1.2, 0.9};
  const maps::ZoneSet a = patient_zones(es->ptr, ss, Aggregate::max, plain);
  const maps::ZoneSet b = patient_zones(es->ptr, ss, Aggregate::max, strict);
  // The zone set is compute_zones of the patient's slice with the tendon's thresholds.
  EXPECT_EQ(b.thresholds.unsafe, 1.2);
  EXPECT_TRUE(same_bits(b.slice.values, maps::slice_of(max_->map("supraspinatus"), i).values));
  std::printf("supraspinatus AR -2: unsafe cells %d at 2 %% -> %d at 1.2 %%; zone cells %d -> %d; zones %zu -> %zu\n",
              count(a.unsafe_mask), count(b.unsafe_mask), count(a.zone_mask), count(b.zone_mask), a.zones.size(), b.zones.size());
  EXPECT_GT(count(b.unsafe_mask), count(a.unsafe_mask));
  EXPECT_GT(count(b.zone_mask), count(a.zone_mask));
  for (std::size_t q = 0; q < b.slice.values.size(); ++q) {
    if (a.unsafe_mask[q]) {
      EXPECT_TRUE(b.unsafe_mask[q]) << q;
    }
    if (b.slice.values[q] > 1.2) {
      EXPECT_TRUE(b.zone_mask[q]) << "cell " << q << " above 1.2 % outside every zone";
    }
  }
  // Another tendon's thresholds do not touch this tendon's zones.
  PatientStrainSettings other;
  other.thresholds[index_of(Tendon::infraspinatus)] = {1.0, 0.5};
  EXPECT_EQ(patient_zones(es->ptr, ss, Aggregate::max, other).zone_mask, a.zone_mask);
  // An element's zones use its tendon's thresholds.
  EXPECT_EQ(patient_zones(es->ptr, target_from_name("Supraspinatus_A"), Aggregate::max, strict).thresholds.unsafe, 1.2);
}

TEST_F(PatientMaps, CuffZonesHoldEveryCellWhereAnyTendonExceedsItsOwnThreshold) {
  for (int i = 0; i < kGrid.ar.count; ++i) {
    const auto es = element_slices(*max_, i);
    const StrainTarget cuff = target_from_name("cuff");
    // Equal thresholds, multipliers 1, max rule: the masks and ellipses are those of the plain cuff slice's zones.
    const maps::ZoneSet plain = patient_zones(es->ptr, cuff, Aggregate::max, PatientStrainSettings{});
    const maps::ZoneSet direct = maps::compute_zones(maps::slice_of(max_->map("cuff"), i));
    EXPECT_EQ(plain.thresholds.unsafe, 2.0);
    EXPECT_EQ(plain.thresholds.damped, 1.0);
    EXPECT_EQ(plain.unsafe_mask, direct.unsafe_mask) << i;
    EXPECT_EQ(plain.zone_mask, direct.zone_mask) << i;
    EXPECT_EQ(plain.damped_band, direct.damped_band) << i;
    ASSERT_EQ(plain.zones.size(), direct.zones.size());
    for (std::size_t z = 0; z < plain.zones.size(); ++z) {
      const maps::ZoneEllipse &e = plain.zones[z].ellipse, &d = direct.zones[z].ellipse;
      EXPECT_DOUBLE_EQ(e.centre_pe_deg, d.centre_pe_deg);
      EXPECT_DOUBLE_EQ(e.centre_se_deg, d.centre_se_deg);
      EXPECT_DOUBLE_EQ(e.semi_axis_a_deg, d.semi_axis_a_deg);
      EXPECT_DOUBLE_EQ(e.semi_axis_b_deg, d.semi_axis_b_deg);
      EXPECT_DOUBLE_EQ(e.angle_deg, d.angle_deg);
    }
    // Per-tendon thresholds and a multiplier: unsafe where ANY tendon exceeds its own unsafe threshold.
    PatientStrainSettings s;
    s.thresholds[index_of(Tendon::supraspinatus)] = {1.2, 0.9};
    s.thresholds[index_of(Tendon::subscapularis)] = {3.0, 2.5};
    s.multiplier[index_of(Tendon::infraspinatus)] = 1.5;
    const maps::ZoneSet z = patient_zones(es->ptr, cuff, Aggregate::max, s);
    std::array<maps::MapSlice, tendon_count> tendon;
    for (Tendon t : all_tendons) patient_slice(es->ptr, target_from_name(name(t)), Aggregate::max, s, tendon[index_of(t)]);
    int unsafe = 0;
    for (std::size_t q = 0; q < z.slice.values.size(); ++q) {
      bool any_unsafe = false, any_damped = false;
      for (Tendon t : all_tendons) {
        any_unsafe = any_unsafe || tendon[index_of(t)].values[q] > s.thresholds[index_of(t)].unsafe;
        any_damped = any_damped || tendon[index_of(t)].values[q] > s.thresholds[index_of(t)].damped;
      }
      unsafe += any_unsafe;
      EXPECT_EQ(z.unsafe_mask[q] == 1, any_unsafe) << "AR index " << i << " cell " << q;
      if (any_unsafe) {
        EXPECT_TRUE(z.zone_mask[q]) << "cell " << q << " unsafe for a tendon but outside every zone";
      }
      if (z.damped_band[q]) {
        EXPECT_TRUE(any_damped) << q;
      }
      if (any_damped && !z.zone_mask[q]) {
        EXPECT_TRUE(z.damped_band[q]) << q;
      }
    }
    std::printf("AR index %d: cuff unsafe cells %d (plain thresholds %d), %zu zones\n", i, unsafe, count(plain.unsafe_mask), z.zones.size());
  }
  EXPECT_DOUBLE_EQ(zone_score(1.5, {2.0, 1.5}), 1.0);
  EXPECT_DOUBLE_EQ(zone_score(2.0, {2.0, 1.5}), 2.0);
  EXPECT_DOUBLE_EQ(zone_score(0.75, {2.0, 1.5}), 0.5);
  EXPECT_DOUBLE_EQ(zone_score(3.0, {3.0, 2.0}), 2.0);
}

TEST_F(PatientMaps, InvalidSettingsAndMissingMapsAreRefused) {
  const ElementMaps em = element_maps(*max_);
  const auto es = element_slices(*max_, 0);
  maps::MapSlice out;
  PatientStrainSettings zero;
  zero.multiplier[index_of(Tendon::supraspinatus)] = 0.0;
  PatientStrainSettings inverted;
  inverted.thresholds[index_of(Tendon::infraspinatus)] = {1.0, 1.5};
  const auto field_of = [](auto&& call) {
    try {
      call();
    } catch (const common::Error& e) {
      EXPECT_EQ(e.kind(), common::ErrorKind::invalid_input);
      return e.field();
    }
    return std::string("(no error)");
  };
  const StrainTarget cuff = target_from_name("cuff");
  EXPECT_EQ(field_of([&] { patient_slice(em, 0, 0, cuff, Aggregate::max, zero, out); }), "multipliers.supraspinatus");
  EXPECT_EQ(field_of([&] { patient_slice(es->ptr, cuff, Aggregate::max, inverted, out); }), "thresholds.infraspinatus.damped");
  EXPECT_EQ(field_of([&] { patient_zones(es->ptr, cuff, Aggregate::max, inverted); }), "thresholds.infraspinatus.damped");
  EXPECT_EQ(field_of([&] { scale_for_patient(es->own[0], "Supraspinatus_A", zero, out); }), "multipliers.supraspinatus");
  // A covered element missing: named.
  ElementSlices partial = es->ptr;
  partial[index_of(Element::teres_minor)] = nullptr;
  try {
    patient_slice(partial, cuff, Aggregate::max, PatientStrainSettings{}, out);
    FAIL() << "a cuff slice without TeresMinor";
  } catch (const common::Error& e) {
    EXPECT_EQ(e.code(), "missing_element");
    EXPECT_NE(std::string(e.what()).find("TeresMinor"), std::string::npos) << e.what();
  }
  // But the tendons that do not need it still work.
  EXPECT_NO_THROW(patient_slice(partial, target_from_name("supraspinatus"), Aggregate::max, PatientStrainSettings{}, out));
  EXPECT_THROW(patient_slice(em, 3, 0, cuff, Aggregate::max, PatientStrainSettings{}, out), maps::MapError);
  EXPECT_THROW(patient_slice(em, 0, 1, cuff, Aggregate::max, PatientStrainSettings{}, out), maps::MapError);
  EXPECT_THROW(scale_for_patient(es->own[0], "Deltoid", PatientStrainSettings{}, out), common::Error);
}

}  // namespace

// Live strain as a patient sees it: with every multiplier 1 exactly LiveStrain's result; a multiplier scales its
// tendon's elements, the aggregates are the maxima of the scaled elements, and each tendon is classified by its own
// thresholds — strictly above a threshold is past it, as the maps' masks count a cell.
TEST(PatientLiveStrain, MultipliersScaleThresholdsClassifyAndOnesChangeNothing) {
  StrainResult raw;
  const double v[element_count] = {1.2, 0.7, 1.9, 2.4, 0.0, 0.4, 1.5, 0.3};
  for (std::size_t e = 0; e < element_count; ++e) raw.element[e] = v[e];
  raw.tendon = {1.2, 2.4, 1.5, 0.0};
  raw.cuff = 2.4;
  raw.unconverged = 1;
  PatientStrainSettings s;
  PatientLiveStrain out;
  scale_for_patient(raw, s, out);
  for (std::size_t e = 0; e < element_count; ++e) EXPECT_EQ(out.strain.element[e], raw.element[e]);
  EXPECT_EQ(out.strain.tendon, raw.tendon);
  EXPECT_EQ(out.strain.cuff, raw.cuff);
  EXPECT_EQ(out.strain.unconverged, 1);
  // Defaults (unsafe 2, damped 1.5): infraspinatus 2.4 unsafe, subscapularis 1.5 exactly at damped: not past it.
  EXPECT_EQ(out.tendon_zone[index_of(Tendon::supraspinatus)], maps::ZoneClass::safe);
  EXPECT_EQ(out.tendon_zone[index_of(Tendon::infraspinatus)], maps::ZoneClass::unsafe);
  EXPECT_EQ(out.tendon_zone[index_of(Tendon::subscapularis)], maps::ZoneClass::safe);
  EXPECT_EQ(out.cuff_zone, maps::ZoneClass::unsafe);

  s.multiplier[index_of(Tendon::supraspinatus)] = 2.0;
  s.multiplier[index_of(Tendon::infraspinatus)] = 0.5;
  scale_for_patient(raw, s, out);
  EXPECT_EQ(out.strain.element[index_of(Element::supraspinatus_a)], 2.4);
  EXPECT_EQ(out.strain.element[index_of(Element::infraspinatus_i)], 1.2);
  EXPECT_EQ(out.strain.tendon[index_of(Tendon::supraspinatus)], 2.4);
  EXPECT_EQ(out.strain.tendon[index_of(Tendon::infraspinatus)], 1.2);   // max(0.95, 1.2)
  EXPECT_EQ(out.strain.cuff, 2.4);
  EXPECT_EQ(out.tendon_zone[index_of(Tendon::supraspinatus)], maps::ZoneClass::unsafe);
  EXPECT_EQ(out.tendon_zone[index_of(Tendon::infraspinatus)], maps::ZoneClass::safe);
  EXPECT_EQ(zone_of(1.6, s.thresholds_of(Tendon::teres_minor)), maps::ZoneClass::damped);
  EXPECT_STREQ(name(maps::ZoneClass::damped), "damped");

  // An evaluator of some elements: the others stay NaN, a tendon without any is NaN and safe.
  StrainResult some;
  some.element[index_of(Element::teres_minor)] = 3.0;
  some.tendon[index_of(Tendon::teres_minor)] = 3.0;
  some.cuff = 3.0;
  scale_for_patient(some, PatientStrainSettings{}, out);
  EXPECT_TRUE(std::isnan(out.strain.element[index_of(Element::supraspinatus_a)]));
  EXPECT_TRUE(std::isnan(out.strain.tendon[index_of(Tendon::supraspinatus)]));
  EXPECT_EQ(out.tendon_zone[index_of(Tendon::supraspinatus)], maps::ZoneClass::safe);
  EXPECT_EQ(out.cuff_zone, maps::ZoneClass::unsafe);
}
