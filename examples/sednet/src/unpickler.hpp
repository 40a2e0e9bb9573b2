#pragma once
/// \file unpickler.hpp
/// A small, strict reader for the subset of Python pickles that `torch.save` writes (protocol 2,
/// plus the few protocol-4 framing opcodes), without any Python and without LibTorch: tensors come
/// back as descriptions (storage key, dtype, offset, sizes, strides) that the caller materialises
/// from the zip archive's `data/<key>` records. Anything outside the subset is rejected with an
/// error naming the origin (the file), the opcode and its byte offset — a checkpoint is data, it
/// never gets to call arbitrary Python callables.
///
/// Supported callables (GLOBAL + REDUCE): collections.OrderedDict(),
/// torch._utils._rebuild_tensor_v2 / _rebuild_tensor / _rebuild_parameter,
/// torch._tensor._rebuild_from_type_v2 (plain-tensor case). Storage types (persistent ids):
/// torch[.cuda].{Float,Double,Half,BFloat16,Long,Int,Short,Char,Byte,Bool}Storage.

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace sednet::pickle {

/// A tensor as described by the pickle: a view of storage `storage_key`.
struct tensor_ref {
  std::string storage_key;    ///< record name is "data/<storage_key>" in the zip archive
  std::string dtype;          ///< storage type name without "Storage": "Float", "Long", ...
  std::string location;       ///< "cpu", "cuda:0", ... (informational; we always load to CPU)
  int64_t storage_numel = 0;  ///< elements in the storage
  int64_t offset = 0;         ///< storage offset, in elements
  std::vector<int64_t> sizes, strides;
  bool requires_grad = false;
};

struct value;
using value_ptr = std::shared_ptr<value>;

/// A Python value of the supported subset. Containers are shared (the pickle memo aliases them).
struct value {
  enum class kind {
    none,
    boolean,
    integer,
    floating,
    string,
    tuple,
    list,
    dict,
    global,
    storage,
    tensor
  };
  kind type = kind::none;
  bool boolean = false;
  int64_t integer = 0;
  double floating = 0.0;
  std::string text;                                      ///< string; global: "module.name"
  std::vector<value_ptr> items;                          ///< tuple, list
  std::vector<std::pair<value_ptr, value_ptr>> entries;  ///< dict, insertion order
  tensor_ref tensor;                                     ///< storage (sizes empty) or tensor

  /// Dict lookup by string key; nullptr when absent or when this is not a dict.
  value_ptr find(const std::string& key) const;
  /// Python-like short type name for error messages ("dict", "tensor", ...).
  const char* type_name() const;
};

/// Parses `size` bytes of pickle data. `origin` (normally "file 'path', record 'data.pkl'") starts
/// every error message. Throws sedloss::io_error on truncated data, unsupported opcodes or
/// callables, and malformed structures.
value_ptr unpickle(const char* data, std::size_t size, const std::string& origin);

}  // namespace sednet::pickle
