#pragma once
/// \file option_names.hpp
/// The options by the names the reference implementation gives them on its command line
/// (`--loss_type UC`, `--bin_scale log`, `--mask soft --inliers 3`), in one place for every
/// front end (the LibTorch adapter, the trainer, the Python package), and back.

#include <string>
#include <string_view>

#include "sedloss/error.hpp"
#include "sedloss/losses/bins.hpp"
#include "sedloss/losses/inliers.hpp"
#include "sedloss/losses/nll.hpp"
#include "sedloss/losses/sed_loss.hpp"

namespace sedloss {

/// "UC" (SEDNet), "KG" (L_log), "smooth_l1" (GwcNet); "uc" and "kg" are accepted too.
/// \throws invalid_argument naming the accepted spellings.
inline loss_type parse_loss_type(std::string_view name) {
  if (name == "UC" || name == "uc") return loss_type::uc;
  if (name == "KG" || name == "kg") return loss_type::kg;
  SEDLOSS_CHECK(name == "smooth_l1",
                "loss_type must be \"UC\", \"KG\" or \"smooth_l1\", got \"" << name << "\"");
  return loss_type::smooth_l1;
}

/// "log" or "line" (the reference's spelling of linear; "linear" is accepted too).
/// \throws invalid_argument naming the accepted spellings.
inline bin_schedule parse_bin_schedule(std::string_view name) {
  if (name == "log") return bin_schedule::log;
  SEDLOSS_CHECK(name == "line" || name == "linear",
                "bin_scale must be \"log\" or \"line\", got \"" << name << "\"");
  return bin_schedule::linear;
}

/// "none", "hard" (fixed: ε < k), "soft" (adaptive two-sided: |ε − μ| < k·b, the reference),
/// "soft_one_sided" (ε < μ + k·b, the paper's wording).
/// \throws invalid_argument naming the accepted spellings.
inline inlier_rule parse_inlier_rule(std::string_view name) {
  if (name == "none") return inlier_rule::none;
  if (name == "hard") return inlier_rule::fixed;
  if (name == "soft") return inlier_rule::adaptive;
  SEDLOSS_CHECK(
      name == "soft_one_sided",
      "inliers must be \"none\", \"hard\", \"soft\" or \"soft_one_sided\", got \"" << name << "\"");
  return inlier_rule::adaptive_one_sided;
}

/// The reference's pair of options: `--inliers k` (0 or less: every valid pixel) and
/// `--mask soft|hard` (the rule), as inlier_options.
/// \throws invalid_argument for an unknown rule name.
inline inlier_options reference_inliers(double k, std::string_view rule) {
  inlier_options o;
  o.rule = k > 0.0 ? parse_inlier_rule(rule) : inlier_rule::none;
  if (k > 0.0) o.k = k;
  return o;
}

/// "laplace" or "gaussian". \throws invalid_argument naming the accepted spellings.
inline likelihood parse_likelihood(std::string_view name) {
  if (name == "laplace") return likelihood::laplace;
  SEDLOSS_CHECK(name == "gaussian",
                "likelihood must be \"laplace\" or \"gaussian\", got \"" << name << "\"");
  return likelihood::gaussian;
}

/// The names parse_* accepts, in the reference's spelling.
inline std::string_view option_name(loss_type t) noexcept {
  return t == loss_type::uc ? "UC" : t == loss_type::kg ? "KG" : "smooth_l1";
}
inline std::string_view option_name(bin_schedule s) noexcept {
  return s == bin_schedule::log ? "log" : "line";
}
inline std::string_view option_name(inlier_rule r) noexcept {
  switch (r) {
    case inlier_rule::none:
      return "none";
    case inlier_rule::fixed:
      return "hard";
    case inlier_rule::adaptive:
      return "soft";
    case inlier_rule::adaptive_one_sided:
      return "soft_one_sided";
  }
  return "none";
}
inline std::string_view option_name(likelihood l) noexcept {
  return l == likelihood::laplace ? "laplace" : "gaussian";
}

}  // namespace sedloss
