// libFuzzer target for the trainer's checkpoint reader without LibTorch: the zip archive
// (structure, sizes, CRC-32, deflate), the strict unpickler and the state-dict records
// (examples/sednet/src/torch_save_reader.hpp). Every tensor view is then gathered from an
// exactly-sized copy of its storage, element by element as LibTorch's as_strided + clone reads
// it, so that AddressSanitizer reports any access outside the span the reader validated. Any
// input must end in a value or a sedloss::io_error.
#include <cstdint>
#include <cstring>
#include <memory>
#include <sedloss/error.hpp>
#include <vector>

#include "torch_save_reader.hpp"
#include "zip_archive.hpp"

namespace {

void gather(const sednet::torch_save::tensor_record& r) {
  const std::size_t element = sednet::torch_save::element_size(r.tensor.dtype);
  const std::unique_ptr<unsigned char[]> storage(new unsigned char[r.storage_bytes]);
  if (r.storage_bytes > 0) std::memcpy(storage.get(), r.storage, r.storage_bytes);
  if (r.numel == 0) return;
  std::vector<unsigned char> out(static_cast<std::size_t>(r.numel) * element);
  const auto& sizes = r.tensor.sizes;
  const auto& strides = r.tensor.strides;
  std::vector<std::int64_t> index(sizes.size(), 0);
  std::int64_t at = r.tensor.offset;  // element index of `index` in the storage
  for (std::uint64_t n = 0; n < r.numel; ++n) {
    std::memcpy(out.data() + n * element, storage.get() + static_cast<std::size_t>(at) * element,
                element);
    for (std::size_t d = sizes.size(); d-- > 0;) {
      if (++index[d] < sizes[d]) {
        at += strides[d];
        break;
      }
      at -= (sizes[d] - 1) * strides[d];
      index[d] = 0;
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::vector<unsigned char> bytes(data, data + size);
  try {  // the check every training state gets before LibTorch reads it
    sednet::zip::archive(bytes, "fuzz").verify_all();
  } catch (const sedloss::io_error&) {
  }
  try {
    const auto records = sednet::torch_save::read_state_dict_records(bytes, "model", "fuzz");
    for (const auto& r : records.tensors) gather(r);
  } catch (const sedloss::io_error&) {
  }
  return 0;
}
