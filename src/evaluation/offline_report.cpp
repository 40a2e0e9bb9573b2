// The reference's statistic.txt layout: PrettyTable-style tables (centred cells, one space of
// padding, a title row) and numbers printed as Python and numpy print them (the shortest
// round-trip digits; float32 values with float32 digits), so that `diff` compares the values.
#include <charconv>
#include <cmath>
#include <cstdio>
#include <string>
#include <system_error>
#include <vector>

#include "sedloss/evaluation/evaluation.hpp"
#include "sedloss/io/atomic_write.hpp"

namespace sedloss::evaluation {

namespace {

/// Python's repr() of a float64 (`single` = false) or numpy's str() of a float32 (`single`):
/// the shortest digits that read back to the value, positional for decimal exponents −4..15
/// (with ".0" for integers), otherwise d.ddde±XX.
std::string python_repr(double v, bool single) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  if (v == 0.0) return std::signbit(v) ? "-0.0" : "0.0";
  char buf[64];
  const std::to_chars_result res =
      single ? std::to_chars(buf, buf + sizeof buf, static_cast<float>(v),
                             std::chars_format::scientific)
             : std::to_chars(buf, buf + sizeof buf, v, std::chars_format::scientific);
  std::string t(buf, res.ptr);
  const bool negative = t[0] == '-';
  if (negative) t.erase(0, 1);
  const std::size_t e = t.find('e');
  const int exponent = std::stoi(t.substr(e + 1));
  std::string digits;
  for (char c : t.substr(0, e))
    if (c != '.') digits += c;
  std::string out;
  if (exponent < -4 || exponent >= 16) {
    out = digits.substr(0, 1);
    if (digits.size() > 1) out += "." + digits.substr(1);
    char ex[16];
    std::snprintf(ex, sizeof ex, "e%c%02d", exponent < 0 ? '-' : '+', std::abs(exponent));
    out += ex;
  } else if (exponent >= 0) {
    const auto int_digits = static_cast<std::size_t>(exponent) + 1;
    if (digits.size() <= int_digits)
      out = digits + std::string(int_digits - digits.size(), '0') + ".0";
    else
      out = digits.substr(0, int_digits) + "." + digits.substr(int_digits);
  } else {
    out = "0." + std::string(static_cast<std::size_t>(-exponent - 1), '0') + digits;
  }
  return negative ? "-" + out : out;
}

/// numpy's np.round(x, d) of a float64: rint(x·10^d) / 10^d, printed by repr.
std::string round64(double v, int digits) {
  const double scale = std::pow(10.0, digits);
  return python_repr(std::nearbyint(v * scale) / scale, false);
}
/// np.round(np.float32(x), d): the same in float32 (as the reference's means of float32 arrays).
std::string round32(double v, int digits) {
  const float scale = static_cast<float>(std::pow(10.0, digits));
  const float x = static_cast<float>(v);
  return python_repr(static_cast<double>(std::nearbyint(x * scale) / scale), true);
}
/// np.round(fraction, 4) * 100 (the reference's "% of px").
std::string percent_of(double fraction) {
  return python_repr(std::nearbyint(fraction * 1e4) / 1e4 * 100.0, false);
}
std::string float32(double v) { return python_repr(v, true); }
std::string float64(double v) { return python_repr(v, false); }

/// PrettyTable's centring: odd slack goes right for odd-length text, left for even-length.
std::string centred(const std::string& text, std::size_t width) {
  const std::size_t slack = width > text.size() ? width - text.size() : 0;
  std::size_t left = slack / 2, right = slack / 2;
  if (slack % 2) (text.size() % 2 ? right : left) += 1;
  return std::string(left, ' ') + text + std::string(right, ' ');
}

struct table {
  std::string title;
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;

  std::string render() const {
    std::vector<std::size_t> width(header.size());
    for (std::size_t c = 0; c < header.size(); ++c) {
      width[c] = header[c].size();
      for (const auto& r : rows) width[c] = std::max(width[c], r[c].size());
    }
    std::size_t inner = header.size() - 1;
    for (std::size_t w : width) inner += w + 2;
    if (title.size() + 2 > inner) {  // PrettyTable widens the last column for a long title
      width.back() += title.size() + 2 - inner;
      inner = title.size() + 2;
    }
    std::string rule = "+";
    for (std::size_t w : width) rule += std::string(w + 2, '-') + "+";
    const auto line = [&](const std::vector<std::string>& cells) {
      std::string l = "|";
      for (std::size_t c = 0; c < cells.size(); ++c) l += " " + centred(cells[c], width[c]) + " |";
      return l + "\n";
    };
    std::string out = "+" + std::string(inner, '-') + "+\n";
    out += "|" + centred(title, inner) + "|\n";
    out += rule + "\n" + line(header) + rule + "\n";
    for (const auto& r : rows) out += line(r);
    return out + rule + "\n";
  }
};

/// The reference's keypoints column: the int 0 first, then float32 values.
std::vector<std::string> keypoint_column(const std::vector<double>& v) {
  std::vector<std::string> out;
  for (std::size_t i = 0; i < v.size(); ++i) out.push_back(i == 0 ? "0" : float32(v[i]));
  return out;
}

std::string format_k(double k) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", k);
  return buf;
}

}  // namespace

std::string format_offline_report(const evaluation_report& r) {
  SEDLOSS_CHECK(r.has_offline,
                "--report: the reference's report needs the stored pixels (--accumulator exact)");
  const metrics::offline_report& o = r.offline;
  using metrics::inlier_rule;
  using metrics::uncertainty_kind;
  std::string out;
  const bool confidence = o.kind == uncertainty_kind::confidence;
  const bool sigma = o.kind == uncertainty_kind::sigma;
  if (!confidence && o.options.rule != inlier_rule::none) {
    out += o.options.rule == inlier_rule::soft
               ? "inliers def: epe< mu+ " + format_k(o.options.inlier_k) + "sigma\n"
               : "inliers def: epe< " + format_k(o.options.inlier_k) + "\n";
    char pct[64];
    std::snprintf(pct, sizeof pct, "inliers pct: %.4f\n", o.inlier_fraction);
    out += pct;
  }

  table global{"Global statistic", {"name", "mean", "std"}, {}};
  const auto ms_row = [&](const std::string& name, const metrics::mean_std& m) {
    global.rows.push_back({name, round32(m.mean, 4), round32(m.std, 4)});
  };
  const std::vector<std::string> d1_row{"D1", round64(o.d1, 6), "-"};
  if (sigma) {
    ms_row("EPE", o.error);
    ms_row("S", o.uncertainty);
    global.rows.push_back(d1_row);
    ms_row("|EPE-S|", o.ape);
    global.rows.push_back({"|EPE-S|(mid)", round32(o.ape_median, 4), "-"});
  } else if (confidence) {
    ms_row("signed_error", o.signed_error);
    ms_row("abs_error", o.error);
    ms_row("conf_est", o.uncertainty);
    global.rows.push_back(d1_row);
  } else {
    ms_row("signed EPE", o.signed_error);
    ms_row("EPE", o.error);
    global.rows.push_back(d1_row);
    ms_row("EPE(in)", o.error_inliers);
    global.rows.push_back({"D1(in)", round64(o.d1_inliers, 6), "-"});
  }
  out += global.render();

  table auc{"AUC statistic", {"sort by", "AUC(EPE)", "AUC(D1)", "coef"}, {}};
  auc.rows.push_back(
      {"gt_error", float64(o.auc_opt), float64(o.auc_d1_opt), round32(o.coef_opt, 4)});
  if (o.kind != uncertainty_kind::none)
    auc.rows.push_back(
        {sigma ? "s" : "conf", float64(o.auc_est), float64(o.auc_d1_est), round32(o.coef_est, 4)});
  out += auc.render();

  table keys{"keypoints statistic", {"%", "EPE"}, {}};
  std::vector<std::vector<std::string>> columns{{}, keypoint_column(o.key_error)};
  for (double p : o.percent) columns[0].push_back(float64(p));
  if (o.kind != uncertainty_kind::none) {
    keys.header.push_back(sigma ? "S" : "Conf");
    columns.push_back(keypoint_column(o.key_uncertainty));
  }
  if (sigma) {
    keys.header.push_back("EPE(inliers)");
    columns.push_back(keypoint_column(o.key_error_inliers));
    keys.header.push_back("S(inliers)");
    columns.push_back(keypoint_column(o.key_uncertainty_inliers));
  }
  for (std::size_t i = 0; i < columns[0].size(); ++i) {
    std::vector<std::string> row;
    for (const auto& c : columns) row.push_back(c[i]);
    keys.rows.push_back(row);
  }
  out += keys.render();
  if (!sigma) return out;

  table svp{"S vs. Prediction", {"Thres", "% of px", "EPE"}, {}};
  svp.rows.push_back({"all", percent_of(1.0), round32(o.error.mean, 4)});
  for (std::size_t k = 0; k < o.multiples.size(); ++k)
    svp.rows.push_back({"<= " + format_k(o.multiples[k]) + "s", percent_of(o.within_fraction[k]),
                        round32(o.within_epe[k], 4)});
  out += svp.render();

  table precision{"Precision statistic",
                  {"Thres", "% of px", "abs_error_avg", "abs_error_std", "s_avg", "s_std"},
                  {}};
  precision.rows.push_back({"all", percent_of(1.0), round32(o.error.mean, 4),
                            round32(o.error.std, 4), round32(o.uncertainty.mean, 4),
                            round32(o.uncertainty.std, 4)});
  for (const auto& p : o.precision)
    precision.rows.push_back({" |epe - epe_miu| < " + format_k(p.t) + " epe_std",
                              percent_of(p.fraction), round32(p.error.mean, 4),
                              round32(p.error.std, 4), round32(p.sigma.mean, 4),
                              round32(p.sigma.std, 4)});
  out += precision.render();
  return out;
}

void write_offline_report(const std::string& path, const evaluation_report& r) {
  io::write_file_atomically(path, format_offline_report(r));
}

}  // namespace sedloss::evaluation
