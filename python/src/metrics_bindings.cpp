/// \file metrics_bindings.cpp
/// The evaluation metrics of `sedloss._C` on numpy arrays: one image or a set of files through
/// the evaluation library behind sedloss-eval (sedloss/evaluation/evaluation.hpp), whose JSON
/// the Python layer parses (so the keys are those of `sedloss-eval --json`, tools/README.md), and
/// the dataset accumulator (sedloss/metrics/accumulator.hpp) with its byte serialisation.
/// No torch here: this translation unit compiles in seconds.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "bindings.hpp"
#include "sedloss/error.hpp"
#include "sedloss/evaluation/evaluation.hpp"
#include "sedloss/metrics/accumulator.hpp"

namespace py = pybind11;
namespace ev = sedloss::evaluation;
namespace mt = sedloss::metrics;

namespace sedloss::python {

namespace {

template <class T>
using array = py::array_t<T, py::array::c_style | py::array::forcecast>;

mt::uncertainty_kind parse_kind(const std::string& kind) {
  if (kind == "none") return mt::uncertainty_kind::none;
  if (kind == "sigma") return mt::uncertainty_kind::sigma;
  if (kind == "log_sigma") return mt::uncertainty_kind::log_sigma;
  if (kind == "confidence") return mt::uncertainty_kind::confidence;
  throw py::value_error("kind must be 'sigma', 'log_sigma' or 'confidence', got '" + kind + "'");
}

mt::accumulator_mode parse_mode(const std::string& mode) {
  if (mode == "exact") return mt::accumulator_mode::exact;
  if (mode == "histogram") return mt::accumulator_mode::histogram;
  throw py::value_error("mode must be 'exact' or 'histogram', got '" + mode + "'");
}

/// A one-channel map: the last axis is the width, the others are stacked into the height.
io::image<float> to_image(const array<float>& a) {
  io::image<float> img;
  const auto n = static_cast<std::size_t>(a.size());
  const std::size_t width = a.ndim() >= 1 ? static_cast<std::size_t>(a.shape(a.ndim() - 1)) : 1;
  img.width = static_cast<int>(width);
  img.height = width > 0 ? static_cast<int>(n / width) : 0;
  img.channels = 1;
  img.data.assign(a.data(), a.data() + n);
  return img;
}

ev::evaluation_options make_options(const std::string& kind, double max_disp,
                                    const std::string& mode) {
  ev::evaluation_options o;
  o.accumulator.kind = parse_kind(kind);
  o.accumulator.mode = parse_mode(mode);
  if (!(max_disp > 0.0))
    throw py::value_error("max_disp must be positive, got " + std::to_string(max_disp));
  o.accumulator.metrics.max_disp = max_disp;
  return o;
}

/// One image in memory, evaluated as `sedloss-eval` evaluates one file triple.
std::string evaluate_arrays(const array<float>& disp, const array<float>& gt,
                            const std::optional<array<float>>& uncertainty, const std::string& kind,
                            double max_disp, const std::string& mode) {
  ev::evaluator e(make_options(uncertainty ? kind : "none", max_disp, mode));
  io::image<float> d = to_image(disp), g = to_image(gt);
  io::image<float> u = uncertainty ? to_image(*uncertainty) : io::image<float>{};
  py::gil_scoped_release release;
  e.add("image", std::move(d), std::move(g), std::move(u));
  return ev::to_json(e.report(), /*per_image=*/false);
}

/// Files, directories (matched by name) or a list file, as `sedloss-eval` reads them.
std::string evaluate_files(const std::string& disp, const std::string& gt,
                           const std::string& uncertainty, const std::string& list_file,
                           const std::string& root, const std::string& kind, double max_disp,
                           const std::string& gt_format, const std::string& crop, bool per_image,
                           const std::string& mode) {
  const bool has_uncertainty = !uncertainty.empty() || !list_file.empty();
  ev::evaluation_options o = make_options(has_uncertainty ? kind : "none", max_disp, mode);
  o.per_image = per_image;
  if (!crop.empty()) o.crop = ev::parse_crop(crop);
  const io::disparity_format format = io::parse_disparity_format(gt_format);
  py::gil_scoped_release release;
  const std::vector<ev::input_files> inputs = list_file.empty()
                                                  ? ev::match_inputs(disp, gt, uncertainty)
                                                  : ev::read_list_file(list_file, root);
  // A list without a third column has no uncertainty: evaluate it as such.
  bool any_uncertainty = false;
  for (const auto& in : inputs) any_uncertainty = any_uncertainty || !in.uncertainty.empty();
  if (!any_uncertainty) o.accumulator.kind = mt::uncertainty_kind::none;
  ev::evaluator e(o);
  for (const auto& in : inputs)
    e.add_files(in.name, in.prediction, in.ground_truth, in.uncertainty, format);
  return ev::to_json(e.report(), per_image);
}

template <class T>
void add_arrays(mt::accumulator& acc, const array<T>& disp, const array<T>& gt,
                const std::optional<array<T>>& uncertainty,
                const std::optional<array<std::uint8_t>>& mask) {
  const span<const T> u = uncertainty ? span<const T>(uncertainty->data(),
                                                      static_cast<std::size_t>(uncertainty->size()))
                                      : span<const T>();
  const mask_view m =
      mask ? mask_view(mask->data(), static_cast<std::size_t>(mask->size())) : mask_view();
  py::gil_scoped_release release;
  acc.add<T>(span<const T>(disp.data(), static_cast<std::size_t>(disp.size())),
             span<const T>(gt.data(), static_cast<std::size_t>(gt.size())), u, m);
}

std::string accumulator_json(const mt::accumulator& acc) {
  ev::evaluation_report r;
  r.kind = acc.options().kind;
  r.mode = acc.options().mode;
  r.max_disp = acc.options().metrics.max_disp;
  {
    py::gil_scoped_release release;
    r.pooled = acc.report();
  }
  return ev::to_json(r, /*per_image=*/false);
}

const char* kind_name(mt::uncertainty_kind k) {
  switch (k) {
    case mt::uncertainty_kind::sigma:
      return "sigma";
    case mt::uncertainty_kind::log_sigma:
      return "log_sigma";
    case mt::uncertainty_kind::confidence:
      return "confidence";
    default:
      return "none";
  }
}

}  // namespace

void bind_metrics(py::module_& m) {
  // sedloss::invalid_argument derives from std::invalid_argument (ValueError in pybind11).
  py::register_local_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const sedloss::io_error& e) {
      PyErr_SetString(PyExc_OSError, e.what());
    }
  });

  m.def("evaluate_arrays", &evaluate_arrays, py::arg("disp"), py::arg("gt"), py::arg("uncertainty"),
        py::arg("kind"), py::arg("max_disp"), py::arg("mode"),
        "One image through sedloss::evaluation::evaluator; returns the JSON of sedloss-eval");
  m.def("evaluate_files", &evaluate_files, py::arg("disp"), py::arg("gt"), py::arg("uncertainty"),
        py::arg("list_file"), py::arg("root"), py::arg("kind"), py::arg("max_disp"),
        py::arg("gt_format"), py::arg("crop"), py::arg("per_image"), py::arg("mode"),
        "Files as sedloss-eval reads them; returns its JSON");

  py::class_<mt::accumulator>(m, "Accumulator")
      .def(py::init(
               [](const std::string& mode, const std::string& kind, double max_disp, int key_bits) {
                 mt::accumulator_options o = make_options(kind, max_disp, mode).accumulator;
                 o.key_bits = key_bits;
                 return mt::accumulator(o);
               }),
           py::arg("mode"), py::arg("kind"), py::arg("max_disp"), py::arg("key_bits"))
      .def("add_float32", &add_arrays<float>, py::arg("disp"), py::arg("gt"),
           py::arg("uncertainty"), py::arg("mask"))
      .def("add_float64", &add_arrays<double>, py::arg("disp"), py::arg("gt"),
           py::arg("uncertainty"), py::arg("mask"))
      .def("merge", &mt::accumulator::merge, py::arg("other"))
      .def("report_json", &accumulator_json)
      .def("serialize",
           [](const mt::accumulator& a) {
             const std::vector<std::uint8_t> bytes = a.serialize();
             return py::bytes(reinterpret_cast<const char*>(bytes.data()), bytes.size());
           })
      .def_static("deserialize",
                  [](const py::bytes& bytes) {
                    const std::string s = bytes;
                    return mt::accumulator::deserialize(span<const std::uint8_t>(
                        reinterpret_cast<const std::uint8_t*>(s.data()), s.size()));
                  })
      .def_property_readonly("pixel_count", &mt::accumulator::pixel_count)
      .def_property_readonly("mode",
                             [](const mt::accumulator& a) {
                               return a.options().mode == mt::accumulator_mode::exact ? "exact"
                                                                                      : "histogram";
                             })
      .def_property_readonly("kind",
                             [](const mt::accumulator& a) { return kind_name(a.options().kind); })
      .def_property_readonly("max_disp",
                             [](const mt::accumulator& a) { return a.options().metrics.max_disp; })
      .def_property_readonly("key_bits",
                             [](const mt::accumulator& a) { return a.options().key_bits; });
}

}  // namespace sedloss::python
