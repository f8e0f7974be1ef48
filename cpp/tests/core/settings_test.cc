// Settings declared once: every field of both learners round-trips through JSON, has a flag and
// a doc, refuses values outside its range by name; choices are enums with one name table.
#include <gtest/gtest.h>

#include <set>

#include "core/settings.h"
#include "imitation/imitation_config.h"
#include "rl/retry_config.h"

namespace critiq {
namespace {

template <typename C>
void ExpectWellFormed(const FieldTable<C>& fields) {
  std::set<std::string> flags;
  const C defaults;
  for (const Field<C>& f : fields) {
    EXPECT_FALSE(f.doc.empty()) << f.name;
    EXPECT_TRUE(flags.insert(f.flag()).second) << "two fields share " << f.flag();
    EXPECT_NO_THROW(f.check(defaults)) << f.name << " default is outside its own range";
  }
}

TEST(SettingsTest, TablesAreWellFormedAndDefaultsValidate) {
  ExpectWellFormed(RetryFields());
  ExpectWellFormed(ImitationFields());
  EXPECT_NO_THROW(Validate(RetryConfig()));
  EXPECT_NO_THROW(Validate(ImitationConfig()));
}

TEST(SettingsTest, FlagNamesFollowFieldNames) {
  std::set<std::string> flags;
  for (const auto& f : RetryFields()) flags.insert(f.flag());
  for (const char* f : {"--n-step", "--bank-sampling", "--models", "--gamma", "--q-max", "--eval-seed"}) {
    EXPECT_TRUE(flags.count(f)) << f;
  }
  EXPECT_FALSE(flags.count("--threads"));  // execution, not a result-defining setting
}

TEST(SettingsTest, ParseShowsAndChecksByName) {
  RetryConfig c;
  const auto& fields = RetryFields();
  auto field = [&](const std::string& name) -> const Field<RetryConfig>& {
    for (const auto& f : fields) {
      if (f.name == name) return f;
    }
    throw std::logic_error(name);
  };
  field("hidden").parse(c, "7,9", "--hidden");
  EXPECT_EQ(c.sac.hidden, (std::vector<int>{7, 9}));
  EXPECT_EQ(field("hidden").show(c), "7,9");
  field("bank_sampling").parse(c, "by_level", "--bank-sampling");
  EXPECT_EQ(c.bank_sampling, BankSampling::kByLevel);
  EXPECT_THROW(field("steps").parse(c, "12x", "--steps"), std::invalid_argument);
  EXPECT_THROW(field("seed").parse(c, "-1", "--seed"), std::invalid_argument);
  EXPECT_THROW(field("lanes").parse(c, "99999999999", "--lanes"), std::invalid_argument);
  try {
    field("bank_sampling").parse(c, "greedy", "--bank-sampling");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "unknown bank_sampling 'greedy' (expected uniform, by_level)");
  }
  c.lanes = 0;
  try {
    Validate(c);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "lanes must be in 1..256, got 0");
  }
  c.lanes = 2;
  c.sac.tau = 0.f;
  try {
    Validate(c);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "tau must be in (0, 1] and finite, got 0");
  }
}

// OrRecommended: -1 passes beside the range, nothing else outside it does, and the message says so.
TEST(SettingsTest, OrRecommendedAcceptsMinusOneBesideTheRange) {
  const Spec discount = In(0.5, 1).OrRecommended();
  EXPECT_NO_THROW(settings_detail::CheckNumber(-1.f, discount, "label_discount"));
  EXPECT_NO_THROW(settings_detail::CheckNumber(0.5f, discount, "label_discount"));
  try {
    settings_detail::CheckNumber(-0.5f, discount, "label_discount");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "label_discount must be in [0.5, 1] and finite, or -1 (the method's recommended), got -0.5");
  }
  ImitationConfig c;
  c.query_starts = 0;
  try {
    Validate(c);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "query_starts must be in 1..64, or -1 (the method's recommended), got 0");
  }
  c.query_starts = -1;
  EXPECT_NO_THROW(Validate(c));
  // Every "-1: the recommended" field refuses other negatives, before and after Resolve, instead
  // of reading them as -1.
  for (float ImitationConfig::*f : {&ImitationConfig::demo_noise, &ImitationConfig::ema, &ImitationConfig::welsch_scale,
                                    &ImitationConfig::label_discount}) {
    ImitationConfig m;
    m.*f = -0.5f;
    EXPECT_THROW(Validate(m), std::invalid_argument);
    EXPECT_THROW(Validate(Resolve(m)), std::invalid_argument);
    m.*f = -1.f;
    EXPECT_NO_THROW(Validate(m));
    EXPECT_NO_THROW(Validate(Resolve(m)));
  }
  RetryConfig r;
  r.task = "drawer";
  r.stop_success = -0.5;
  EXPECT_THROW(Validate(r), std::invalid_argument);
  EXPECT_THROW(Validate(Resolve(r)), std::invalid_argument);
  r.stop_success = -1.0;
  EXPECT_NO_THROW(Validate(Resolve(r)));
}

TEST(SettingsTest, EveryFieldRoundTripsThroughJson) {
  RetryConfig r;
  r.method = RetryMethod::kSac;
  r.bank_replace = BankReplace::kReservoir;
  r.sac.q_max = 20.f;
  r.norm_min_std = 0.1f;
  EXPECT_EQ(ToJson(RetryConfigFromJson(ToJson(r))), ToJson(r));
  EXPECT_EQ(ToJson(r)["version"], kRetryConfigVersion);
  ImitationConfig m;
  m.query = CritiqQuery::kState;
  m.activation = Activation::kTanh;
  m.disc_hidden = {3};
  EXPECT_EQ(ToJson(ImitationConfigFromJson(ToJson(m))), ToJson(m));
  EXPECT_EQ(ToJson(m)["activation"], "tanh");
}

TEST(SettingsTest, PresetsApplyAndUnknownOnesAreNamed) {
  RetryConfig c;
  ApplyPreset("pendulum-sb3", &c);
  EXPECT_EQ(c.task, "pendulum");
  EXPECT_EQ(c.n_step, 1);
  EXPECT_NO_THROW(Validate(c));
  try {
    ApplyPreset("papr", &c);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("coin-small, head-start, head-start-64, pendulum-sb3"), std::string::npos) << e.what();
  }
}

TEST(SettingsTest, OptionCountsResolveWithoutBuildingATask) {
  EXPECT_EQ(FindTask("nav").ResolveOptions(0), 4);
  EXPECT_EQ(FindTask("drawer").ResolveOptions(5), 5);
  EXPECT_THROW(FindTask("drawer").ResolveOptions(6), std::invalid_argument);
  EXPECT_EQ(FindTask("pendulum").ResolveOptions(0), 0);
  EXPECT_FALSE(FindTask("pendulum").has_success);
  for (const TaskSpec& t : Tasks()) {
    for (int n = t.min_options; n <= t.max_options; ++n) {
      EXPECT_GE(t.horizons.Eval(n), t.horizons.Train(n)) << t.name << " " << n;
      EXPECT_GT(t.horizons.Train(n), 0) << t.name << " " << n;
      if (n > t.min_options) {
        EXPECT_GE(t.horizons.Eval(n), t.horizons.Eval(n - 1)) << t.name;
      }
    }
    // The env agrees with its entry.
    if (t.name != "pendulum") {
      EnvOptions o;
      o.options = t.max_options;
      auto env = t.make_env(o);
      EXPECT_EQ(env->eval_horizon(), t.horizons.Eval(t.max_options)) << t.name;
      EXPECT_EQ(env->horizon(), t.horizons.Train(t.max_options)) << t.name;
    }
  }
}

}  // namespace
}  // namespace critiq
