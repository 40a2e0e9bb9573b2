#pragma once
/// \file fwd.hpp
/// Forward declarations of the core types; includes nothing.

namespace sedloss {

template <class T>
class span;
class invalid_argument;
class io_error;
struct reducer;

enum class bin_schedule;
struct bin_options;
struct centre_gradient;
struct soft_histogram_options;
struct moments;
struct moments_vjp;
enum class likelihood;
struct nll_value;
enum class inlier_rule;
struct inlier_options;
enum class loss_type;
struct sed_loss_options;
struct scale_breakdown;
struct multi_scale_breakdown;

}  // namespace sedloss
