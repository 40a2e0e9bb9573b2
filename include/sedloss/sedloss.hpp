#pragma once
/// \file sedloss.hpp
/// Umbrella header: the losses and the metrics (standard library only). Opt-in glue lives in
/// sedloss/interop/ (Eigen, xtensor) and adapters/torch; the testing header is separate.

#include "sedloss/error.hpp"
#include "sedloss/losses/ape.hpp"
#include "sedloss/losses/bins.hpp"
#include "sedloss/losses/inliers.hpp"
#include "sedloss/losses/kl_divergence.hpp"
#include "sedloss/losses/moments.hpp"
#include "sedloss/losses/nll.hpp"
#include "sedloss/losses/option_names.hpp"
#include "sedloss/losses/reducer.hpp"
#include "sedloss/losses/sed_loss.hpp"
#include "sedloss/losses/soft_auc.hpp"
#include "sedloss/losses/soft_histogram.hpp"
#include "sedloss/metrics/metrics.hpp"
#include "sedloss/view.hpp"
