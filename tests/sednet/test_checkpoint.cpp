// Checkpoints: the strict unpickler on hand-assembled pickles, bitwise save/load round trips,
// strict name/shape matching, corrupt and truncated files, training-state resume (model,
// optimizer, RNG), atomic writes, and interoperability with Python's torch.save/torch.load
// (Debian's python3-torch, when present) through checkpoint_interop.py.
#include <caffe2/serialize/inline_container.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sedloss/error.hpp>
#include <string>

#include "checkpoint.hpp"
#include "model.hpp"
#include "sednet_test_util.hpp"
#include "support/torch_doctest.hpp"
#include "unpickler.hpp"

namespace fs = std::filesystem;

namespace {

struct scratch {
  fs::path dir;
  explicit scratch(const std::string& name)
      : dir(fs::temp_directory_path() /
            ("sednet_test_ckpt_" + name + "_" + std::to_string(::getpid()))) {
    fs::remove_all(dir);
    fs::create_directories(dir);
  }
  ~scratch() { fs::remove_all(dir); }
  std::string file(const std::string& name) const { return (dir / name).string(); }
};

// --- a tiny pickle assembler (opcodes from the pickle protocol 2 specification)
std::string u32(uint32_t n) {
  std::string s(4, '\0');
  for (int i = 0; i < 4; ++i)
    s[static_cast<std::size_t>(i)] = static_cast<char>((n >> (8 * i)) & 0xff);
  return s;
}
std::string str(const std::string& s) { return "X" + u32(static_cast<uint32_t>(s.size())) + s; }
std::string small_int(int n) { return std::string("K") + static_cast<char>(n); }
std::string global(const std::string& module, const std::string& name) {
  return "c" + module + "\n" + name + "\n";
}

// {'model': {'w': _rebuild_tensor_v2(storage '0' of `numel` floats, offset, (size,), (stride,))}}
// (storage_module "torch.cuda" and location "cuda:0": as torch < 1.13 saved CUDA tensors)
std::string state_dict_pickle(int numel, int offset, int size, int stride,
                              const std::string& storage_module = "torch",
                              const std::string& location = "cpu") {
  std::string p = "\x80\x02}(" + str("epoch") + small_int(3) + str("model") + "}(" + str("w");
  p += global("torch._utils", "_rebuild_tensor_v2") + "(";
  p += "(" + str("storage") + global(storage_module, "FloatStorage") + str("0") + str(location) +
       small_int(numel) + "tQ";
  p += small_int(offset) + small_int(size) + "\x85" + small_int(stride) + "\x85" + "\x89";
  p += global("collections", "OrderedDict") + ")R" + "tR" + "uu.";
  return p;
}

void write_archive(const std::string& path, const std::map<std::string, std::string>& records) {
  std::string bytes;
  {
    caffe2::serialize::PyTorchStreamWriter writer([&bytes](const void* data, std::size_t n) {
      bytes.append(static_cast<const char*>(data), n);
      return n;
    });
    for (const auto& [name, content] : records)
      writer.writeRecord(name, content.data(), content.size());
    writer.writeEndOfFile();
  }
  std::ofstream(path, std::ios::binary) << bytes;
}

std::string floats(std::initializer_list<float> values) {
  std::string s(values.size() * sizeof(float), '\0');
  std::memcpy(s.data(), values.begin(), s.size());
  return s;
}

int run_python(const std::string& arguments) {
  const std::string script = (fs::path(__FILE__).parent_path() / "checkpoint_interop.py").string();
  return std::system(("/usr/bin/python3 " + script + " " + arguments).c_str());
}

// A small model with non-trivial BN statistics and num_batches_tracked > 0.
sednet::GwcNet trained_looking_model(uint64_t seed) {
  torch::manual_seed(seed);
  sednet::GwcNet model(sednet::reduced_config("gwcnet-gcs", 16));
  model->train();
  {
    torch::NoGradGuard no_grad;
    model->forward(torch::randn({1, 3, 16, 32}), torch::randn({1, 3, 16, 32}));
  }
  return model;
}

void check_equal_states(const torch::nn::Module& a, const torch::nn::Module& b) {
  const auto sa = sednet::state_dict(a), sb = sednet::state_dict(b);
  REQUIRE(sa.size() == sb.size());
  for (std::size_t i = 0; i < sa.size(); ++i) {
    INFO(sa[i].first);
    CHECK(sa[i].first == sb[i].first);
    CHECK(torch::equal(sa[i].second, sb[i].second));
  }
}

}  // namespace

TEST_CASE("unpickler: the torch.save subset") {
  using sednet::pickle::value;
  // {'a': [1, -2, 3.5, True, None, (1, 2)], 'b': 2**40, 'c': -300, 'd': <memo of the list>}
  std::string p = std::string("\x80\x02}q\x00(", 6) + str("a") + "]q\x01(" + small_int(1) + "J" +
                  u32(0xfffffffeu);
  p += std::string("G\x40\x0c\x00\x00\x00\x00\x00\x00", 9) + "\x88N" + small_int(1) + small_int(2) +
       "\x86" + "e";
  p += str("b") + std::string("\x8a\x06\x00\x00\x00\x00\x00\x01", 8);
  p += str("c") + std::string("\x8a\x02\xd4\xfe", 4);
  p += str("d") + "h\x01" + "u.";
  const auto root = sednet::pickle::unpickle(p.data(), p.size(), "test");
  REQUIRE(root->type == value::kind::dict);
  const auto a = root->find("a");
  REQUIRE(a);
  REQUIRE(a->type == value::kind::list);
  REQUIRE(a->items.size() == 6);
  CHECK(a->items[0]->integer == 1);
  CHECK(a->items[1]->integer == -2);
  CHECK(a->items[2]->floating == 3.5);
  CHECK(a->items[3]->boolean);
  CHECK(a->items[4]->type == value::kind::none);
  REQUIRE(a->items[5]->type == value::kind::tuple);
  CHECK(a->items[5]->items[1]->integer == 2);
  CHECK(root->find("b")->integer == (int64_t{1} << 40));
  CHECK(root->find("c")->integer == -300);
  CHECK(root->find("d") == a);  // the memo aliases the same list
  CHECK(root->find("missing") == nullptr);
}

TEST_CASE("unpickler: anything else is rejected with the opcode or global and the offset") {
  auto error_of = [](const std::string& p) {
    try {
      sednet::pickle::unpickle(p.data(), p.size(), "file 'x.ckpt'");
    } catch (const sedloss::io_error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  const std::string evil = error_of("\x80\x02" + global("os", "system") + "(" + str("ls") + "tR.");
  CHECK(evil.find("file 'x.ckpt'") != std::string::npos);
  CHECK(evil.find("unsupported global 'os.system'") != std::string::npos);
  CHECK(evil.find("offset 2") != std::string::npos);
  const std::string newobj = error_of("\x80\x02}\x81.");
  CHECK(newobj.find("opcode 0x81") != std::string::npos);
  CHECK(newobj.find("offset 3") != std::string::npos);
  CHECK(error_of(std::string("\x80\x02X\x05\x00\x00\x00", 7) + "ab").find("truncated") !=
        std::string::npos);
  CHECK(error_of("\x80\x02}").find("truncated") != std::string::npos);  // no STOP
  CHECK(error_of("\x80\x02.").find("STOP") != std::string::npos);
  CHECK(error_of("\x80\x02]" + small_int(1) + small_int(2) + "s.").find("SETITEM on a list") !=
        std::string::npos);
  CHECK(error_of("\x80\x02h\x07.").find("memo entry 7") != std::string::npos);
  CHECK(error_of("\x80\x09}.").find("protocol 9") != std::string::npos);
  // a tensor view reaching past its storage
  CHECK(error_of(state_dict_pickle(4, 2, 3, 1)).find("reaches element 4 of a storage of 4") !=
        std::string::npos);
}

TEST_CASE("read_torch_save_state_dict on a hand-built archive") {
  scratch tmp("archive");
  const std::string path = tmp.file("hand.ckpt");
  SUBCASE("a strided view of a shared storage") {
    write_archive(path, {{"data.pkl", state_dict_pickle(6, 1, 3, 2)},
                         {"data/0", floats({0, 1, 2, 3, 4, 5})}});
    const auto sd = sednet::read_torch_save_state_dict(path);
    REQUIRE(sd.size() == 1);
    CHECK(sd[0].first == "w");
    CHECK(torch::equal(sd[0].second, torch::tensor({1.0f, 3.0f, 5.0f})));
  }
  SUBCASE("tensors saved from a GPU load to the CPU") {
    write_archive(path, {{"data.pkl", state_dict_pickle(2, 0, 2, 1, "torch.cuda", "cuda:0")},
                         {"data/0", floats({7, 8})}});
    const auto sd = sednet::read_torch_save_state_dict(path);
    REQUIRE(sd.size() == 1);
    CHECK(sd[0].second.device().is_cpu());
    CHECK(torch::equal(sd[0].second, torch::tensor({7.0f, 8.0f})));
  }
  SUBCASE("a storage record of the wrong size") {
    write_archive(path,
                  {{"data.pkl", state_dict_pickle(6, 0, 6, 1)}, {"data/0", floats({0, 1, 2})}});
    CHECK_THROWS_WITH_AS(sednet::read_torch_save_state_dict(path),
                         doctest::Contains("has 12 bytes, expected 24"), sedloss::io_error);
  }
  SUBCASE("a missing storage record") {
    write_archive(path, {{"data.pkl", state_dict_pickle(6, 0, 6, 1)}});
    CHECK_THROWS_WITH_AS(sednet::read_torch_save_state_dict(path),
                         doctest::Contains("missing record 'data/0'"), sedloss::io_error);
  }
  SUBCASE("a missing key names the keys that are there") {
    write_archive(path, {{"data.pkl", state_dict_pickle(6, 0, 6, 1)},
                         {"data/0", floats({0, 1, 2, 3, 4, 5})}});
    CHECK_THROWS_WITH_AS(sednet::read_torch_save_state_dict(path, "state"),
                         doctest::Contains("no key 'state' (top-level keys: 'epoch', 'model')"),
                         sedloss::io_error);
  }
  SUBCASE("an evil pickle inside a valid zip") {
    write_archive(path,
                  {{"data.pkl", "\x80\x02" + global("builtins", "eval") + "(" + str("1") + "tR."}});
    CHECK_THROWS_WITH_AS(sednet::read_torch_save_state_dict(path),
                         doctest::Contains("'builtins.eval'"), sedloss::io_error);
  }
}

TEST_CASE("save_model_checkpoint / load_model_weights round trip is bitwise") {
  torch::set_num_threads(2);
  scratch tmp("roundtrip");
  sednet::GwcNet a = trained_looking_model(1);
  sednet::GwcNet b = trained_looking_model(2);
  const std::string path = tmp.file("model.ckpt");
  sednet::save_model_checkpoint(path, *a, 4);
  sednet::load_model_weights(*b, path);
  check_equal_states(*a, *b);
  // the file keeps the PyTorch order, and names each key as nn.DataParallel does
  const auto stored = sednet::read_torch_save_state_dict(path);
  const auto expected = sednet::state_dict(*a);
  REQUIRE(stored.size() == expected.size());
  for (std::size_t i = 0; i < stored.size(); ++i)
    CHECK(stored[i].first == "module." + expected[i].first);
  // ... or with the bare names, on request
  sednet::save_model_checkpoint(path, *a, 4, {}, /*data_parallel_names=*/false);
  const auto bare = sednet::read_torch_save_state_dict(path);
  REQUIRE(bare.size() == expected.size());
  for (std::size_t i = 0; i < bare.size(); ++i) CHECK(bare[i].first == expected[i].first);
  sednet::load_model_weights(*b, path);
  check_equal_states(*a, *b);
  CHECK(sednet::state_dict(*b).back().first == "uncertdec.fc3.bias");
  // overwriting is atomic: no temporary files are left behind
  sednet::save_model_checkpoint(path, *b, 5);
  CHECK(std::distance(fs::directory_iterator(tmp.dir), fs::directory_iterator()) == 1);
}

TEST_CASE("a checkpoint carries its architecture; the reference's files carry none") {
  torch::set_num_threads(2);
  scratch tmp("arch");
  sednet::GwcNet net(sednet::reduced_config("gwcnet-gc", 48));
  sednet::checkpoint_info info;
  info.model = "gwcnet-gc";
  info.width_divisor = 4;
  info.maxdisp = 48;
  info.dropout = 0.25;
  info.loss_type = "smooth_l1";
  info.n_bins = 20;
  info.bin_scale = "line";
  info.inliers = 2.5;
  info.mask = "hard";
  const std::string with = tmp.file("with.ckpt");
  sednet::save_model_checkpoint(with, *net, 3, info);
  const sednet::model_checkpoint read = sednet::read_model_checkpoint(with);
  CHECK(read.info.model == "gwcnet-gc");
  CHECK(read.info.width_divisor == 4);
  CHECK(read.info.maxdisp == 48);
  CHECK(read.info.dropout == 0.25);
  CHECK(read.info.loss_type == "smooth_l1");
  CHECK(read.info.n_bins == 20);
  CHECK(read.info.bin_scale == "line");
  CHECK(read.info.inliers == 2.5);
  CHECK(read.info.mask == "hard");
  CHECK(read.tensors.size() == sednet::state_dict(*net).size());

  // no info: only 'epoch' and 'model', as the reference writes them
  const std::string without = tmp.file("without.ckpt");
  sednet::save_model_checkpoint(without, *net, 3);
  CHECK_FALSE(sednet::read_model_checkpoint(without).info.known());

  // an entry of the wrong type is refused, naming it
  c10::Dict<std::string, at::Tensor> model;
  for (const auto& [name, t] : sednet::state_dict(*net)) model.insert(name, t);
  const std::string bad = tmp.file("bad.ckpt");
  sednet::save_torch_dict(bad, {{"epoch", int64_t{0}},
                                {"model", model},
                                {"arch", std::string("gwcnet-gc")},
                                {"maxdisp", std::string("48")}});
  CHECK_THROWS_WITH_AS(sednet::read_model_checkpoint(bad),
                       doctest::Contains("entry 'maxdisp' is a str, expected an int"),
                       sedloss::io_error);
}

TEST_CASE("the resume state where a checkpoint belongs: the message names the file to use") {
  torch::set_num_threads(2);
  scratch tmp("state_as_ckpt");
  sednet::GwcNet net(sednet::reduced_config("gwcnet-gcs", 16));
  torch::optim::Adam adam(net->parameters());
  const std::string state = tmp.file("state.pt");
  sednet::save_training_state(state, *net, adam, sednet::TrainingState{});
  CHECK(sednet::is_training_state_file(state));
  CHECK_THROWS_WITH_AS(sednet::read_model_checkpoint(state),
                       doctest::Contains("is the resume state of `sednet train`"),
                       sedloss::io_error);
  CHECK_THROWS_WITH_AS(sednet::load_model_weights(*net, state),
                       doctest::Contains("checkpoint_XXXXXX.ckpt"), sedloss::io_error);
  // with a final model beside it, that file is named
  sednet::save_model_checkpoint(tmp.file("final.ckpt"), *net, 0);
  CHECK_FALSE(sednet::is_training_state_file(tmp.file("final.ckpt")));
  const std::string named = "give " + tmp.file("final.ckpt") + " instead";
  CHECK_THROWS_WITH_AS(sednet::read_model_checkpoint(state), doctest::Contains(named.c_str()),
                       sedloss::io_error);
}

TEST_CASE("loading is strict about names and shapes") {
  torch::set_num_threads(2);
  scratch tmp("strict");
  const std::string path = tmp.file("sednet.ckpt");
  sednet::GwcNet sednet_model(sednet::reduced_config("gwcnet-gcs", 16));
  sednet::save_model_checkpoint(path, *sednet_model, 0);
  sednet::GwcNet gc(sednet::reduced_config("gwcnet-gc", 16));
  CHECK_THROWS_WITH_AS(sednet::load_model_weights(*gc, path),
                       doctest::Contains("unexpected keys 'uncertdec.fc1.bias'"),
                       sedloss::io_error);
  CHECK_THROWS_WITH_AS(sednet::load_model_weights(*gc, path), doctest::Contains(path.c_str()),
                       sedloss::io_error);
  sednet::ModelConfig full;
  full.maxdisp = 16;
  sednet::GwcNet wide(full);
  CHECK_THROWS_WITH_AS(
      sednet::load_model_weights(*wide, path),
      doctest::Contains("key 'feature_extraction.firstconv.0.0.weight' has shape [8, 3, 3, 3], "
                        "the model expects [32, 3, 3, 3]"),
      sedloss::io_error);
  sednet::GwcNet g(sednet::reduced_config("gwcnet-g", 16));
  CHECK_THROWS_WITH_AS(sednet::load_model_weights(*g, path), doctest::Contains("lastconv"),
                       sedloss::io_error);
}

TEST_CASE("the nn.DataParallel prefix 'module.': all, some or none of the keys may carry it") {
  torch::set_num_threads(2);
  scratch tmp("prefix");
  sednet::GwcNet source = trained_looking_model(7);
  const auto entries = sednet::state_dict(*source);
  auto save_with = [&](const std::string& path, auto prefix_of) {
    c10::Dict<std::string, at::Tensor> model;
    for (std::size_t i = 0; i < entries.size(); ++i)
      model.insert(prefix_of(i) + entries[i].first, entries[i].second);
    sednet::save_torch_dict(path, {{"epoch", int64_t{0}}, {"model", model}});
  };
  save_with(tmp.file("all.ckpt"), [](std::size_t) { return std::string("module."); });
  save_with(tmp.file("some.ckpt"),
            [](std::size_t i) { return std::string(i % 2 ? "module." : ""); });
  for (const char* name : {"all.ckpt", "some.ckpt"}) {
    INFO(name);
    sednet::GwcNet loaded = trained_looking_model(8);
    sednet::load_model_weights(*loaded, tmp.file(name));
    check_equal_states(*source, *loaded);
  }
  // one key with and without the prefix is ambiguous
  c10::Dict<std::string, at::Tensor> twice;
  for (const auto& [name, t] : entries) twice.insert(name, t);
  twice.insert("module." + entries[0].first, entries[0].second);
  sednet::save_torch_dict(tmp.file("twice.ckpt"), {{"model", twice}});
  sednet::GwcNet loaded = trained_looking_model(8);
  const std::string ambiguous = "'" + entries[0].first + "' appears twice";
  CHECK_THROWS_WITH_AS(sednet::load_model_weights(*loaded, tmp.file("twice.ckpt")),
                       doctest::Contains(ambiguous.c_str()), sedloss::io_error);
  // only one leading prefix is removed
  c10::Dict<std::string, at::Tensor> doubled;
  for (const auto& [name, t] : entries) doubled.insert("module.module." + name, t);
  sednet::save_torch_dict(tmp.file("doubled.ckpt"), {{"model", doubled}});
  CHECK_THROWS_WITH_AS(sednet::load_model_weights(*loaded, tmp.file("doubled.ckpt")),
                       doctest::Contains("unexpected keys 'module."), sedloss::io_error);
}

TEST_CASE("corrupt, truncated and missing files give a clear error naming the file") {
  torch::set_num_threads(2);
  scratch tmp("corrupt");
  const std::string good = tmp.file("good.ckpt");
  sednet::GwcNet model(sednet::reduced_config("gwcnet-gcs", 16));
  sednet::save_model_checkpoint(good, *model, 0);
  std::string bytes;
  {
    std::ifstream in(good, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  const std::string truncated = tmp.file("truncated.ckpt");
  std::ofstream(truncated, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  CHECK_THROWS_WITH_AS(sednet::load_model_weights(*model, truncated),
                       doctest::Contains(truncated.c_str()), sedloss::io_error);
  const std::string garbage = tmp.file("garbage.ckpt");
  std::ofstream(garbage, std::ios::binary) << "this is not a checkpoint";
  CHECK_THROWS_WITH_AS(sednet::load_model_weights(*model, garbage),
                       doctest::Contains("not a zip-format"), sedloss::io_error);
  const std::string missing = tmp.file("missing.ckpt");
  CHECK_THROWS_WITH_AS(sednet::load_model_weights(*model, missing),
                       doctest::Contains(missing.c_str()), sedloss::io_error);
  // a training-state file is not a model checkpoint and vice versa
  torch::optim::Adam adam(model->parameters());
  CHECK_THROWS_WITH_AS(sednet::load_training_state(good, *model, adam),
                       doctest::Contains(good.c_str()), sedloss::io_error);
}

TEST_CASE("training state: model, optimizer, RNG, epoch and step resume exactly") {
  torch::set_num_threads(2);
  scratch tmp("resume");
  auto make = [](uint64_t seed) {
    torch::manual_seed(seed);
    return torch::nn::Sequential(torch::nn::Linear(4, 3), torch::nn::BatchNorm1d(3),
                                 torch::nn::Linear(3, 1));
  };
  auto step = [](torch::nn::Sequential& net, torch::optim::Optimizer& opt) {
    const torch::Tensor x = torch::randn({8, 4});  // draws from the global CPU generator
    opt.zero_grad();
    net->forward(x).pow(2).mean().backward();
    opt.step();
  };
  torch::nn::Sequential net = make(1);
  torch::optim::Adam opt(net->parameters(), torch::optim::AdamOptions(1e-2));
  for (int i = 0; i < 3; ++i) step(net, opt);
  const std::string path = tmp.file("state.pt");
  sednet::save_training_state(path, *net, opt, {2, 3, "{\"lr\": 0.01}"});
  step(net, opt);
  step(net, opt);

  torch::nn::Sequential resumed = make(2);
  torch::optim::Adam resumed_opt(resumed->parameters(), torch::optim::AdamOptions(1e-2));
  torch::manual_seed(999);  // a different generator state that the load must overwrite
  const sednet::TrainingState state = sednet::load_training_state(path, *resumed, resumed_opt);
  CHECK(state.epoch == 2);
  CHECK(state.step == 3);
  CHECK(state.extra_json == "{\"lr\": 0.01}");
  step(resumed, resumed_opt);
  step(resumed, resumed_opt);
  check_equal_states(*net, *resumed);  // same data (RNG) and same Adam moments -> identical weights

  // a training state of another architecture is refused before anything is overwritten
  torch::nn::Sequential other(torch::nn::Linear(4, 2));
  torch::optim::Adam other_opt(other->parameters());
  CHECK_THROWS_WITH_AS(sednet::load_training_state(path, *other, other_opt),
                       doctest::Contains("unexpected keys"), sedloss::io_error);
  CHECK_THROWS_WITH_AS(sednet::load_model_weights(*net, path), doctest::Contains(path.c_str()),
                       sedloss::io_error);
}

TEST_CASE("Python interop: torch.load reads ours, we read the reference trainer's torch.save") {
  if (!sednet_test::python_torch_available()) {
    MESSAGE("skipped: /usr/bin/python3 cannot import torch");
    return;
  }
  torch::set_num_threads(2);
  scratch tmp("python");
  sednet::GwcNet ours = trained_looking_model(3);
  const std::string ours_path = tmp.file("ours.ckpt");
  sednet::save_model_checkpoint(ours_path, *ours, 11);
  const std::string tsv = std::string(SEDNET_REFERENCE_DIR) + "/gwcnet_gcs_state_dict.tsv";
  REQUIRE(run_python("check " + ours_path + " " + tsv + " 11 names") == 0);

  // the full-width networks: every name of the reference lists, 'module.'-prefixed, with the
  // list's shapes, beside the architecture entries
  for (const std::string name : {"gwcnet-gcs", "gwcnet-gc"}) {
    INFO(name);
    sednet::ModelConfig config;
    config.name = name;
    sednet::GwcNet net(config);
    sednet::checkpoint_info info;
    info.model = name;
    info.width_divisor = 1;
    info.maxdisp = 192;
    info.dropout = 0.2;
    info.loss_type = "UC";
    info.n_bins = 11;
    info.bin_scale = "log";
    info.inliers = 3.0;
    info.mask = "soft";
    const std::string full_path = tmp.file(name + ".ckpt");
    sednet::save_model_checkpoint(full_path, *net, 0, info);
    const std::string list = std::string(SEDNET_REFERENCE_DIR) + "/" +
                             (name == "gwcnet-gc" ? "gwcnet_gc" : "gwcnet_gcs") + "_state_dict.tsv";
    REQUIRE(run_python("check " + full_path + " " + list + " 0 shapes") == 0);
    REQUIRE(run_python("arch " + full_path + " arch=" + name +
                       " width_divisor=1 maxdisp=192 dropout=0.2 loss_type=UC n_bins=11"
                       " bin_scale=log inliers=3.0 mask=soft") == 0);
  }

  const std::string reference_path = tmp.file("reference.ckpt");
  REQUIRE(run_python("reference " + ours_path + " " + reference_path) == 0);
  const auto original = sednet::state_dict(*ours);
  std::map<std::string, torch::Tensor> expected;
  for (const auto& [name, t] : original) expected[name] = t.is_floating_point() ? t * 2 + 1 : t + 5;

  // the raw reader keeps the stored names (half of them with 'module.')
  const auto raw = sednet::read_torch_save_state_dict(reference_path);
  REQUIRE(raw.size() == original.size());
  CHECK(raw[0].first == "module." + original[0].first);
  CHECK(raw[1].first == original[1].first);

  sednet::GwcNet loaded(sednet::reduced_config("gwcnet-gcs", 16));
  sednet::load_model_weights(*loaded, reference_path);  // parses and ignores 'optimizer'
  for (const auto& [name, t] : sednet::state_dict(*loaded)) {
    INFO(name);
    CHECK(torch::equal(t, expected.at(name)));
  }

  const std::string legacy_path = tmp.file("legacy.ckpt");
  REQUIRE(run_python("legacy " + ours_path + " " + legacy_path) == 0);
  CHECK_THROWS_WITH_AS(sednet::load_model_weights(*loaded, legacy_path),
                       doctest::Contains("legacy"), sedloss::io_error);
}
