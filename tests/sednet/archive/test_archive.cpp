// The LibTorch-free checkpoint reader (also built in sanitizer builds): the zip archive's
// structure checks, CRC-32 and sizes, deflate and its bounds, the unpickler's depth, MARK and
// value limits, overflow-safe tensor views, the state-dict record checks, and a replay of every
// file of fuzz/corpus/fuzz_read_checkpoint/.
#include <doctest/doctest.h>

#include <chrono>
#include <sedloss/error.hpp>
#include <string>

#include "sednet/checkpoint_files.hpp"
#include "torch_save_reader.hpp"
#include "unpickler.hpp"
#include "zip_archive.hpp"

using namespace checkpoint_files;
using namespace std::string_literals;
namespace ts = sednet::torch_save;

namespace {

std::string error_of_pickle(const std::string& p) {
  try {
    (void)sednet::pickle::unpickle(p.data(), p.size(), "file 'x.ckpt'");
  } catch (const sedloss::io_error& e) {
    return e.what();
  }
  return "no error";
}

std::string error_of_records(const std::string& bytes, const std::string& key = "model") {
  try {
    (void)ts::read_state_dict_records(bytes_of(bytes), key, "reader: file 'x.ckpt'");
  } catch (const sedloss::io_error& e) {
    return e.what();
  }
  return "no error";
}

std::string error_of_verify(const std::string& bytes) {
  try {
    sednet::zip::archive(bytes_of(bytes), "verify: file 'state.pt'").verify_all();
  } catch (const sedloss::io_error& e) {
    return e.what();
  }
  return "no error";
}

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

const std::string four = floats({1, 2, 3, 4});

}  // namespace

TEST_CASE("archive: a torch.save-layout zip reads, stored and deflated, in or out of a folder") {
  const std::string pickle = p_checkpoint(
      {{"w", p_tensor("0", "Float", 4, 1, {3}, {1})}, {"n", p_tensor("1", "Long", 1, 0, {}, {})}});
  for (const bool deflated : {false, true}) {
    CAPTURE(deflated);
    const std::uint16_t method = deflated ? 8 : 0;
    const std::string bytes = zip({{"data.pkl", pickle, method},
                                   {"data/0", four, method},
                                   {"data/1", le(7, 8), method},
                                   {"byteorder", "little", method}},
                                  deflated ? "model" : "archive", /*descriptor=*/!deflated);
    const ts::state_dict_records r = ts::read_state_dict_records(bytes_of(bytes), "model", "t");
    REQUIRE(r.tensors.size() == 2);
    CHECK(r.tensors[0].name == "w");
    CHECK(r.tensors[0].record == "data/0");
    CHECK(r.tensors[0].numel == 3);
    REQUIRE(r.tensors[0].storage_bytes == 16);
    CHECK(std::memcmp(r.tensors[0].storage, four.data(), 16) == 0);
    CHECK(r.tensors[1].numel == 1);
    CHECK(r.tensors[1].storage_bytes == 8);
    CHECK(r.tensors[1].storage[0] == 7);
    sednet::zip::archive(bytes_of(bytes), "t").verify_all();
  }
}

TEST_CASE("archive: a flipped byte in any record fails its CRC-32, naming the record") {
  std::string bytes = one_tensor(p_tensor("0", "Float", 4, 0, {4}, {1}), four);
  const sednet::zip::archive a(bytes_of(bytes), "t");
  const sednet::zip::entry* e = a.find("archive/data/0");
  REQUIRE(e != nullptr);
  bytes[static_cast<std::size_t>(e->data_offset) + 5] ^= 0x40;
  CHECK(contains(error_of_records(bytes),
                 "reader: file 'x.ckpt': record 'archive/data/0' fails its CRC-32 check"));
  CHECK(contains(error_of_verify(bytes), "record 'archive/data/0' fails its CRC-32 check"));
  // the same in the pickle record
  std::string pickle_flipped = one_tensor(p_tensor("0", "Float", 4, 0, {4}, {1}), four);
  pickle_flipped[static_cast<std::size_t>(a.find("archive/data.pkl")->data_offset) + 3] ^= 1;
  CHECK(contains(error_of_records(pickle_flipped), "record 'archive/data.pkl' fails its CRC-32"));
}

TEST_CASE("archive: local header, data descriptor and central directory must agree") {
  const std::string good = one_tensor(p_tensor("0", "Float", 4, 0, {4}, {1}), four);
  const sednet::zip::archive a(bytes_of(good), "t");
  const sednet::zip::entry& e = *a.find("archive/data/0");
  const std::size_t descriptor = static_cast<std::size_t>(e.data_offset + e.compressed_size);
  SUBCASE("descriptor size") {
    std::string b = good;
    b.replace(descriptor + 12, 4, le(20, 4));
    CHECK(contains(
        error_of_verify(b),
        "record 'archive/data/0': data descriptor size declares 20, the central directory 16"));
  }
  SUBCASE("descriptor CRC") {
    std::string b = good;
    b[descriptor + 4] ^= 1;
    CHECK(contains(error_of_verify(b), "data descriptor declares CRC-32"));
  }
  SUBCASE("local header name") {
    std::string b = good;
    b[static_cast<std::size_t>(e.header_offset) + 30 + 8] = 'X';
    CHECK(contains(error_of_verify(b), "its local header at offset"));
  }
  SUBCASE("local header method") {
    std::string b = good;
    b[static_cast<std::size_t>(e.header_offset) + 8] = 8;
    CHECK(contains(error_of_verify(b), "local header says compression method 8"));
  }
  SUBCASE("a local size without a data descriptor") {
    std::string plain = zip({{"data.pkl", "x"}, {"data/0", four}}, "archive", false);
    const sednet::zip::archive p(bytes_of(plain), "t");
    plain.replace(static_cast<std::size_t>(p.find("archive/data/0")->header_offset) + 22, 4,
                  le(15, 4));
    CHECK(contains(error_of_verify(plain),
                   "local header size declares 15, the central directory 16"));
  }
  SUBCASE("central directory offset beyond the records") {
    std::string b = good;
    const std::size_t eocd = b.size() - 22;
    b.replace(eocd + 16, 4, le(b.size(), 4));
    CHECK(contains(error_of_verify(b), "disagrees with its zip64 record"));
  }
  SUBCASE("truncated files") {
    for (std::size_t n :
         {std::size_t{0}, std::size_t{3}, std::size_t{21}, good.size() / 2, good.size() - 1}) {
      CAPTURE(n);
      CHECK(contains(error_of_verify(good.substr(0, n)), "verify: file 'state.pt'"));
    }
  }
}

TEST_CASE("archive: duplicates, overlaps, encryption and other methods are refused") {
  const std::string good = one_tensor(p_tensor("0", "Float", 4, 0, {4}, {1}), four);
  const sednet::zip::archive a(bytes_of(good), "t");
  // central directory entry of data/0 re-pointed at data.pkl's local header
  const std::size_t cd = good.find("PK\x01\x02");
  const std::size_t second = good.find("PK\x01\x02", cd + 4);
  REQUIRE(second != std::string::npos);
  std::string overlap = good;
  overlap.replace(second + 42, 4, le(0, 4));
  CHECK(contains(error_of_verify(overlap),
                 "record 'archive/data/0': its local header at offset 0 names 'archive/data.pkl'"));
  std::string encrypted = good;
  encrypted[second + 8] |= 1;
  CHECK(contains(error_of_verify(encrypted), "is encrypted"));
  std::string bzip = good;
  bzip[second + 10] = 12;
  CHECK(contains(error_of_verify(bzip), "uses compression method 12"));
  // a record outside the folder of the others, or in none
  const std::string outside =
      zip({{"archive/data.pkl", p_checkpoint({})}, {"other/data/0", four}}, "");
  CHECK(contains(error_of_records(outside),
                 "record 'other/data/0' lies outside the archive's folder 'archive/'"));
  CHECK(contains(error_of_records(zip({{"data.pkl", p_checkpoint({})}}, "")),
                 "record 'data.pkl' is not inside a folder"));
}

TEST_CASE("archive: records may not overlap (one record's data holding another's header)") {
  const std::string inner = local_record("archive/data/1", "abcd");
  const std::string b = zip({{"data.pkl", p_checkpoint({})}, {"data/0", inner}}, "archive", false);
  const sednet::zip::archive a(bytes_of(b), "t");
  const std::size_t cd = b.find("PK\x01\x02");
  const std::size_t z64 = b.find("PK\x06\x06");
  const std::string central =
      b.substr(cd, z64 - cd) + central_entry("archive/data/1", 0x0800, 0, crc("abcd"), 4, 4,
                                             a.find("archive/data/0")->data_offset);
  const std::string overlapping = b.substr(0, cd) + central + end_records(cd, central.size(), 4);
  CHECK(contains(error_of_verify(overlapping),
                 "records 'archive/data/0' and 'archive/data/1' overlap"));
}

TEST_CASE("archive: deflate is bounded by the declared size and by the file size") {
  const std::string pickle = p_checkpoint({{"w", p_tensor("0", "Float", 4, 0, {4}, {1})}});
  SUBCASE("inflating past the declared size") {
    const std::string b = zip({{"data.pkl", pickle}, {"data/0", four, 8, 12}});
    CHECK(contains(error_of_verify(b),
                   "record 'archive/data/0' inflates to more than its declared 12 bytes"));
  }
  SUBCASE("a stream shorter than declared") {
    const std::string b = zip({{"data.pkl", pickle}, {"data/0", four, 8, 20}});
    CHECK(contains(error_of_verify(b), "inflates to 16 bytes, but declares 20"));
  }
  SUBCASE("a cut stream") {
    const std::string d = deflate_raw(std::string(1000, 'a') + four);
    const std::string b =
        zip({{"data.pkl", pickle}, {"data/0", "", 8, 1016, d.substr(0, d.size() / 2)}});
    CHECK(contains(error_of_verify(b), "ends before its stream does"));
  }
  SUBCASE("garbage instead of deflate data") {
    const std::string b =
        zip({{"data.pkl", pickle}, {"data/0", four, 8, 16, std::string("\xff\xff\xff\xff", 4)}});
    CHECK(contains(error_of_verify(b), "corrupt deflate data"));
  }
  SUBCASE("a bomb is refused before anything is inflated") {
    // declares 2 GiB (CRC and sizes consistent), the data is a few bytes
    const std::uint64_t huge = std::uint64_t{1} << 31;
    const std::string b = zip(
        {{"data.pkl",
          p_checkpoint(
              {{"w", p_tensor("0", "Float", static_cast<std::int64_t>(huge / 4), 0, {1}, {1})}})},
         {"data/0", "", 8, huge, deflate_raw(std::string(1 << 16, '\0'))}});
    const auto start = std::chrono::steady_clock::now();
    const std::string error = error_of_records(b);
    CHECK(std::chrono::steady_clock::now() - start < std::chrono::seconds(2));
    CHECK(contains(error, "records declare 2147"));
    CHECK(contains(error, "100 x its size"));
    CHECK(contains(error_of_verify(b), "records declare 2147"));
  }
  SUBCASE("a record over 2 GiB") {
    const std::string b = zip(
        {{"data.pkl", pickle}, {"data/0", "", 8, (std::uint64_t{1} << 31) + 1, deflate_raw("")}});
    CHECK(contains(error_of_verify(b),
                   "declares 2147483649 bytes, more than the 2147483648 a record may have"));
  }
}

TEST_CASE(
    "unpickler: nesting, MARKs and values are bounded; deep input never overflows the stack") {
  using sednet::pickle::max_depth;
  SUBCASE("300000 nested tuples") {
    const std::string p = "\x80\x02)" + std::string(300000, '\x85') + ".";
    CHECK(
        contains(error_of_pickle(p), "containers nested more than 1000 deep at byte offset 1002"));
  }
  SUBCASE("exactly the maximum depth is fine, and so is destroying it") {
    const std::string p = "\x80\x02)" + std::string(max_depth - 1, '\x85') + ".";
    const sednet::pickle::document root = sednet::pickle::unpickle(p.data(), p.size(), "t");
    CHECK(root->depth == max_depth);
  }
  SUBCASE("200000 MARKs") {
    const std::string p = "\x80\x02" + std::string(200000, '(') + std::string(200000, 't') + ".";
    CHECK(contains(error_of_pickle(p), "more than 1000 MARKs open at once at byte offset 1002"));
  }
  SUBCASE("nested lists and dicts") {
    std::string lists = "\x80\x02";
    for (int i = 0; i < 2000; ++i) lists += "]";
    for (int i = 0; i < 1999; ++i) lists += "a";
    CHECK(contains(error_of_pickle(lists + "."), "containers nested more than 1000 deep"));
    std::string dicts = "\x80\x02";
    for (int i = 0; i < 2000; ++i) dicts += "}" + p_str("k");
    dicts += "}" + std::string(2000, 's');  // d[k] = {}, then each dict into the one below
    CHECK(contains(error_of_pickle(dicts + "."), "nested more than 1000 deep"));
  }
  SUBCASE("300000 nested _rebuild_from_type_v2") {
    std::string p = "\x80\x02" + p_global("torch._tensor", "_rebuild_from_type_v2") + "q\x00"s +
                    p_global("torch", "Tensor") + "q\x01)q\x05"s;
    for (int i = 0; i < 300000; ++i) p += "(h\x00h\x01h\x05}tq\x05"s;
    p += "h\x00h\x05R."s;
    CHECK(contains(error_of_pickle(p), "containers nested more than 1000 deep"));
  }
  SUBCASE("memo references count as values") {
    std::string p = "\x80\x02]q\x00("s;
    p.reserve(3 * (sednet::pickle::max_values + 10));
    for (std::size_t i = 0; i <= sednet::pickle::max_values; ++i) p += "h\x00"s;
    CHECK(contains(error_of_pickle(p + "e."), "more than 1048576 values"));
    std::string memo = "\x80\x02]";
    for (std::size_t i = 0; i <= sednet::pickle::max_values; ++i) memo += "\x94";
    CHECK(contains(error_of_pickle(memo + "."), "more than 1048576 memo entries"));
  }
  SUBCASE("a container can neither contain itself nor change once contained") {
    CHECK(contains(error_of_pickle("\x80\x02]q\x00h\x00"
                                   "a."s),
                   "a list that contains itself"));
    // L = []; t = (L,); L.append(t)
    CHECK(contains(error_of_pickle("\x80\x02]q\x00h\x00\x85q\x01"
                                   "a."s),
                   "APPEND to a list that is already an element of another value"));
    CHECK(contains(error_of_pickle("\x80\x02}q\x00h\x00\x85h\x00"s + p_str("k") + p_int(1) + "s."),
                   "SETITEM on a dict that is already an element of another value"));
  }
}

TEST_CASE("views: offsets, sizes and strides are checked without 64-bit wrap-around") {
  const std::int64_t big = std::int64_t{1} << 62;
  CHECK(contains(error_of_records(one_tensor(p_tensor("0", "Float", 4, INT64_MAX, {2}, {1}), four)),
                 "tensor_v2 has an offset, sizes and strides whose extent overflows 64 bits"));
  CHECK(
      contains(error_of_records(one_tensor(p_tensor("0", "Float", 4, 0, {3, 2}, {big, big}), four)),
               "overflows 64 bits"));
  CHECK(contains(error_of_records(one_tensor(p_tensor("0", "Float", 4, 1, {2, 2}, {2, 1}), four)),
                 "reaches element 4 of a storage of 4"));
  CHECK(contains(error_of_records(one_tensor(p_tensor("0", "Float", 4, 5, {0}, {1}), four)),
                 "starts at element 5 of a storage of 4"));
  CHECK(contains(
      error_of_records(one_tensor(p_tensor("0", "Float", 4, 0, std::vector<std::int64_t>(65, 1),
                                           std::vector<std::int64_t>(65, 1)),
                                  four)),
      "65 dimensions, more than 64"));
  // the largest view that fits is accepted
  const auto r = ts::read_state_dict_records(
      bytes_of(one_tensor(p_tensor("0", "Float", 4, 3, {1, 1}, {INT64_MAX, INT64_MAX}), four)),
      "model", "t");
  CHECK(r.tensors.at(0).numel == 1);
}

TEST_CASE("state-dict records: storage sizes and totals are checked before reading") {
  CHECK(contains(error_of_records(
                     one_tensor(p_tensor("0", "Float", std::int64_t{1} << 61, 0, {1}, {1}), four)),
                 "tensor 'w' has a storage of 2305843009213693952 Float elements, more than the "
                 "2147483648 bytes"));
  CHECK(
      contains(error_of_records(one_tensor(p_tensor("0", "Double", INT64_MAX, 0, {1}, {1}), four)),
               "more than the 2147483648 bytes a record may have"));
  CHECK(contains(error_of_records(one_tensor(p_tensor("0", "Float", 6, 0, {6}, {1}), four)),
                 "record 'data/0' of 'w' has 16 bytes, expected 24 (6 Float elements)"));
  CHECK(contains(
      error_of_records(
          zip({{"data.pkl", p_checkpoint({{"w", p_tensor("0", "Float", 4, 0, {4}, {1})}})}})),
      "tensor 'w' refers to missing record 'data/0'"));
  // a stride-0 view repeating one element: 1 GiB from a file of 600 bytes
  CHECK(contains(
      error_of_records(one_tensor(p_tensor("0", "Float", 1, 0, {1 << 28}, {0}), floats({1}))),
      "the tensors need more than"));
  CHECK(contains(error_of_records(one_tensor(
                     p_tensor("0", "Float", 1, 0, {std::int64_t{1} << 40}, {0}), floats({1}))),
                 "elements, more than the 2147483648 bytes a tensor may have"));
  CHECK(
      contains(error_of_records(
                   zip({{"data.pkl", p_checkpoint({{"a", p_tensor("0", "Float", 4, 0, {4}, {1})},
                                                   {"b", p_tensor("0", "Int", 4, 0, {4}, {1})}})},
                        {"data/0", four}})),
               "tensor 'b' declares storage '0' as 4 Int elements, an earlier tensor as 4 Float"));
  CHECK(contains(error_of_records(zip(
                     {{"data.pkl", p_checkpoint({{"m", p_tensor("0", "Bool", 2, 0, {2}, {1})}})},
                      {"data/0", std::string("\x01\x02", 2)}})),
                 "holds the Bool value 2 at byte 1"));
  CHECK(contains(error_of_records(zip({{"data.pkl", p_checkpoint({})}, {"byteorder", "big"}})),
                 "little-endian"));
  CHECK(contains(error_of_records("\x80\x02}q\x00."s), "legacy pre-1.6 format"));
  CHECK(contains(
      error_of_records(zip({{"data.pkl", std::string(65 << 20, 'N')}})),
      "record 'archive/data.pkl' declares 68157440 bytes, more than the 67108864 allowed for it"));
}

TEST_CASE("corpus: every file of fuzz/corpus/fuzz_read_checkpoint ends in a value or an io_error") {
  const auto files = corpus_files(SEDNET_CHECKPOINT_CORPUS);
  REQUIRE(files.size() >= expected_errors().size());
  std::size_t regressions = 0;
  for (const auto& path : files) {
    const std::string name = path.filename().string();
    CAPTURE(name);
    const std::string bytes = read_binary(path.string());
    std::string error;
    try {
      const auto r =
          ts::read_state_dict_records(bytes_of(bytes), "model", "corpus: file '" + name + "'");
      for (const auto& t : r.tensors) CHECK(t.storage_bytes <= sednet::zip::max_record_size);
    } catch (const sedloss::io_error& e) {
      error = e.what();
    }
    const auto expected = expected_errors().find(name);
    if (expected != expected_errors().end()) {
      ++regressions;
      CHECK(contains(error, expected->second));
      CHECK(contains(error, "corpus: file '" + name + "'"));
    } else {
      CHECK_MESSAGE(error.empty(), error);  // the seeds are valid checkpoints
    }
  }
  CHECK(regressions == expected_errors().size());
}
