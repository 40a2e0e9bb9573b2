#include "checkpoint.hpp"

#include <ATen/CPUGeneratorImpl.h>
#include <ATen/core/Generator.h>
#include <caffe2/serialize/inline_container.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <map>
#include <mutex>
#include <sedloss/error.hpp>
#include <sedloss/io/atomic_write.hpp>
#include <sstream>

#include "torch_save_reader.hpp"
#include "unpickler.hpp"
#include "zip_archive.hpp"

namespace sednet {

namespace {

namespace fs = std::filesystem;
using named_tensors = std::vector<std::pair<std::string, torch::Tensor>>;

constexpr const char* training_state_format = "sednet-training-state-1";

std::string quoted_file(const std::string& path) { return "file '" + path + "'"; }

// c10::Error messages end with a C++ backtrace; keep the first line only.
std::string first_line(const std::exception& e) {
  const auto* c10_error = dynamic_cast<const c10::Error*>(&e);
  std::string message = c10_error != nullptr ? c10_error->what_without_backtrace() : e.what();
  const auto newline = message.find('\n');
  return newline == std::string::npos ? message : message.substr(0, newline);
}

void collect_state(const torch::nn::Module& module, const std::string& prefix, named_tensors& out) {
  for (const auto& p : module.named_parameters(/*recurse=*/false)) {
    if (p.value().defined()) out.emplace_back(prefix + p.key(), p.value());
  }
  for (const auto& b : module.named_buffers(/*recurse=*/false)) {
    if (b.value().defined()) out.emplace_back(prefix + b.key(), b.value());
  }
  for (const auto& child : module.named_children())
    collect_state(*child.value(), prefix + child.key() + ".", out);
}

torch::ScalarType storage_dtype(const std::string& name) {
  static const std::map<std::string, torch::ScalarType> types = {
      {"Float", torch::kFloat},       {"Double", torch::kDouble}, {"Half", torch::kHalf},
      {"BFloat16", torch::kBFloat16}, {"Long", torch::kLong},     {"Int", torch::kInt},
      {"Short", torch::kShort},       {"Char", torch::kChar},     {"Byte", torch::kByte},
      {"Bool", torch::kBool}};
  return types.at(name);  // the unpickler only lets these names through
}

// A CPU tensor from a validated record: a contiguous copy of the view. The storage bytes are
// used in place when they are aligned for the element type, otherwise copied first.
torch::Tensor materialise(const torch_save::tensor_record& r, const std::string& where) {
  try {
    const auto options = torch::TensorOptions().dtype(storage_dtype(r.tensor.dtype));
    const std::size_t element = torch_save::element_size(r.tensor.dtype);
    torch::Tensor storage;
    if (reinterpret_cast<std::uintptr_t>(r.storage) % element == 0 && r.storage != nullptr) {
      storage = torch::from_blob(const_cast<unsigned char*>(r.storage), {r.tensor.storage_numel},
                                 options);
    } else {
      storage = torch::empty({r.tensor.storage_numel}, options);
      if (r.storage_bytes > 0) std::memcpy(storage.data_ptr(), r.storage, r.storage_bytes);
    }
    return storage.as_strided(r.tensor.sizes, r.tensor.strides, r.tensor.offset)
        .clone(at::MemoryFormat::Contiguous);
  } catch (const c10::Error& e) {
    throw sedloss::io_error(where + ": tensor '" + r.name + "' cannot be created (" +
                            first_line(e) + ")");
  }
}

named_tensors generic_dict_to_tensors(const c10::IValue& value, const std::string& origin) {
  if (!value.isGenericDict()) throw sedloss::io_error(origin + ": 'model' is not a dict");
  named_tensors out;
  for (const auto& entry : value.toGenericDict()) {
    if (!entry.key().isString() || !entry.value().isTensor()) {
      throw sedloss::io_error(origin + ": 'model' holds a non-tensor entry");
    }
    out.emplace_back(entry.key().toStringRef(), entry.value().toTensor());
  }
  return out;
}

// The pickle side of torch.save for plain data: protocol 2, no memo (the data has no cycles or
// sharing), one storage per tensor.
class torch_save_pickler {
 public:
  void value(const c10::IValue& v, const std::string& key) {
    if (v.isBool()) {
      out_ += v.toBool() ? '\x88' : '\x89';
    } else if (v.isInt()) {
      integer(v.toInt());
    } else if (v.isDouble()) {
      out_ += 'G';
      uint64_t bits;
      const double d = v.toDouble();
      std::memcpy(&bits, &d, 8);
      for (int i = 7; i >= 0; --i)
        out_ += static_cast<char>((bits >> (8 * i)) & 0xff);  // big-endian
    } else if (v.isString()) {
      string(v.toStringRef());
    } else if (v.isTensor()) {
      tensor(v.toTensor());
    } else if (v.isGenericDict()) {
      global("collections", "OrderedDict");
      out_ += ")R";
      const auto dict = v.toGenericDict();
      if (dict.size() == 0) return;
      out_ += '(';
      for (const auto& entry : dict) {
        SEDLOSS_CHECK(entry.key().isString() && entry.value().isTensor(),
                      "save_torch_dict: entry '" << key << "' must map strings to tensors");
        string(entry.key().toStringRef());
        tensor(entry.value().toTensor());
      }
      out_ += 'u';
    } else {
      SEDLOSS_CHECK(false,
                    "save_torch_dict: entry '" << key << "' has unsupported type " << v.tagKind());
    }
  }
  void string(const std::string& s) {
    out_ += 'X';
    u32(static_cast<uint32_t>(s.size()));
    out_ += s;
  }
  void begin_dict() { out_ += "\x80\x02}("; }
  void end_dict() { out_ += "u."; }
  const std::string& bytes() const { return out_; }
  const std::vector<torch::Tensor>& storages() const { return storages_; }

 private:
  void u32(uint32_t n) {
    for (int i = 0; i < 4; ++i) out_ += static_cast<char>((n >> (8 * i)) & 0xff);
  }
  void integer(int64_t n) {
    if (n >= 0 && n < 256) {
      out_ += 'K';
      out_ += static_cast<char>(n);
    } else if (n >= INT32_MIN && n <= INT32_MAX) {
      out_ += 'J';
      u32(static_cast<uint32_t>(static_cast<int32_t>(n)));
    } else {
      out_ += "\x8a\x08";  // LONG1, 8 bytes little-endian two's complement
      const auto bits = static_cast<uint64_t>(n);
      for (int i = 0; i < 8; ++i) out_ += static_cast<char>((bits >> (8 * i)) & 0xff);
    }
  }
  void int_tuple(at::IntArrayRef values) {
    if (values.empty()) {
      out_ += ')';
      return;
    }
    out_ += '(';
    for (int64_t x : values) integer(x);
    out_ += 't';
  }
  void global(const std::string& module, const std::string& name) {
    out_ += "c" + module + "\n" + name + "\n";
  }
  void tensor(const torch::Tensor& t) {
    const torch::Tensor data =
        t.detach().to(torch::kCPU).contiguous().clone();  // own, exact-size storage
    const std::string key = std::to_string(storages_.size());
    storages_.push_back(data);
    global("torch._utils", "_rebuild_tensor_v2");
    out_ += "((";  // args, then the persistent id ('storage', type, key, location, numel)
    string("storage");
    global("torch", storage_name(data.scalar_type()));
    string(key);
    string("cpu");
    integer(data.numel());
    out_ += "tQ";
    integer(0);
    int_tuple(data.sizes());
    int_tuple(data.strides());
    out_ += '\x89';  // requires_grad = False
    global("collections", "OrderedDict");
    out_ += ")RtR";
  }
  static std::string storage_name(torch::ScalarType type) {
    switch (type) {
      case torch::kFloat:
        return "FloatStorage";
      case torch::kDouble:
        return "DoubleStorage";
      case torch::kHalf:
        return "HalfStorage";
      case torch::kBFloat16:
        return "BFloat16Storage";
      case torch::kLong:
        return "LongStorage";
      case torch::kInt:
        return "IntStorage";
      case torch::kShort:
        return "ShortStorage";
      case torch::kChar:
        return "CharStorage";
      case torch::kByte:
        return "ByteStorage";
      case torch::kBool:
        return "BoolStorage";
      default:
        SEDLOSS_CHECK(false, "save_torch_dict: unsupported tensor dtype " << type);
    }
    return {};
  }

  std::string out_;
  std::vector<torch::Tensor> storages_;
};

c10::Dict<std::string, at::Tensor> tensors_to_dict(const torch::nn::Module& model,
                                                   const std::string& prefix = "") {
  c10::Dict<std::string, at::Tensor> dict;
  for (const auto& [name, tensor] : state_dict(model))
    dict.insert(prefix + name, tensor.detach().cpu().clone());
  return dict;
}

// The architecture entries of a sednet checkpoint. Any of them may be absent (the reference's
// files); one of the wrong type is an error, not a silent default.
checkpoint_info info_from_scalars(const std::vector<std::pair<std::string, pickle::value>>& scalars,
                                  const std::string& where) {
  checkpoint_info info;
  using kind = pickle::value::kind;
  auto wrong = [&](const std::string& key, const char* expected, const pickle::value& v) {
    throw sedloss::io_error(where + ": entry '" + key + "' is a " + v.type_name() + ", expected " +
                            expected);
  };
  for (const auto& entry : scalars) {
    const std::string& key = entry.first;
    const pickle::value& v = entry.second;
    auto text = [&](std::string& out) {
      if (v.type != kind::string) wrong(key, "a string", v);
      out = v.text;
    };
    auto integer = [&](int64_t& out) {
      if (v.type != kind::integer) wrong(key, "an int", v);
      out = v.integer;
    };
    auto real = [&](double& out) {
      if (v.type == kind::integer)
        out = static_cast<double>(v.integer);
      else if (v.type == kind::floating)
        out = v.floating;
      else
        wrong(key, "a number", v);
    };
    if (key == "arch") text(info.model);
    if (key == "width_divisor") integer(info.width_divisor);
    if (key == "maxdisp") integer(info.maxdisp);
    if (key == "dropout") real(info.dropout);
    if (key == "loss_type") text(info.loss_type);
    if (key == "n_bins") integer(info.n_bins);
    if (key == "bin_scale") text(info.bin_scale);
    if (key == "inliers") real(info.inliers);
    if (key == "mask") text(info.mask);
  }
  return info;
}

// The resume state is a LibTorch archive whose data.pkl holds our format tag as a string.
bool holds_training_state_tag(const zip::archive& archive) {
  const std::string tag = training_state_format;
  for (const zip::entry& e : archive.entries()) {
    const auto slash = e.name.find('/');
    if (slash == std::string::npos || e.name.substr(slash + 1) != "data.pkl") continue;
    const zip::record_bytes b = archive.read(e, std::uint64_t{1} << 20);
    const std::string text(reinterpret_cast<const char*>(b.data), b.size);
    if (text.find(tag) != std::string::npos) return true;
  }
  return false;
}

std::string shape_string(at::IntArrayRef sizes) {
  std::ostringstream s;
  s << sizes;
  return s.str();
}

}  // namespace

std::vector<std::pair<std::string, torch::Tensor>> state_dict(const torch::nn::Module& module) {
  named_tensors out;
  collect_state(module, "", out);
  return out;
}

std::vector<std::pair<std::string, torch::Tensor>> read_torch_save_state_dict(
    const std::string& path, const std::string& key) {
  const std::string where = "read_torch_save_state_dict: " + quoted_file(path);
  const torch_save::state_dict_records records =
      torch_save::read_state_dict_records(zip::read_file(path, where), key, where);
  named_tensors out;
  out.reserve(records.tensors.size());
  for (const auto& r : records.tensors) out.emplace_back(r.name, materialise(r, where));
  return out;
}

void assign_state_dict(torch::nn::Module& module,
                       const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                       const std::string& origin) {
  static const std::string parallel_prefix = "module.";
  std::map<std::string, torch::Tensor> given;
  for (const auto& [name, tensor] : tensors) {
    const std::string stripped = name.compare(0, parallel_prefix.size(), parallel_prefix) == 0
                                     ? name.substr(parallel_prefix.size())
                                     : name;
    if (!given.emplace(stripped, tensor).second) {
      throw sedloss::io_error(origin + ": key '" + stripped +
                              "' appears twice (with and without 'module.')");
    }
  }
  const named_tensors expected = state_dict(module);
  std::vector<std::string> missing, unexpected;
  std::map<std::string, bool> known;
  for (const auto& [name, tensor] : expected) {
    known[name] = true;
    if (given.count(name) == 0) missing.push_back(name);
  }
  for (const auto& [name, tensor] : given) {
    if (known.count(name) == 0) unexpected.push_back(name);
  }
  if (!missing.empty() || !unexpected.empty()) {
    auto list = [](const std::vector<std::string>& names) {
      std::string s;
      for (std::size_t i = 0; i < names.size() && i < 5; ++i)
        s += (i ? ", '" : "'") + names[i] + "'";
      if (names.size() > 5) s += ", ... (" + std::to_string(names.size()) + " in all)";
      return s;
    };
    std::string message = origin + ": the state dict does not match the model:";
    if (!missing.empty()) message += " missing keys " + list(missing) + ";";
    if (!unexpected.empty()) message += " unexpected keys " + list(unexpected) + ";";
    throw sedloss::io_error(message + " (a checkpoint of another --model or width?)");
  }
  for (const auto& [name, target] : expected) {
    const torch::Tensor& source = given.at(name);
    if (source.sizes() != target.sizes()) {
      throw sedloss::io_error(origin + ": key '" + name + "' has shape " +
                              shape_string(source.sizes()) + ", the model expects " +
                              shape_string(target.sizes()));
    }
  }
  torch::NoGradGuard no_grad;
  for (const auto& [name, target] : expected) target.copy_(given.at(name));
}

bool is_training_state_file(const std::string& path) {
  try {
    const zip::archive archive(zip::read_file(path, path), path);
    return holds_training_state_tag(archive);
  } catch (const std::exception&) {
    return false;  // not even a zip archive: certainly not our state
  }
}

model_checkpoint read_model_checkpoint(const std::string& path) {
  const std::string where = "read_model_checkpoint: " + quoted_file(path);
  model_checkpoint out;
  try {
    const torch_save::state_dict_records records =
        torch_save::read_state_dict_records(zip::read_file(path, where), "model", where);
    out.info = info_from_scalars(records.scalars, where);
    out.tensors.reserve(records.tensors.size());
    for (const auto& r : records.tensors) out.tensors.emplace_back(r.name, materialise(r, where));
  } catch (const sedloss::io_error&) {
    if (is_training_state_file(path)) {
      const fs::path dir = fs::path(path).parent_path();
      std::string instead;
      for (const char* name : {"final.ckpt", "final.pth"}) {
        if (instead.empty() && fs::exists(dir / name)) instead = (dir / name).string();
      }
      if (instead.empty()) {
        const std::string folder = dir.empty() ? std::string() : dir.string() + "/";
        instead =
            folder + "final.ckpt or " + folder + "checkpoint_XXXXXX.ckpt (LAF-Net runs: .pth)";
      }
      throw sedloss::io_error(where +
                              " is the resume state of `sednet train` (weights, optimizer and "
                              "step, for `train --resume`), not a model checkpoint; give " +
                              instead + " instead");
    }
    throw;
  }
  return out;
}

void load_model_weights(torch::nn::Module& model, const std::string& path) {
  assign_state_dict(model, read_model_checkpoint(path).tensors,
                    "load_model_weights: " + quoted_file(path));
}

void save_torch_dict(const std::string& path,
                     const std::vector<std::pair<std::string, c10::IValue>>& entries) {
  torch_save_pickler pickler;
  pickler.begin_dict();
  for (const auto& [key, v] : entries) {
    pickler.string(key);
    pickler.value(v, key);
  }
  pickler.end_dict();
  std::string bytes;
  {
    caffe2::serialize::PyTorchStreamWriter writer([&bytes](const void* data, std::size_t size) {
      bytes.append(static_cast<const char*>(data), size);
      return size;
    });
    writer.writeRecord("data.pkl", pickler.bytes().data(), pickler.bytes().size());
    writer.writeRecord("byteorder", "little", 6);
    for (std::size_t i = 0; i < pickler.storages().size(); ++i) {
      const torch::Tensor& t = pickler.storages()[i];
      writer.writeRecord("data/" + std::to_string(i), t.data_ptr(), t.nbytes());
    }
    writer.writeEndOfFile();
  }
  sedloss::io::write_file_atomically(path, bytes);
}

void save_model_checkpoint(const std::string& path, torch::nn::Module& model, int64_t epoch,
                           const checkpoint_info& info, bool data_parallel_names) {
  std::vector<std::pair<std::string, c10::IValue>> entries{
      {"epoch", c10::IValue(epoch)},
      {"model", c10::IValue(tensors_to_dict(model, data_parallel_names ? "module." : ""))}};
  if (info.known()) {
    entries.emplace_back("arch", info.model);
    entries.emplace_back("width_divisor", info.width_divisor);
    entries.emplace_back("maxdisp", info.maxdisp);
    entries.emplace_back("dropout", info.dropout);
    if (!info.loss_type.empty()) {
      entries.emplace_back("loss_type", info.loss_type);
      entries.emplace_back("n_bins", info.n_bins);
      entries.emplace_back("bin_scale", info.bin_scale);
      entries.emplace_back("inliers", info.inliers);
      entries.emplace_back("mask", info.mask);
    }
  }
  save_torch_dict(path, entries);
}

void save_state_dict_file(const std::string& path, torch::nn::Module& module) {
  std::vector<std::pair<std::string, c10::IValue>> entries;
  for (const auto& [name, tensor] : state_dict(module)) entries.emplace_back(name, tensor);
  save_torch_dict(path, entries);
}

void save_training_state(const std::string& path, torch::nn::Module& model,
                         torch::optim::Optimizer& optimizer, const TrainingState& state) {
  torch::serialize::OutputArchive archive;
  archive.write("format", c10::IValue(std::string(training_state_format)));
  archive.write("epoch", c10::IValue(state.epoch));
  archive.write("step", c10::IValue(state.step));
  archive.write("extra_json", c10::IValue(state.extra_json));
  archive.write("model", c10::IValue(tensors_to_dict(model)));
  torch::serialize::OutputArchive optimizer_archive;
  optimizer.save(optimizer_archive);
  archive.write("optimizer", optimizer_archive);
  {
    auto generator = at::detail::getDefaultCPUGenerator();
    std::lock_guard<std::mutex> lock(generator.mutex());
    archive.write("rng_cpu", generator.get_state(), /*is_buffer=*/true);
  }
  std::string bytes;
  archive.save_to([&bytes](const void* data, std::size_t size) {
    bytes.append(static_cast<const char*>(data), size);
    return size;
  });
  sedloss::io::write_file_atomically(path, bytes);
}

TrainingState load_training_state(const std::string& path, torch::nn::Module& model,
                                  torch::optim::Optimizer& optimizer) {
  const std::string where = "load_training_state: " + quoted_file(path);
  // LibTorch checks neither CRC-32s nor sizes: verify every record first, then hand LibTorch
  // the very bytes that were verified.
  const zip::archive verified(zip::read_file(path, where), where);
  verified.verify_all();
  TrainingState state;
  try {
    // Onto the model's device: the optimizer state must live where its parameters do.
    const auto parameters = model.parameters();
    const c10::optional<torch::Device> device =
        parameters.empty() ? c10::optional<torch::Device>() : parameters.front().device();
    torch::serialize::InputArchive archive;
    archive.load_from(reinterpret_cast<const char*>(verified.bytes().data()),
                      verified.bytes().size(), device);
    c10::IValue format, epoch, step, extra_json, weights;
    if (!archive.try_read("format", format) || !format.isString() ||
        format.toStringRef() != training_state_format) {
      throw sedloss::io_error(where + " is not a sednet training state (format '" +
                              std::string(training_state_format) + "')");
    }
    archive.read("epoch", epoch);
    archive.read("step", step);
    archive.read("extra_json", extra_json);
    archive.read("model", weights);
    state.epoch = epoch.toInt();
    state.step = step.toInt();
    state.extra_json = extra_json.toStringRef();
    assign_state_dict(model, generic_dict_to_tensors(weights, where), where);
    torch::serialize::InputArchive optimizer_archive;
    archive.read("optimizer", optimizer_archive);
    optimizer.load(optimizer_archive);
    torch::Tensor rng;
    archive.read("rng_cpu", rng, /*is_buffer=*/true);
    auto generator = at::detail::getDefaultCPUGenerator();
    std::lock_guard<std::mutex> lock(generator.mutex());
    generator.set_state(rng.cpu());  // the archive placed it on the model's device
  } catch (const sedloss::io_error&) {
    throw;
  } catch (const std::exception& e) {
    throw sedloss::io_error(where + " cannot be loaded (" + first_line(e) + ")");
  }
  return state;
}

}  // namespace sednet
