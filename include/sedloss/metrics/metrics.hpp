#pragma once
/// \file metrics.hpp
/// All of sedloss::metrics (header-only, standard library only).

#include "sedloss/metrics/accumulator.hpp"
#include "sedloss/metrics/calibration.hpp"
#include "sedloss/metrics/common.hpp"
#include "sedloss/metrics/density_curve.hpp"
#include "sedloss/metrics/disparity_errors.hpp"
#include "sedloss/metrics/distribution_match.hpp"
#include "sedloss/metrics/offline_report.hpp"
#include "sedloss/metrics/ranking.hpp"
#include "sedloss/metrics/report.hpp"
#include "sedloss/metrics/sparsification.hpp"
#include "sedloss/metrics/uncertainty_errors.hpp"
