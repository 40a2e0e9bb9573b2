#pragma once
/// \file unpickler.hpp
/// A small, strict reader for the subset of Python pickles that `torch.save` writes (protocol 2,
/// plus the few protocol-4 framing opcodes), without any Python and without LibTorch: tensors come
/// back as descriptions (storage key, dtype, offset, sizes, strides) that the caller materialises
/// from the zip archive's `data/<key>` records. Anything outside the subset is rejected with an
/// error naming the origin (the file), the opcode and its byte offset — a checkpoint is data, it
/// never gets to call arbitrary Python callables.
///
/// Resources are bounded (see docs/limits.md, "Checkpoints"): containers nest at most max_depth
/// deep, at most max_marks MARKs are open at once, and a pickle creates and references at most
/// max_values values. Values live in one arena owned by the returned document, so that even a
/// deep structure is destroyed without recursion.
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

/// Deepest nesting of containers (tuple, list, dict); a state dict needs fewer than 10.
constexpr std::size_t max_depth = 1000;
/// Most MARKs open at the same time; a state dict needs fewer than 5.
constexpr std::size_t max_marks = 1000;
/// Most values a pickle may create or fetch from its memo (and most memo entries).
constexpr std::size_t max_values = std::size_t{1} << 20;
/// Most dimensions of a tensor.
constexpr std::size_t max_dims = 64;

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
/// Non-owning: every value belongs to the document that unpickle() returns.
using value_ptr = const value*;
/// The root value; it owns (shares ownership of) every value of the pickle.
using document = std::shared_ptr<const value>;

/// A Python value of the supported subset. Containers may be shared (the pickle memo aliases
/// them), never cyclic.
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
  std::size_t depth = 0;   ///< containers nested inside this one, itself included
  bool contained = false;  ///< already an element of another value (then it may not change)

  /// Dict lookup by string key; nullptr when absent or when this is not a dict.
  value_ptr find(const std::string& key) const;
  /// Python-like short type name for error messages ("dict", "tensor", ...).
  const char* type_name() const;
};

/// Parses `size` bytes of pickle data. `origin` (normally "file 'path', record 'data.pkl'") starts
/// every error message. Throws sedloss::io_error on truncated data, unsupported opcodes or
/// callables, malformed structures, tensor views outside their storage, and pickles beyond the
/// limits above.
document unpickle(const char* data, std::size_t size, const std::string& origin);

}  // namespace sednet::pickle
