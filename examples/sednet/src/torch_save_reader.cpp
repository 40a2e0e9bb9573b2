#include "torch_save_reader.hpp"

#include <cstring>
#include <map>
#include <sedloss/error.hpp>
#include <utility>

namespace sednet::torch_save {

namespace {

using pickle::value;

std::string num(std::uint64_t v) { return std::to_string(v); }

struct storage_info {
  std::string dtype;
  std::int64_t numel = 0;
  std::uint64_t bytes = 0;
  const zip::entry* entry = nullptr;
  const unsigned char* data = nullptr;
};

}  // namespace

std::size_t element_size(const std::string& dtype) {
  static const std::map<std::string, std::size_t> sizes = {
      {"Float", 4}, {"Double", 8}, {"Half", 2}, {"BFloat16", 2}, {"Long", 8},
      {"Int", 4},   {"Short", 2},  {"Char", 1}, {"Byte", 1},     {"Bool", 1}};
  const auto it = sizes.find(dtype);
  return it == sizes.end() ? 0 : it->second;
}

state_dict_records read_state_dict_records(std::vector<unsigned char> bytes, const std::string& key,
                                           const std::string& where) {
  auto fail = [&](const std::string& what) { throw sedloss::io_error(where + what); };
  if (bytes.size() < 4 || std::memcmp(bytes.data(), "PK\x03\x04", 4) != 0) {
    const bool legacy = !bytes.empty() && bytes[0] == 0x80;
    fail(" is not a zip-format torch.save archive" +
         (legacy ? std::string(" (it looks like the legacy pre-1.6 format; re-save it with "
                               "torch.save(obj, path, _use_new_zipfile_serialization=True))")
                 : std::string()));
  }
  const std::uint64_t file_size = bytes.size();
  state_dict_records out;
  out.archive_ = std::make_unique<zip::archive>(std::move(bytes), where);
  const zip::archive& zip = *out.archive_;

  // Every record lies in the folder of the first one; names below are relative to it.
  std::map<std::string, const zip::entry*> records;
  std::string folder;
  for (const zip::entry& e : zip.entries()) {
    if (folder.empty()) {
      const auto slash = e.name.find('/');
      if (slash == std::string::npos || slash == 0)
        fail(": record '" + e.name + "' is not inside a folder, as torch.save writes them");
      folder = e.name.substr(0, slash + 1);
    }
    if (e.name.compare(0, folder.size(), folder) != 0)
      fail(": record '" + e.name + "' lies outside the archive's folder '" + folder + "'");
    records.emplace(e.name.substr(folder.size()), &e);
  }
  auto find = [&](const std::string& name) -> const zip::entry* {
    const auto it = records.find(name);
    return it == records.end() ? nullptr : it->second;
  };

  const zip::entry* pickle_entry = find("data.pkl");
  if (pickle_entry == nullptr) fail(" has no 'data.pkl' record");
  if (const zip::entry* order = find("byteorder")) {
    const zip::record_bytes b = zip.read(*order, 16);
    if (std::string(reinterpret_cast<const char*>(b.data), b.size) != "little")
      fail(" was not written in little-endian byte order (record 'byteorder'; not supported)");
  }
  const zip::record_bytes pickle_bytes = zip.read(*pickle_entry, max_pickle_size);
  const pickle::document root = pickle::unpickle(reinterpret_cast<const char*>(pickle_bytes.data),
                                                 pickle_bytes.size, where + ", record 'data.pkl'");

  if (root->type != value::kind::dict)
    fail(" holds a " + std::string(root->type_name()) + ", expected a dict");
  pickle::value_ptr dict = key.empty() ? root.get() : root->find(key);
  if (dict == nullptr) {
    bool all_tensors = !root->entries.empty();
    for (const auto& entry : root->entries)
      all_tensors = all_tensors && entry.second->type == value::kind::tensor;
    if (!all_tensors) {
      std::string keys;
      for (const auto& entry : root->entries) {
        if (entry.first->type == value::kind::string)
          keys += (keys.empty() ? "'" : ", '") + entry.first->text + "'";
      }
      fail(" has no key '" + key + "' (top-level keys: " + keys + ")");
    }
    dict = root.get();  // a bare state dict
  }
  if (dict->type != value::kind::dict)
    fail(": '" + key + "' is a " + dict->type_name() + ", expected a dict of tensors");
  for (const auto& [k, v] : root->entries) {
    const bool scalar = v->type == value::kind::boolean || v->type == value::kind::integer ||
                        v->type == value::kind::floating || v->type == value::kind::string;
    if (k->type == value::kind::string && scalar) out.scalars.emplace_back(k->text, *v);
  }

  // First every declaration is checked, then storages are read: nothing is inflated for a file
  // whose pickle asks for more than the file can hold.
  std::map<std::string, storage_info> storages;
  const std::uint64_t budget = zip::expansion_budget(file_size);
  std::uint64_t total = 0;
  out.tensors.reserve(dict->entries.size());
  for (const auto& [k, v] : dict->entries) {
    if (k->type != value::kind::string)
      fail(": state dict key is a " + std::string(k->type_name()));
    if (v->type != value::kind::tensor)
      fail(": state dict entry '" + k->text + "' is a " + v->type_name() + ", not a tensor");
    const pickle::tensor_ref& ref = v->tensor;
    const std::string tensor = ": tensor '" + k->text + "'";
    const std::uint64_t element = element_size(ref.dtype);
    if (element == 0) fail(tensor + " has the unknown storage type '" + ref.dtype + "'");
    std::uint64_t storage_bytes = 0;
    if (__builtin_mul_overflow(static_cast<std::uint64_t>(ref.storage_numel), element,
                               &storage_bytes) ||
        storage_bytes > zip::max_record_size) {
      fail(tensor + " has a storage of " + num(static_cast<std::uint64_t>(ref.storage_numel)) +
           " " + ref.dtype + " elements, more than the " + num(zip::max_record_size) +
           " bytes a record may have");
    }
    const std::string record = "data/" + ref.storage_key;
    auto [it, inserted] = storages.try_emplace(ref.storage_key);
    storage_info& s = it->second;
    if (inserted) {
      s.dtype = ref.dtype;
      s.numel = ref.storage_numel;
      s.bytes = storage_bytes;
      s.entry = find(record);
      if (s.entry == nullptr) fail(tensor + " refers to missing record '" + record + "'");
      if (s.entry->size != storage_bytes) {
        fail(": record '" + record + "' of '" + k->text + "' has " + num(s.entry->size) +
             " bytes, expected " + num(storage_bytes) + " (" + num(ref.storage_numel) + " " +
             ref.dtype + " elements)");
      }
    } else if (s.dtype != ref.dtype || s.numel != ref.storage_numel) {
      fail(tensor + " declares storage '" + ref.storage_key + "' as " + num(ref.storage_numel) +
           " " + ref.dtype + " elements, an earlier tensor as " + num(s.numel) + " " + s.dtype);
    }
    std::uint64_t numel = 1;
    for (const std::int64_t size : ref.sizes) {
      if (__builtin_mul_overflow(numel, static_cast<std::uint64_t>(size), &numel)) {
        numel = UINT64_MAX;
        break;
      }
    }
    std::uint64_t tensor_bytes = 0;
    if (__builtin_mul_overflow(numel, element, &tensor_bytes) ||
        tensor_bytes > zip::max_record_size) {
      fail(tensor + " has " + (numel == UINT64_MAX ? std::string("too many") : num(numel)) +
           " elements, more than the " + num(zip::max_record_size) + " bytes a tensor may have");
    }
    total += tensor_bytes;  // <= 2^31 per tensor, < 2^20 tensors: no overflow
    if (total > budget) {
      fail(": the tensors need more than the " + num(budget) + " bytes allowed for a file of " +
           num(file_size) + " bytes (" + num(zip::expansion_ratio) + " x its size + " +
           num(zip::expansion_slack) + "; views that repeat a small storage?)");
    }
    tensor_record r;
    r.name = k->text;
    r.tensor = ref;
    r.record = record;
    r.numel = numel;
    out.tensors.push_back(std::move(r));
  }

  for (auto& [storage_key, s] : storages) {
    zip::record_bytes b = zip.read(*s.entry, s.bytes);
    if (!b.owned.empty()) {
      out.inflated_.push_back(std::move(b.owned));
      b.data = out.inflated_.back().data();
    }
    if (s.dtype == "Bool") {
      for (std::size_t i = 0; i < b.size; ++i) {
        if (b.data[i] > 1)
          fail(": record 'data/" + storage_key + "' holds the Bool value " + num(b.data[i]) +
               " at byte " + num(i) + " (only 0 and 1 are valid)");
      }
    }
    s.data = b.data;
  }
  for (tensor_record& r : out.tensors) {
    const storage_info& s = storages.at(r.tensor.storage_key);
    r.storage = s.data;
    r.storage_bytes = static_cast<std::size_t>(s.bytes);
  }
  return out;
}

}  // namespace sednet::torch_save
