// The reference's option spellings and back.

#include <doctest/doctest.h>

#include "sedloss/losses/option_names.hpp"

TEST_CASE("option names: the reference's spellings parse, and option_name gives them back") {
  using namespace sedloss;
  CHECK(parse_loss_type("UC") == loss_type::uc);
  CHECK(parse_loss_type("kg") == loss_type::kg);
  CHECK(parse_loss_type("smooth_l1") == loss_type::smooth_l1);
  CHECK(parse_bin_schedule("log") == bin_schedule::log);
  CHECK(parse_bin_schedule("line") == bin_schedule::linear);
  CHECK(parse_bin_schedule("linear") == bin_schedule::linear);
  CHECK(parse_inlier_rule("hard") == inlier_rule::fixed);
  CHECK(parse_inlier_rule("soft") == inlier_rule::adaptive);
  CHECK(parse_inlier_rule("soft_one_sided") == inlier_rule::adaptive_one_sided);
  CHECK(parse_likelihood("gaussian") == likelihood::gaussian);
  for (loss_type t : {loss_type::uc, loss_type::kg, loss_type::smooth_l1})
    CHECK(parse_loss_type(option_name(t)) == t);
  for (bin_schedule s : {bin_schedule::log, bin_schedule::linear})
    CHECK(parse_bin_schedule(option_name(s)) == s);
  for (inlier_rule r : {inlier_rule::none, inlier_rule::fixed, inlier_rule::adaptive,
                        inlier_rule::adaptive_one_sided})
    CHECK(parse_inlier_rule(option_name(r)) == r);
  for (likelihood l : {likelihood::laplace, likelihood::gaussian})
    CHECK(parse_likelihood(option_name(l)) == l);
}

TEST_CASE("option names: unknown spellings name the option and what it accepts") {
  using namespace sedloss;
  CHECK_THROWS_WITH_AS(parse_loss_type("uc2"),
                       R"(loss_type must be "UC", "KG" or "smooth_l1", got "uc2")",
                       invalid_argument);
  CHECK_THROWS_WITH_AS(parse_bin_schedule("lin"), R"(bin_scale must be "log" or "line", got "lin")",
                       invalid_argument);
  CHECK_THROWS_AS(parse_inlier_rule("Soft"), invalid_argument);
  CHECK_THROWS_AS(parse_likelihood(""), invalid_argument);
}

TEST_CASE("reference_inliers: --inliers k with --mask, k <= 0 meaning every valid pixel") {
  using namespace sedloss;
  const inlier_options soft = reference_inliers(3.0, "soft");
  CHECK(soft.rule == inlier_rule::adaptive);
  CHECK(soft.k == 3.0);
  const inlier_options hard = reference_inliers(5.0, "hard");
  CHECK(hard.rule == inlier_rule::fixed);
  CHECK(hard.k == 5.0);
  CHECK(reference_inliers(0.0, "soft").rule == inlier_rule::none);
  CHECK(reference_inliers(-1.0, "anything").rule == inlier_rule::none);
  CHECK_THROWS_AS(reference_inliers(3.0, "medium"), invalid_argument);
}
