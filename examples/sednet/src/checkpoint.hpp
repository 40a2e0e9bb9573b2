#pragma once
/// \file checkpoint.hpp
/// Checkpoints compatible with the reference PyTorch trainer.
///
/// - Model checkpoints: the reference writes `torch.save({'epoch', 'model', 'optimizer'})` (zip
///   format, names prefixed `module.` by nn.DataParallel). We read the zip with our own bounded
///   reader (zip_archive.hpp: CRC-32 and sizes of every record checked) and the pickle with our
///   strict unpickler (unpickler.hpp), through torch_save_reader.hpp; the optimizer entry is
///   parsed but ignored. We write `{'epoch', 'model'}` with the reference names (the zip format
///   `torch.load` reads).
/// - Training state for resuming (model + optimizer + CPU RNG + epoch/step): LibTorch's own
///   archive format; every record is verified (CRC-32, sizes) before LibTorch reads it.
/// Limits on what a file may declare are listed in docs/limits.md ("Checkpoints").
/// All writes are atomic (sedloss::io::write_file_atomically): a crash leaves either the old file
/// or the complete new one.

#include <torch/torch.h>

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace sednet {

/// The module's state dict in PyTorch order and with PyTorch names: for every module in
/// pre-order, its own parameters, then its own buffers (BatchNorm: weight, bias, running_mean,
/// running_var, num_batches_tracked). Undefined (absent) parameters are skipped.
std::vector<std::pair<std::string, torch::Tensor>> state_dict(const torch::nn::Module& module);

/// Reads the tensors of the dict stored under `key` of a zip-format `torch.save` file (CPU, in the
/// file's order, names as stored). `key` empty: the top-level object is the state dict itself;
/// a top-level dict without `key` whose values are all tensors is accepted as the state dict too.
/// Throws sedloss::io_error naming the file (and the key / record / pickle offset) when the file
/// is missing, not a zip archive, truncated, corrupt (CRC-32, sizes), beyond the limits, or holds
/// anything else.
std::vector<std::pair<std::string, torch::Tensor>> read_torch_save_state_dict(
    const std::string& path, const std::string& key = "model");

/// Copies a state dict into the module, strictly: the names (after stripping one leading
/// "module.") must be exactly the module's, and every shape must match; dtypes are converted.
/// `origin` names the source in error messages. Throws sedloss::io_error listing the missing /
/// unexpected keys or the first mismatching shape.
void assign_state_dict(torch::nn::Module& module,
                       const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                       const std::string& origin);

/// Loads `path` (a reference or our own checkpoint: the 'model' entry; or a plain state-dict
/// file) into the model, strictly (see assign_state_dict).
void load_model_weights(torch::nn::Module& model, const std::string& path);

/// The network a checkpoint holds. sednet writes it as top-level entries beside 'epoch' and
/// 'model' ('arch', 'width_divisor', 'maxdisp', 'dropout', 'loss_type', 'n_bins', 'bin_scale',
/// 'inliers', 'mask'); torch.load and the reference trainer ignore them, and the reference's
/// own files have none.
struct checkpoint_info {
  std::string model;  ///< gwcnet-g | gwcnet-gc | gwcnet-gcs; empty: the file does not say
  int64_t width_divisor = 1;
  int64_t maxdisp = 0;  ///< disparities of the network's cost volume (after --zoom)
  double dropout = 0.2;
  // the loss it was trained with (a record for the user; nothing reads it back)
  std::string loss_type, bin_scale, mask;
  int64_t n_bins = 0;
  double inliers = 0.0;
  bool known() const { return !model.empty(); }
};

/// A model checkpoint as read: its architecture entries and the 'model' tensors (names as
/// stored, 'module.' included).
struct model_checkpoint {
  checkpoint_info info;
  std::vector<std::pair<std::string, torch::Tensor>> tensors;
};

/// Reads a checkpoint written by sednet or the reference (or a plain state-dict file). Throws
/// sedloss::io_error naming the file; for the resume state of `sednet train` (state.pt) the
/// message names the checkpoint files to give instead.
model_checkpoint read_model_checkpoint(const std::string& path);

/// Writes `{'epoch': epoch, 'model': state_dict}` plus the entries of `info` (when known) in the
/// zip format that Python's `torch.load` reads (see save_torch_dict), atomically. The names carry
/// the 'module.' prefix of nn.DataParallel, as the reference's checkpoints do (the reference loads
/// into a DataParallel wrapper, which skips unprefixed keys); `data_parallel_names` false writes
/// the bare names. Tensors are stored as CPU copies.
void save_model_checkpoint(const std::string& path, torch::nn::Module& model, int64_t epoch,
                           const checkpoint_info& info = {}, bool data_parallel_names = true);

/// True when `path` is the resume state save_training_state writes (not a model checkpoint).
bool is_training_state_file(const std::string& path);

/// Writes the module's state dict alone, as `torch.save(model.state_dict())` does (the file the
/// reference's LAF-Net code reads and writes; load_model_weights reads it back), atomically.
void save_state_dict_file(const std::string& path, torch::nn::Module& module);

/// Writes a dict in the zip format of Python's `torch.save` (pickle protocol 2, storages in
/// `data/<n>` records, little-endian), atomically. Values may be int, bool, double, string,
/// tensor (stored as a contiguous CPU copy) or a dict of str → tensor (stored as a
/// collections.OrderedDict, as nn.Module.state_dict()). Throws sedloss::invalid_argument for other
/// values and sedloss::io_error when the file cannot be written.
void save_torch_dict(const std::string& path,
                     const std::vector<std::pair<std::string, c10::IValue>>& entries);

/// Where training stands, stored beside the weights when resuming.
struct TrainingState {
  int64_t epoch = 0;       ///< the caller's convention (e.g. the next epoch to run)
  int64_t step = 0;        ///< global optimisation step
  std::string extra_json;  ///< free-form (e.g. the CLI options), stored verbatim
};

/// Writes model (reference names), optimizer state, the CPU generator state and `state` to `path`
/// (LibTorch archive format), atomically.
void save_training_state(const std::string& path, torch::nn::Module& model,
                         torch::optim::Optimizer& optimizer, const TrainingState& state);

/// Restores what save_training_state wrote: model (strictly), optimizer, CPU generator state;
/// returns epoch, step and extra_json. Every record's CRC-32 and sizes are checked before
/// anything is read. Throws sedloss::io_error naming the file (and the record) on any problem.
TrainingState load_training_state(const std::string& path, torch::nn::Module& model,
                                  torch::optim::Optimizer& optimizer);

}  // namespace sednet
