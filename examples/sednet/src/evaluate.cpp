#include "evaluate.hpp"

#include <iostream>

#include "checkpoint.hpp"
#include "inference.hpp"

namespace sednet {

int run_eval(const eval_options& o) {
  configure_threads(o.threads);
  const torch::Device device = resolve_device(o.net.device);
  const double zoom = default_zoom(o.dataset, o.zoom);
  GwcNet model = load_network(o.net, zoom, o.loadckpt, o.random_weights, "eval");
  model->to(device);
  LafNet laf = o.laf_ckpt.empty() ? LafNet(nullptr) : load_lafnet(o.laf_ckpt);
  if (!laf.is_empty()) laf->to(device);
  std::cout << "sednet eval: " << describe(model->config()) << " on " << device.str() << std::endl;
  const evaluation_summary s = evaluate_test_set(o, model, laf.is_empty() ? nullptr : &laf);
  write_evaluation(o.out, s);
  if (!o.report.empty()) sedloss::evaluation::write_offline_report(o.report, s.report);
  std::cout << sedloss::evaluation::format_table(s.report);
  if (s.report.pooled.has_sigma)
    std::cout << "AUC of a random uncertainty (expected): " << s.auc_random << "\n";
  std::cout << "wrote " << o.out << "/metrics.json, metrics.csv, plots/, images/" << std::endl;
  if (!o.save_test.empty()) {
    const auto kind = uncertainty_of(model, !laf.is_empty());
    std::cout << "wrote the predictions to " << o.save_test << "; evaluate them again with\n"
              << "  sedloss-eval --list " << o.save_test << "/list.txt --root " << o.save_test
              << " --gt-format npy --max-disp " << model->config().maxdisp
              << (kind == sedloss::metrics::uncertainty_kind::log_sigma ? " --uncert-kind log_sigma"
                  : kind == sedloss::metrics::uncertainty_kind::confidence
                      ? " --uncert-kind confidence"
                      : "")
              << std::endl;
  }
  return 0;
}

}  // namespace sednet
