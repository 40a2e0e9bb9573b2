/// \file torch_bindings.cpp
/// `sedloss._C`: the LibTorch adapter (adapters/torch, sedloss/torch/sed_loss.hpp) for Python.
/// Tensors pass in and out directly (torch's pybind11 casters from <torch/extension.h>); the
/// results keep the adapter's autograd nodes, whose backward is the library's analytic gradient.
/// The only translation unit of the module that includes torch (the metrics are in
/// metrics_bindings.cpp).
///
/// Errors: the adapter's TORCH_CHECK failures (c10::Error) become ValueError without the C++
/// backtrace; the core's sedloss::invalid_argument becomes ValueError through pybind11's
/// std::invalid_argument translation. The Python layer (sedloss/_checks.py) has already named
/// the argument for the common mistakes (types, dtypes, shapes, devices).

#include <torch/extension.h>

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "bindings.hpp"
#include "sedloss/torch/sed_loss.hpp"

#ifndef SEDLOSS_VERSION
#error "SEDLOSS_VERSION must be defined by the build (the top CMakeLists.txt project() VERSION)"
#endif

namespace py = pybind11;
namespace sl = sedloss::torch;
using at::Tensor;

namespace {

/// sedloss::reducer over a Python callable that sums a float64 CPU tensor in place across
/// processes (e.g. torch.distributed.all_reduce); called on the thread that runs the loss.
class python_reducer final : public sedloss::reducer {
 public:
  explicit python_reducer(py::object function) : function_(std::move(function)) {}
  python_reducer(const python_reducer&) = delete;
  python_reducer& operator=(const python_reducer&) = delete;
  ~python_reducer() override {
    py::gil_scoped_acquire gil;
    function_ = py::object();
  }
  void all_reduce_sum(double* data, std::size_t count) const override {
    py::gil_scoped_acquire gil;
    const Tensor view = ::torch::from_blob(data, {static_cast<std::int64_t>(count)},
                                           at::TensorOptions().dtype(at::kDouble));
    function_(view);
  }

 private:
  py::object function_;
};

/// The options dictionary built by sedloss/loss.py (keys = SEDLossOptions' names).
sl::SEDLossOptions make_options(const py::dict& options) {
  sl::SEDLossOptions o;
  for (const auto& item : options) {
    const std::string key = py::cast<std::string>(item.first);
    const py::handle value = item.second;
    if (key == "loss_type")
      o.loss_type(py::cast<std::string>(value));
    else if (key == "n_bins")
      o.n_bins(py::cast<std::int64_t>(value));
    else if (key == "bin_scale")
      o.bin_scale(py::cast<std::string>(value));
    else if (key == "alpha_max")
      o.alpha_max(py::cast<double>(value));
    else if (key == "lambda1")
      o.lambda1(py::cast<double>(value));
    else if (key == "lambda2")
      o.lambda2(py::cast<double>(value));
    else if (key == "inliers")
      o.inliers(py::cast<std::string>(value));
    else if (key == "k")
      o.k(py::cast<double>(value));
    else if (key == "weights")
      o.weights(py::cast<std::vector<double>>(value));
    else if (key == "max_disp")
      o.max_disp(py::cast<double>(value));
    else if (key == "detach_centres")
      o.detach_centres(py::cast<bool>(value));
    else if (key == "float32_centres")
      o.float32_centres(py::cast<bool>(value));
    else if (key == "likelihood")
      o.likelihood(py::cast<std::string>(value));
    else if (key == "force_aten")
      o.force_aten(py::cast<bool>(value));
    else if (key == "exact_histograms")
      o.exact_histograms(py::cast<bool>(value));
    else if (key == "lambda_auc")
      o.lambda_auc(py::cast<double>(value));
    else if (key == "auc_points")
      o.auc_points(py::cast<std::int64_t>(value));
    else if (key == "auc_temperature")
      o.auc_temperature(py::cast<double>(value));
    else if (key == "reducer") {
      if (!value.is_none())
        o.reducer(std::make_shared<python_reducer>(py::reinterpret_borrow<py::object>(value)));
    } else {
      throw py::value_error("sedloss: unknown option '" + key + "'");
    }
  }
  return o;
}

/// Runs `f`, turning the adapter's c10::Error into ValueError (message without the backtrace).
template <class F>
auto checked(F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const c10::Error& e) {
    throw py::value_error(e.what_without_backtrace());
  }
}

py::dict pixel_set_dict(const sl::PixelSetStats& p) {
  py::dict d;
  d["count"] = p.count;
  d["mean_nll"] = p.mean_nll;
  d["mean_distance"] = p.mean_distance;
  d["mean_log_sigma"] = p.mean_log_sigma;
  d["mean_error"] = p.mean_error;
  d["std_error"] = p.std_error;
  d["std_sigma"] = p.std_sigma;
  return d;
}

/// One scale's detached statistics as a dict of 0-d float64 tensors.
py::dict stats_dict(const sl::ScaleStats& s) {
  py::dict d;
  d["loss"] = s.loss;
  d["nll"] = s.nll;
  d["kl"] = s.kl;
  d["inlier_fraction"] = s.inlier_fraction;
  d["mean"] = s.mean;
  d["std"] = s.std;
  d["soft_auc"] = s.soft_auc;
  d["valid"] = pixel_set_dict(s.valid);
  d["inliers"] = pixel_set_dict(s.inliers);
  return d;
}

Tensor or_undefined(const c10::optional<Tensor>& t) { return t.has_value() ? *t : Tensor(); }

py::tuple sed_loss(const std::vector<Tensor>& disp, const std::vector<Tensor>& log_sigma,
                   const Tensor& gt, const c10::optional<Tensor>& mask, const py::dict& options) {
  const sl::SEDLossOptions o = make_options(options);
  sl::SEDLossOutput out;
  {
    // Without a Python reducer nothing below touches Python objects.
    std::unique_ptr<py::gil_scoped_release> release;
    if (!o.reducer()) release = std::make_unique<py::gil_scoped_release>();
    out = checked([&] {
      sl::SEDLossImpl criterion(o);
      return criterion.forward(disp, log_sigma, gt, or_undefined(mask));
    });
  }
  py::list scales;
  for (const sl::ScaleStats& s : out.scales) scales.append(stats_dict(s));
  return py::make_tuple(out.total, scales);
}

py::tuple sed_loss_scale(const Tensor& pred, const c10::optional<Tensor>& log_sigma,
                         const Tensor& gt, const c10::optional<Tensor>& mask,
                         const py::dict& options) {
  const sl::SEDLossOptions o = make_options(options);
  sl::ScaleOutput out;
  {
    std::unique_ptr<py::gil_scoped_release> release;
    if (!o.reducer()) release = std::make_unique<py::gil_scoped_release>();
    out = checked([&] {
      return sl::sed_loss_scale(pred, or_undefined(log_sigma), gt, o, or_undefined(mask));
    });
  }
  return py::make_tuple(out.loss, stats_dict(out.stats));
}

}  // namespace

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.doc() = "sedloss: the SEDNet loss (CVPR 2023) with analytic gradients, and stereo metrics";
  m.attr("__version__") = SEDLOSS_VERSION;

  m.def("sed_loss", &sed_loss, py::arg("disp"), py::arg("log_sigma"), py::arg("gt"),
        py::arg("mask"), py::arg("options"),
        "Multi-scale SEDNet loss (sedloss::torch::SEDLoss): (total, [per-scale stats])");
  m.def("sed_loss_scale", &sed_loss_scale, py::arg("pred"), py::arg("log_sigma"), py::arg("gt"),
        py::arg("mask"), py::arg("options"),
        "One scale (sedloss::torch::sed_loss_scale): (loss, stats)");
  m.def(
      "soft_histogram",
      [](const Tensor& x, const Tensor& centres, double lambda1, double lambda2,
         const c10::optional<Tensor>& mask, bool force_aten) {
        py::gil_scoped_release release;
        return checked([&] {
          return sl::soft_histogram(x, centres, lambda1, lambda2, or_undefined(mask), force_aten);
        });
      },
      py::arg("x"), py::arg("centres"), py::arg("lambda1"), py::arg("lambda2"), py::arg("mask"),
      py::arg("force_aten"));
  m.def(
      "kl_divergence",
      [](const Tensor& p, const Tensor& q, bool force_aten) {
        py::gil_scoped_release release;
        return checked([&] { return sl::kl_divergence(p, q, force_aten); });
      },
      py::arg("p"), py::arg("q"), py::arg("force_aten"));
  m.def(
      "laplace_nll",
      [](const Tensor& error, const Tensor& log_sigma, const c10::optional<Tensor>& mask,
         bool force_aten) {
        py::gil_scoped_release release;
        return checked(
            [&] { return sl::laplace_nll(error, log_sigma, or_undefined(mask), force_aten); });
      },
      py::arg("error"), py::arg("log_sigma"), py::arg("mask"), py::arg("force_aten"));

  m.def(
      "ape_loss",
      [](const Tensor& pred, const Tensor& log_sigma, const Tensor& gt,
         const c10::optional<Tensor>& mask, double max_disp, bool force_aten) {
        py::gil_scoped_release release;
        return checked([&] {
          return sl::ape_loss(pred, log_sigma, gt, or_undefined(mask), max_disp, force_aten);
        });
      },
      py::arg("pred"), py::arg("log_sigma"), py::arg("gt"), py::arg("mask"), py::arg("max_disp"),
      py::arg("force_aten"));
  m.def(
      "soft_auc",
      [](const Tensor& pred, const Tensor& log_sigma, const Tensor& gt,
         const c10::optional<Tensor>& mask, std::int64_t points, double temperature,
         double max_disp, bool force_aten) {
        py::gil_scoped_release release;
        return checked([&] {
          return sl::soft_auc(pred, log_sigma, gt, or_undefined(mask), points, temperature,
                              max_disp, force_aten);
        });
      },
      py::arg("pred"), py::arg("log_sigma"), py::arg("gt"), py::arg("mask"), py::arg("points"),
      py::arg("temperature"), py::arg("max_disp"), py::arg("force_aten"));

  sedloss::python::bind_metrics(m);
}
