// Checkpoint limits through the LibTorch entry points: deep pickles, tensor views whose extent
// wraps around, corrupt records (model checkpoints and training states), deflate bombs and huge
// declared sizes each end in a sedloss::io_error naming the file and the record, never in a
// signal, a wrong tensor or a LibTorch error; every file of fuzz/corpus/fuzz_read_checkpoint/
// loads or fails that way; and the CLI refuses a corrupt checkpoint with a clear message.
#include <unistd.h>

#include <filesystem>
#include <sedloss/error.hpp>
#include <sedloss/io/formats.hpp>
#include <string>

#include "checkpoint.hpp"
#include "sednet/checkpoint_files.hpp"
#include "sednet_test_util.hpp"
#include "support/torch_doctest.hpp"
#include "zip_archive.hpp"

using namespace checkpoint_files;
using namespace std::string_literals;

namespace {

struct scratch {
  std::filesystem::path dir;
  explicit scratch(const std::string& name)
      : dir(std::filesystem::temp_directory_path() /
            ("sednet_test_limits_" + name + "_" + std::to_string(::getpid()))) {
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
  }
  ~scratch() { std::filesystem::remove_all(dir); }
  std::string file(const std::string& name, const std::string& bytes = {}) const {
    const std::string path = (dir / name).string();
    if (!bytes.empty()) write_binary(path, bytes);
    return path;
  }
};

std::string read_error(const std::string& path) {
  try {
    (void)sednet::read_torch_save_state_dict(path, "model");
  } catch (const sedloss::io_error& e) {
    return e.what();
  }
  return "no error";
}

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

// Flips one bit in the data of `record` of the zip file at `path`.
void flip_record_byte(const std::string& path, const std::string& record) {
  std::string bytes = read_binary(path);
  const sednet::zip::archive a(bytes_of(bytes), "test");
  const sednet::zip::entry* e = a.find(record);
  REQUIRE(e != nullptr);
  REQUIRE(e->compressed_size > 4);
  bytes[static_cast<std::size_t>(e->data_offset + e->compressed_size / 2)] ^= 0x10;
  write_binary(path, bytes);
}

torch::nn::Sequential small_net() {
  torch::manual_seed(1);
  return torch::nn::Sequential(torch::nn::Linear(4, 3), torch::nn::BatchNorm1d(3));
}

}  // namespace

TEST_CASE("deep pickles end in an io_error, not a stack overflow") {
  scratch tmp("deep");
  std::string rebuild = "\x80\x02" + p_global("torch._tensor", "_rebuild_from_type_v2") + "q\x00"s +
                        p_global("torch", "Tensor") + "q\x01)q\x05"s;
  for (int i = 0; i < 300000; ++i) rebuild += "(h\x00h\x01h\x05}tq\x05"s;
  rebuild += "h\x00h\x05R."s;
  const std::pair<const char*, std::string> cases[] = {
      {"tuples", "\x80\x02)" + std::string(300000, '\x85') + "."},
      {"marks", "\x80\x02" + std::string(200000, '(') + std::string(200000, 't') + "."},
      {"rebuild_from_type_v2", rebuild},
  };
  for (const auto& [name, pickle] : cases) {
    CAPTURE(name);
    const std::string path = tmp.file(std::string(name) + ".ckpt", zip({{"data.pkl", pickle}}));
    const std::string error = read_error(path);
    CHECK(contains(error, "read_torch_save_state_dict: file '" + path + "', record 'data.pkl'"));
    CHECK((contains(error, "nested more than 1000 deep") || contains(error, "1000 MARKs")));
  }
}

TEST_CASE("a storage offset near 2^63 is refused instead of reading before the storage") {
  scratch tmp("offset");
  const std::string four = floats({1, 2, 3, 4});
  const std::string wrapped =
      tmp.file("wrapped.ckpt", one_tensor(p_tensor("0", "Float", 4, INT64_MAX, {2}, {1}), four));
  CHECK(contains(read_error(wrapped), "overflows 64 bits"));
  CHECK(contains(read_error(wrapped), wrapped));
  const std::string strides =
      tmp.file("strides.ckpt", one_tensor(p_tensor("0", "Float", 4, 0, {3, 2},
                                                   {std::int64_t{1} << 62, std::int64_t{1} << 62}),
                                          four));
  CHECK(contains(read_error(strides), "overflows 64 bits"));
  // the largest view that fits still loads
  const std::string last =
      tmp.file("last.ckpt", one_tensor(p_tensor("0", "Float", 4, 3, {1}, {1}), four));
  const auto sd = sednet::read_torch_save_state_dict(last);
  CHECK(torch::equal(sd.at(0).second, torch::tensor({4.0f})));
}

TEST_CASE("a flipped byte in a model checkpoint's tensor record is refused (CRC-32)") {
  scratch tmp("crc");
  torch::nn::Sequential net = small_net();
  const std::string path = tmp.file("model.ckpt");
  sednet::save_model_checkpoint(path, *net, 1);
  flip_record_byte(path, "archive/data/0");
  torch::nn::Sequential other = small_net();
  CHECK_THROWS_WITH_AS(sednet::load_model_weights(*other, path),
                       doctest::Contains("record 'archive/data/0' fails its CRC-32 check"),
                       sedloss::io_error);
  CHECK_THROWS_WITH_AS(sednet::load_model_weights(*other, path), doctest::Contains(path.c_str()),
                       sedloss::io_error);
}

TEST_CASE("a flipped byte in state.pt is refused before LibTorch reads it") {
  torch::set_num_threads(2);
  scratch tmp("state");
  torch::nn::Sequential net = small_net();
  torch::optim::Adam opt(net->parameters());
  const std::string path = tmp.file("state.pt");
  sednet::save_training_state(path, *net, opt, {1, 2, "{}"});
  // every record, one at a time: tensors, pickles, deflated code records
  const sednet::zip::archive a(bytes_of(read_binary(path)), "test");
  const std::string original = read_binary(path);
  std::size_t checked = 0;
  for (const sednet::zip::entry& e : a.entries()) {
    if (e.compressed_size <= 4) continue;
    CAPTURE(e.name);
    write_binary(path, original);
    flip_record_byte(path, e.name);
    torch::nn::Sequential resumed = small_net();
    torch::optim::Adam resumed_opt(resumed->parameters());
    try {
      sednet::load_training_state(path, *resumed, resumed_opt);
      FAIL("a corrupt state loaded");
    } catch (const sedloss::io_error& err) {
      const std::string what = err.what();
      CHECK(contains(what, "load_training_state: file '" + path + "': record '" + e.name + "'"));
      CHECK((contains(what, "CRC-32") || contains(what, "deflate") || contains(what, "inflates")));
    }
    ++checked;
  }
  CHECK(checked >= 4);
  write_binary(path, original);
  torch::nn::Sequential resumed = small_net();
  torch::optim::Adam resumed_opt(resumed->parameters());
  CHECK(sednet::load_training_state(path, *resumed, resumed_opt).step == 2);
}

TEST_CASE("deflate bombs and huge declared sizes are refused before anything is allocated") {
  scratch tmp("bomb");
  const std::uint64_t gib2 = std::uint64_t{1} << 31;
  const std::string bomb = tmp.file(
      "bomb.ckpt",
      zip({{"data.pkl",
            p_checkpoint(
                {{"w", p_tensor("0", "Float", static_cast<std::int64_t>(gib2 / 4), 0, {1}, {1})}})},
           {"data/0", "", 8, gib2, deflate_raw(std::string(1 << 20, '\0'))}}));
  CHECK(contains(read_error(bomb), "records declare 2147"));
  const std::string zeros(8 << 20, '\0');
  const std::string honest = tmp.file(
      "honest_bomb.ckpt",
      zip({{"data.pkl", p_checkpoint({{"w", p_tensor("0", "Float", 2 << 20, 0, {1}, {1})}})},
           {"data/0", zeros, 8}}));
  CHECK(contains(read_error(honest), "records declare 8388"));
  const std::string huge =
      tmp.file("huge.ckpt",
               one_tensor(p_tensor("0", "Float", std::int64_t{1} << 61, 0, {1}, {1}), floats({1})));
  CHECK(
      contains(read_error(huge), "tensor 'w' has a storage of 2305843009213693952 Float elements"));
  const std::string expanded = tmp.file(
      "expanded.ckpt", one_tensor(p_tensor("0", "Float", 1, 0, {1 << 28}, {0}), floats({1})));
  CHECK(contains(read_error(expanded), "the tensors need more than"));
  // a modest deflated checkpoint (what zip tools write) loads
  const std::string deflated =
      tmp.file("deflated.ckpt",
               zip({{"data.pkl", p_checkpoint({{"w", p_tensor("0", "Float", 3, 0, {3}, {1})}}), 8},
                    {"data/0", floats({1, 2, 3}), 8}},
                   "model", false));
  CHECK(torch::equal(sednet::read_torch_save_state_dict(deflated).at(0).second,
                     torch::tensor({1.0f, 2.0f, 3.0f})));
}

TEST_CASE("corpus: every file of fuzz/corpus/fuzz_read_checkpoint loads or ends in an io_error") {
  torch::set_num_threads(2);
  const auto files = corpus_files(SEDNET_CHECKPOINT_CORPUS);
  REQUIRE(files.size() >= expected_errors().size());
  for (const auto& path : files) {
    const std::string name = path.filename().string();
    CAPTURE(name);
    std::string error;
    try {
      const auto sd = sednet::read_torch_save_state_dict(path.string(), "model");
      for (const auto& [key, t] : sd) CHECK(t.is_contiguous());
    } catch (const sedloss::io_error& e) {
      error = e.what();
    }
    const auto expected = expected_errors().find(name);
    if (expected != expected_errors().end()) {
      CHECK(contains(error, expected->second));
      CHECK(contains(error, path.string()));
    } else {
      CHECK_MESSAGE(error.empty(), error);
    }
  }
}

#ifdef SEDNET_CLI
TEST_CASE("CLI: infer and train --resume refuse a corrupt checkpoint with the record's name") {
  using namespace sednet_test;
  temp_dir dir("limits_cli");
  const std::string cli = SEDNET_CLI;
  const std::string common =
      " train --reduced --maxdisp 16 --crop_w 64 --crop_h 32 --batch_size 2 --synthetic_train 8"
      " --epochs 1 --summary_freq 1 --save_steps 2 --no_eval --no_progress --threads 1 --workers 1"
      " --seed 5 --max_steps 2 --logdir " +
      (dir / "run");
  REQUIRE(run_command(cli + common, dir / "train.log") == 0);
  const std::string state = dir / "run/state.pt";
  REQUIRE(fs::exists(state));
  flip_record_byte(state, "archive/data/0");
  CHECK(run_command(cli + common + " --resume", dir / "resume.log") == 1);
  const std::string resume_log = read_text(dir / "resume.log");
  INFO(resume_log);
  CHECK(contains(resume_log, "state.pt"));
  CHECK(contains(resume_log, "record 'archive/data/0' fails its CRC-32 check"));

  const std::string ckpt = dir / "run/final.ckpt";
  REQUIRE(fs::exists(ckpt));
  flip_record_byte(ckpt, "archive/data/0");
  sedloss::io::image<std::uint8_t> image{32, 16, 3, std::vector<std::uint8_t>(32 * 16 * 3, 90)};
  sedloss::io::write_png8(dir / "left.png", image);
  sedloss::io::write_png8(dir / "right.png", image);
  CHECK(run_command(cli + " infer --reduced --maxdisp 16 --threads 1 --loadckpt " + ckpt +
                        " --left " + (dir / "left.png") + " --right " + (dir / "right.png") +
                        " --out " + (dir / "out"),
                    dir / "infer.log") == 1);
  const std::string infer_log = read_text(dir / "infer.log");
  INFO(infer_log);
  CHECK(contains(infer_log, "final.ckpt"));
  CHECK(contains(infer_log, "fails its CRC-32 check"));
}
#endif
