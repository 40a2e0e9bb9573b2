#include "evaluate.hpp"

#include <iostream>

#include "checkpoint.hpp"
#include "inference.hpp"

namespace sednet {

int run_eval(const eval_options& o) {
  configure_threads(o.threads);
  const double zoom = default_zoom(o.dataset, o.zoom);
  GwcNet model = make_model(o.net, zoom);
  if (!o.loadckpt.empty()) load_model_weights(*model, o.loadckpt);
  model->eval();
  LafNet laf = o.laf_ckpt.empty() ? LafNet(nullptr) : load_lafnet(o.laf_ckpt);
  const evaluation_summary s = evaluate_test_set(o, model, laf.is_empty() ? nullptr : &laf);
  write_evaluation(o.out, s);
  std::cout << sedloss::evaluation::format_table(s.report);
  if (s.report.pooled.has_sigma)
    std::cout << "AUC of a random uncertainty (expected): " << s.auc_random << "\n";
  std::cout << "wrote " << o.out << "/metrics.json, metrics.csv, plots/, images/" << std::endl;
  return 0;
}

}  // namespace sednet
