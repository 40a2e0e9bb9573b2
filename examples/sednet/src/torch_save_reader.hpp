#pragma once
/// \file torch_save_reader.hpp
/// The LibTorch-free part of reading a state dict from a zip-format `torch.save` file: the archive
/// (zip_archive.hpp), its `data.pkl` record (unpickler.hpp), and for every tensor the bytes of its
/// storage, checked against the view before anything is allocated or inflated. checkpoint.cpp
/// turns the result into torch tensors; the fuzzers and the sanitizer tests use it as it is.
///
/// torch.save places every record under one folder (`<name>/data.pkl`, `<name>/data/0`, ...);
/// as in LibTorch's PyTorchStreamReader, record names here are relative to that folder.

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "unpickler.hpp"
#include "zip_archive.hpp"

namespace sednet::torch_save {

/// Largest `data.pkl` record: 64 MiB.
constexpr std::uint64_t max_pickle_size = std::uint64_t{1} << 26;

/// Bytes per element of a storage type name as the unpickler reports it ("Float" → 4); 0 for
/// names it does not know.
std::size_t element_size(const std::string& dtype);

/// One tensor of a state dict.
struct tensor_record {
  std::string name;           ///< state-dict key, as stored
  pickle::tensor_ref tensor;  ///< the view; offset, sizes and strides lie inside the storage
  std::string record;         ///< "data/<storage key>", relative to the archive's folder
  /// The storage: tensor.storage_numel × element_size(tensor.dtype) bytes, CRC-checked. Not
  /// necessarily aligned to the element size.
  const unsigned char* storage = nullptr;
  std::size_t storage_bytes = 0;
  std::uint64_t numel = 0;  ///< elements of the view (the product of the sizes)
};

/// The tensors of a state dict, in the file's order, and the bytes they point into.
class state_dict_records {
 public:
  std::vector<tensor_record> tensors;
  /// The top-level entries that are a str, int, float or bool (what a sednet checkpoint says
  /// about its network beside 'epoch' and 'model'), in the file's order.
  std::vector<std::pair<std::string, pickle::value>> scalars;

 private:
  friend state_dict_records read_state_dict_records(std::vector<unsigned char> bytes,
                                                    const std::string& key,
                                                    const std::string& where);
  std::unique_ptr<zip::archive> archive_;             // stored storages point into its bytes
  std::vector<std::vector<unsigned char>> inflated_;  // deflated storages, inflated
};

/// Reads the dict stored under `key` of the archive in `bytes` (`key` empty: the top-level
/// object is the state dict; a top-level dict without `key` whose values are all tensors is
/// accepted as the state dict too). `where` (normally "function: file 'path'") starts every
/// error. Checks, before any storage is inflated: every storage record exists, has exactly the
/// size the pickle declares, and every view lies inside it; the tensors together stay within
/// zip::expansion_budget of the file size and each within zip::max_record_size. Throws
/// sedloss::io_error naming the record, the tensor or the pickle offset.
state_dict_records read_state_dict_records(std::vector<unsigned char> bytes, const std::string& key,
                                           const std::string& where);

}  // namespace sednet::torch_save
