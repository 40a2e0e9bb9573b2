#include "unpickler.hpp"

#include <algorithm>
#include <cstring>
#include <deque>
#include <iomanip>
#include <sedloss/error.hpp>
#include <sstream>
#include <unordered_map>

namespace sednet::pickle {

value_ptr value::find(const std::string& key) const {
  if (type != kind::dict) return nullptr;
  for (const auto& [k, v] : entries) {
    if (k->type == kind::string && k->text == key) return v;
  }
  return nullptr;
}

const char* value::type_name() const {
  switch (type) {
    case kind::none:
      return "None";
    case kind::boolean:
      return "bool";
    case kind::integer:
      return "int";
    case kind::floating:
      return "float";
    case kind::string:
      return "str";
    case kind::tuple:
      return "tuple";
    case kind::list:
      return "list";
    case kind::dict:
      return "dict";
    case kind::global:
      return "global";
    case kind::storage:
      return "storage";
    case kind::tensor:
      return "tensor";
  }
  return "?";
}

namespace {

// Storage type names torch.save uses for the persistent id, without the "Storage" suffix.
bool is_storage_dtype(const std::string& name) {
  static const char* const names[] = {"Float", "Double", "Half", "BFloat16", "Long",
                                      "Int",   "Short",  "Char", "Byte",     "Bool"};
  for (const char* n : names) {
    if (name == n) return true;
  }
  return false;
}

// Every value of one pickle. Children are plain pointers into it, so destroying a deep
// structure is a loop over the deque, not a recursion; a deque keeps addresses stable.
struct arena {
  std::deque<value> values;
};

class reader {
 public:
  reader(const char* data, std::size_t size, const std::string& origin)
      : data_(reinterpret_cast<const unsigned char*>(data)),
        size_(size),
        origin_(origin),
        arena_(std::make_shared<arena>()) {}

  document run() {
    while (true) {
      op_offset_ = pos_;
      const auto op = static_cast<unsigned char>(take_byte());
      switch (op) {
        case 0x80: {  // PROTO
          const unsigned version = take_byte();
          if (version > 4) fail("unsupported pickle protocol " + std::to_string(version));
          break;
        }
        case 0x95:
          take(8);
          break;   // FRAME: a length hint, nothing to do
        case '.':  // STOP
          if (stack_.size() != 1 || !marks_.empty())
            fail("STOP with " + std::to_string(stack_.size()) + " values on the stack");
          return document(arena_, stack_.back());
        case '(':
          if (marks_.size() >= max_marks)
            fail("more than " + std::to_string(max_marks) + " MARKs open at once");
          marks_.push_back(stack_.size());
          break;
        case '}':
          push(make_container(value::kind::dict));
          break;
        case ']':
          push(make_container(value::kind::list));
          break;
        case ')':
          push(make_container(value::kind::tuple));
          break;
        case 't':
          push(make_tuple(pop_to_mark()));
          break;
        case 0x85:
          push(make_tuple(pop_n(1)));
          break;
        case 0x86:
          push(make_tuple(pop_n(2)));
          break;
        case 0x87:
          push(make_tuple(pop_n(3)));
          break;
        case 'X':
          push(make_string(take_u32()));
          break;
        case 0x8c:
          push(make_string(take_byte()));
          break;
        case 'J': {
          const uint32_t u = take_u32();
          int32_t s;
          std::memcpy(&s, &u, 4);
          push(make_integer(s));
          break;
        }
        case 'K':
          push(make_integer(take_byte()));
          break;
        case 'M': {
          const unsigned lo = take_byte(), hi = take_byte();
          push(make_integer(static_cast<int64_t>(lo | (hi << 8))));
          break;
        }
        case 0x8a:
          push(make_integer(take_long(take_byte())));
          break;
        case 'G': {  // BINFLOAT: 8-byte big-endian IEEE double
          const unsigned char* p = take(8);
          uint64_t bits = 0;
          for (int i = 0; i < 8; ++i) bits = (bits << 8) | p[i];
          value* v = make(value::kind::floating);
          std::memcpy(&v->floating, &bits, 8);
          push(v);
          break;
        }
        case 0x88:
          push(make_bool(true));
          break;
        case 0x89:
          push(make_bool(false));
          break;
        case 'N':
          push(make(value::kind::none));
          break;
        case 'c': {
          const std::string module = take_line();
          const std::string name = take_line();
          push(make_global(module, name));
          break;
        }
        case 0x93: {  // STACK_GLOBAL
          value* name = pop();
          value* module = pop();
          if (name->type != value::kind::string || module->type != value::kind::string)
            fail("STACK_GLOBAL needs two strings");
          push(make_global(module->text, name->text));
          break;
        }
        case 'Q':
          push(persistent_load(pop()));
          break;
        case 'R': {
          value* args = pop();
          value* callable = pop();
          push(call(callable, args));
          break;
        }
        case 'b': {
          value* state = pop();
          // torch.save pickles an OrderedDict state_dict with its `_metadata` attribute as state;
          // the metadata (module versions) is not needed to load the weights.
          if (top()->type != value::kind::dict || state->type != value::kind::dict) {
            fail(std::string("BUILD on a ") + top()->type_name() +
                 " (only dict attributes are supported)");
          }
          break;
        }
        case 'a': {
          value* item = pop();
          value* list = list_target();
          adopt(list, item);
          list->items.push_back(item);
          break;
        }
        case 'e': {
          std::vector<value*> items = pop_to_mark();
          value* list = list_target();
          for (value* item : items) {
            adopt(list, item);
            list->items.push_back(item);
          }
          break;
        }
        case 's': {
          value* v = pop();
          value* k = pop();
          value* dict = dict_target();
          adopt(dict, k);
          adopt(dict, v);
          dict->entries.emplace_back(k, v);
          break;
        }
        case 'u': {
          std::vector<value*> items = pop_to_mark();
          if (items.size() % 2 != 0) fail("SETITEMS with an odd number of values");
          value* dict = dict_target();
          for (std::size_t i = 0; i < items.size(); i += 2) {
            adopt(dict, items[i]);
            adopt(dict, items[i + 1]);
            dict->entries.emplace_back(items[i], items[i + 1]);
          }
          break;
        }
        case 'q':
          memo_put(take_byte());
          break;
        case 'r':
          memo_put(take_u32());
          break;
        case 0x94:
          memo_put(static_cast<uint32_t>(memo_.size()));
          break;
        case 'h':
          push(memo_get(take_byte()));
          break;
        case 'j':
          push(memo_get(take_u32()));
          break;
        default: {
          std::ostringstream message;
          message << "unsupported pickle opcode 0x" << std::hex << std::setw(2) << std::setfill('0')
                  << static_cast<unsigned>(op);
          if (op >= 0x20 && op < 0x7f) message << " ('" << static_cast<char>(op) << "')";
          fail(message.str());
        }
      }
    }
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw sedloss::io_error(origin_ + ": " + what + " at byte offset " +
                            std::to_string(op_offset_) + " of the pickle");
  }

  const unsigned char* take(std::size_t n) {
    if (n > size_ - pos_)
      fail("pickle data truncated (needs " + std::to_string(n) + " more bytes)");
    const unsigned char* p = data_ + pos_;
    pos_ += n;
    return p;
  }
  unsigned take_byte() { return *take(1); }
  uint32_t take_u32() {
    const unsigned char* p = take(4);
    return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) |
           (static_cast<uint32_t>(p[2]) << 16) | (static_cast<uint32_t>(p[3]) << 24);
  }
  int64_t take_long(std::size_t n) {  // little-endian two's complement, as LONG1
    if (n > 8) fail("integer of " + std::to_string(n) + " bytes does not fit in 64 bits");
    const unsigned char* p = take(n);
    if (n == 0) return 0;
    uint64_t bits = 0;
    for (std::size_t i = 0; i < n; ++i) bits |= static_cast<uint64_t>(p[i]) << (8 * i);
    if (n < 8 && (p[n - 1] & 0x80)) bits |= ~uint64_t{0} << (8 * n);  // sign-extend
    int64_t result;
    std::memcpy(&result, &bits, 8);
    return result;
  }
  std::string take_line() {
    const void* end = std::memchr(data_ + pos_, '\n', size_ - pos_);
    if (end == nullptr) fail("pickle data truncated (unterminated GLOBAL name)");
    const std::size_t n =
        static_cast<std::size_t>(static_cast<const unsigned char*>(end) - (data_ + pos_));
    std::string line(reinterpret_cast<const char*>(data_ + pos_), n);
    pos_ += n + 1;
    return line;
  }

  // Values made or fetched from the memo count against max_values: that bounds the arena, the
  // stack and all container elements together.
  void count_value() {
    if (++values_ > max_values)
      fail("more than " + std::to_string(max_values) + " values (not a state dict)");
  }
  value* make(value::kind type) {
    count_value();
    value& v = arena_->values.emplace_back();
    v.type = type;
    return &v;
  }
  value* make_container(value::kind type) {
    value* v = make(type);
    v->depth = 1;
    return v;
  }

  // `item` becomes an element of `container`. A contained value never changes again, so a
  // container's depth is final once it is itself contained, and no cycle can form.
  void adopt(value* container, value* item) {
    if (item == container) fail(std::string("a ") + item->type_name() + " that contains itself");
    item->contained = true;
    container->depth = std::max(container->depth, item->depth + 1);
    if (container->depth > max_depth)
      fail("containers nested more than " + std::to_string(max_depth) + " deep");
  }

  void push(value* v) { stack_.push_back(v); }
  value* top() {
    if (stack_.empty() || (!marks_.empty() && marks_.back() == stack_.size()))
      fail("pickle stack underflow");
    return stack_.back();
  }
  value* pop() {
    value* v = top();
    stack_.pop_back();
    return v;
  }
  std::vector<value*> pop_n(std::size_t n) {
    const std::size_t floor = marks_.empty() ? 0 : marks_.back();
    if (stack_.size() < floor + n) fail("pickle stack underflow");
    std::vector<value*> items(stack_.end() - static_cast<std::ptrdiff_t>(n), stack_.end());
    stack_.resize(stack_.size() - n);
    return items;
  }
  std::vector<value*> pop_to_mark() {
    if (marks_.empty()) fail("pickle MARK expected but not found");
    const std::size_t mark = marks_.back();
    marks_.pop_back();
    std::vector<value*> items(stack_.begin() + static_cast<std::ptrdiff_t>(mark), stack_.end());
    stack_.resize(mark);
    return items;
  }
  value* list_target() {
    value* t = top();
    if (t->type != value::kind::list) fail(std::string("APPEND to a ") + t->type_name());
    if (t->contained) fail("APPEND to a list that is already an element of another value");
    return t;
  }
  value* dict_target() {
    value* t = top();
    if (t->type != value::kind::dict) fail(std::string("SETITEM on a ") + t->type_name());
    if (t->contained) fail("SETITEM on a dict that is already an element of another value");
    return t;
  }
  void memo_put(uint32_t index) {
    value* v = top();
    if (memo_.size() >= max_values && memo_.count(index) == 0)
      fail("more than " + std::to_string(max_values) + " memo entries");
    memo_[index] = v;
  }
  value* memo_get(uint32_t index) {
    auto it = memo_.find(index);
    if (it == memo_.end()) fail("memo entry " + std::to_string(index) + " was never stored");
    count_value();
    return it->second;
  }

  value* make_tuple(const std::vector<value*>& items) {
    value* v = make_container(value::kind::tuple);
    v->items.reserve(items.size());
    for (value* item : items) {
      adopt(v, item);
      v->items.push_back(item);
    }
    return v;
  }
  value* make_string(std::size_t n) {
    const unsigned char* p = take(n);
    value* v = make(value::kind::string);
    v->text.assign(reinterpret_cast<const char*>(p), n);
    return v;
  }
  value* make_integer(int64_t i) {
    value* v = make(value::kind::integer);
    v->integer = i;
    return v;
  }
  value* make_bool(bool b) {
    value* v = make(value::kind::boolean);
    v->boolean = b;
    return v;
  }
  value* make_global(const std::string& module, const std::string& name) {
    static const char* const allowed[] = {"collections.OrderedDict",
                                          "torch._utils._rebuild_tensor_v2",
                                          "torch._utils._rebuild_tensor",
                                          "torch._utils._rebuild_parameter",
                                          "torch._tensor._rebuild_from_type_v2",
                                          "torch.Tensor",
                                          "torch.nn.parameter.Parameter"};
    const std::string full = module + "." + name;
    bool ok = (module == "torch" || module == "torch.cuda") && name.size() > 7 &&
              name.compare(name.size() - 7, 7, "Storage") == 0 &&
              is_storage_dtype(name.substr(0, name.size() - 7));
    for (const char* a : allowed) ok = ok || full == a;
    if (!ok) fail("unsupported global '" + full + "' (not part of a torch.save state dict)");
    value* v = make(value::kind::global);
    v->text = full;
    return v;
  }

  // Persistent id of a tensor storage: ('storage', <StorageType>, key, location, numel).
  value* persistent_load(value_ptr pid) {
    const auto& it = pid->items;
    if (pid->type != value::kind::tuple || it.size() != 5 || it[0]->type != value::kind::string ||
        it[0]->text != "storage" || it[1]->type != value::kind::global ||
        it[2]->type != value::kind::string || it[3]->type != value::kind::string ||
        it[4]->type != value::kind::integer || it[4]->integer < 0) {
      fail("persistent id is not ('storage', type, key, location, numel)");
    }
    const std::string& type = it[1]->text;
    const std::size_t dot = type.rfind('.');
    const std::string dtype = type.substr(dot + 1, type.size() - dot - 1 - 7);
    if (!is_storage_dtype(dtype)) fail("persistent id names '" + type + "', not a storage type");
    value* v = make(value::kind::storage);
    v->tensor.storage_key = it[2]->text;
    v->tensor.dtype = dtype;
    v->tensor.location = it[3]->text;
    v->tensor.storage_numel = it[4]->integer;
    return v;
  }

  static bool is_int_tuple(value_ptr v) {
    if (v->type != value::kind::tuple) return false;
    for (const auto& x : v->items) {
      if (x->type != value::kind::integer) return false;
    }
    return true;
  }

  value* rebuild_tensor(const std::vector<value_ptr>& a, const std::string& what) {
    if (a.size() < 4 || a[0]->type != value::kind::storage || a[1]->type != value::kind::integer ||
        !is_int_tuple(a[2]) || !is_int_tuple(a[3]) || a[2]->items.size() != a[3]->items.size()) {
      fail(what + " arguments are not (storage, offset, sizes, strides, ...)");
    }
    const std::size_t dims = a[2]->items.size();
    if (dims > max_dims)
      fail(what + " has " + std::to_string(dims) + " dimensions, more than " +
           std::to_string(max_dims));
    value* v = make(value::kind::tensor);
    v->tensor = a[0]->tensor;
    const int64_t offset = a[1]->integer, numel = v->tensor.storage_numel;
    if (offset < 0) fail(what + " has a negative storage offset");
    v->tensor.offset = offset;
    bool empty = false;
    for (std::size_t d = 0; d < dims; ++d) {
      const int64_t size = a[2]->items[d]->integer, stride = a[3]->items[d]->integer;
      if (size < 0 || stride < 0) fail(what + " has a negative size or stride");
      v->tensor.sizes.push_back(size);
      v->tensor.strides.push_back(stride);
      empty = empty || size == 0;
    }
    if (empty) {
      if (offset > numel)
        fail(what + " starts at element " + std::to_string(offset) + " of a storage of " +
             std::to_string(numel));
    } else {
      // Highest element index the view touches, with every step checked: a wrapped sum would
      // pass the bounds check and address memory before the storage.
      int64_t last = offset;
      for (std::size_t d = 0; d < dims; ++d) {
        int64_t extent = 0;
        if (__builtin_mul_overflow(v->tensor.sizes[d] - 1, v->tensor.strides[d], &extent) ||
            __builtin_add_overflow(last, extent, &last)) {
          fail(what + " has an offset, sizes and strides whose extent overflows 64 bits");
        }
      }
      if (last >= numel)
        fail(what + " reaches element " + std::to_string(last) + " of a storage of " +
             std::to_string(numel));
    }
    if (a.size() >= 5 && a[4]->type == value::kind::boolean)
      v->tensor.requires_grad = a[4]->boolean;
    return v;
  }

  value* call(value_ptr callable, value_ptr args) {
    // _rebuild_from_type_v2(func, type, args, state) is unwrapped in a loop, not recursively.
    for (std::size_t unwrapped = 0;; ++unwrapped) {
      if (callable->type != value::kind::global || args->type != value::kind::tuple) {
        fail(std::string("REDUCE on a ") + callable->type_name() + " with " + args->type_name() +
             " arguments");
      }
      const std::string& f = callable->text;
      const auto& a = args->items;
      if (f == "torch._tensor._rebuild_from_type_v2") {
        // only the plain Tensor/Parameter case, without attributes
        if (a.size() != 4 || a[1]->type != value::kind::global ||
            (a[1]->text != "torch.Tensor" && a[1]->text != "torch.nn.parameter.Parameter") ||
            (a[3]->type == value::kind::dict && !a[3]->entries.empty())) {
          fail(f + " of a tensor subclass or a tensor with attributes");
        }
        if (unwrapped >= max_depth)
          fail(f + " nested more than " + std::to_string(max_depth) + " deep");
        callable = a[0];
        args = a[2];
        continue;
      }
      if (f == "collections.OrderedDict") {
        if (!a.empty()) fail("OrderedDict called with arguments");
        return make_container(value::kind::dict);
      }
      if (f == "torch._utils._rebuild_tensor_v2" || f == "torch._utils._rebuild_tensor") {
        return rebuild_tensor(a, f);
      }
      if (f == "torch._utils._rebuild_parameter") {
        if (a.empty() || a[0]->type != value::kind::tensor) fail(f + " needs a tensor");
        value* v = make(value::kind::tensor);
        v->tensor = a[0]->tensor;
        if (a.size() >= 2 && a[1]->type == value::kind::boolean)
          v->tensor.requires_grad = a[1]->boolean;
        return v;
      }
      fail("'" + f + "' is not callable here");
    }
  }

  const unsigned char* data_;
  std::size_t size_;
  const std::string& origin_;
  std::shared_ptr<arena> arena_;
  std::size_t pos_ = 0, op_offset_ = 0, values_ = 0;
  std::vector<value*> stack_;
  std::vector<std::size_t> marks_;
  std::unordered_map<uint32_t, value*> memo_;
};

}  // namespace

document unpickle(const char* data, std::size_t size, const std::string& origin) {
  return reader(data, size, origin).run();
}

}  // namespace sednet::pickle
