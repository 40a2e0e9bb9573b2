#!/usr/bin/env python3
"""Writes the inputs of fuzz/corpus/fuzz_read_checkpoint/: small zip-format torch.save files,
valid ones (seeds) and malformed ones that each probe one limit of the checkpoint reader
(examples/sednet/src/zip_archive.hpp, unpickler.hpp, torch_save_reader.hpp). Only the standard
library is used: the zip layout is the one torch.save writes (records in one folder, data
aligned to 64 bytes, data descriptors, zip64 end records), the pickles are protocol-2 opcodes.

usage: make_checkpoint_regressions.py [OUTPUT_DIR] [--torch]
  OUTPUT_DIR  default: fuzz/corpus/fuzz_read_checkpoint next to this script
  --torch     also write genuine torch.save files (needs Debian's python3-torch)

tests/sednet/test_checkpoint_limits.cpp and tests/sednet/archive/test_archive.cpp replay every
file of the folder and expect the error listed there for each malformed one.
"""
import os
import struct
import sys
import zlib

# ----------------------------------------------------------------------------- pickle opcodes


def p_str(text):
    b = text.encode()
    return b"X" + struct.pack("<I", len(b)) + b


def p_int(n):
    if 0 <= n < 256:
        return b"K" + bytes([n])
    if -(2**31) <= n < 2**31:
        return b"J" + struct.pack("<i", n)
    return b"\x8a\x08" + struct.pack("<q", n)  # LONG1, 8 bytes


def p_global(module, name):
    return b"c" + module.encode() + b"\n" + name.encode() + b"\n"


def p_tuple(values):
    if not values:
        return b")"
    return b"(" + b"".join(p_int(v) for v in values) + b"t"


def p_tensor(key, dtype, numel, offset, sizes, strides):
    """_rebuild_tensor_v2(storage `key` of `numel` `dtype` elements, offset, sizes, strides)."""
    return (p_global("torch._utils", "_rebuild_tensor_v2") + b"((" + p_str("storage") +
            p_global("torch", dtype + "Storage") + p_str(key) + p_str("cpu") + p_int(numel) +
            b"tQ" + p_int(offset) + p_tuple(sizes) + p_tuple(strides) + b"\x89" +
            p_global("collections", "OrderedDict") + b")RtR")


def p_checkpoint(tensors):
    """{'epoch': 1, 'model': OrderedDict(name -> tensor pickle)} as torch.save writes it."""
    items = b"".join(p_str(name) + t for name, t in tensors)
    return (b"\x80\x02}(" + p_str("epoch") + p_int(1) + p_str("model") +
            p_global("collections", "OrderedDict") + b")R" + (b"(" + items + b"u" if items else b"") +
            b"u.")


# ----------------------------------------------------------------------------- zip writer


class Record:
    def __init__(self, name, data, method=0, declared_size=None, compressed=None, crc=None):
        self.name = name
        self.data = data
        self.method = method
        self.size = len(data) if declared_size is None else declared_size
        if compressed is None:
            if method == 8:
                c = zlib.compressobj(9, zlib.DEFLATED, -15)
                compressed = c.compress(data) + c.flush()
            else:
                compressed = data
        self.compressed = compressed
        self.crc = zlib.crc32(data) if crc is None else crc


def zip_archive(records, folder="archive", descriptor=True):
    """Records under `folder`/ with the layout of torch.save (miniz), 'version' added if absent."""
    if not any(r.name == "version" for r in records):
        records = records + [Record("version", b"3\n")]
    out = bytearray()
    central = bytearray()
    flags = 0x0808 if descriptor else 0x0800
    for r in records:
        name = (folder + "/" + r.name).encode()
        offset = len(out)
        # 'FB' padding extra field: the data starts at a multiple of 64
        unpadded = offset + 30 + len(name) + 4
        pad = (-unpadded) % 64
        extra = struct.pack("<HH", 0x4246, pad) + b"Z" * pad
        local_crc, local_c, local_u = (0, 0, 0) if descriptor else (r.crc, len(r.compressed), r.size)
        out += struct.pack("<IHHHHHIIIHH", 0x04034B50, 0, flags, r.method, 0, 0, local_crc,
                           local_c, local_u, len(name), len(extra))
        out += name + extra + r.compressed
        if descriptor:
            out += struct.pack("<IIII", 0x08074B50, r.crc, len(r.compressed), r.size)
        central += struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 0, 0, flags, r.method, 0, 0,
                               r.crc, len(r.compressed), r.size, len(name), 0, 0, 0, 0, 0,
                               offset)
        central += name
    cd_offset = len(out)
    out += central
    z64 = len(out)
    n = len(records)
    out += struct.pack("<IQHHIIQQQQ", 0x06064B50, 44, 0x031E, 0x2D, 0, 0, n, n, len(central),
                       cd_offset)
    out += struct.pack("<IIQI", 0x07064B50, 0, z64, 1)
    out += struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, n, n, len(central), cd_offset, 0)
    return bytes(out)


def floats(values):
    return struct.pack("<%df" % len(values), *values)


# ----------------------------------------------------------------------------- the files


def valid_files():
    w = floats([0.5, -1.0, 2.0, 3.0, 4.0, 5.0])
    pickle = p_checkpoint([
        ("conv.weight", p_tensor("0", "Float", 6, 0, [2, 3], [3, 1])),
        ("conv.bias", p_tensor("0", "Float", 6, 1, [3], [2])),  # a strided view of the same storage
        ("bn.num_batches_tracked", p_tensor("1", "Long", 1, 0, [], [])),
        ("mask", p_tensor("2", "Bool", 2, 0, [2], [1])),
    ])
    records = [Record("data.pkl", pickle), Record("byteorder", b"little"), Record("data/0", w),
               Record("data/1", struct.pack("<q", 7)), Record("data/2", b"\x01\x00"),
               Record("version", b"3\n")]
    yield "valid_state_dict.ckpt", zip_archive(records)
    # the same, deflated and without data descriptors (as zip tools rewrite it)
    deflated = [Record(r.name, r.data, method=8) for r in records]
    yield "valid_deflated.ckpt", zip_archive(deflated, folder="model", descriptor=False)
    # a bare state dict of one empty tensor
    bare = b"\x80\x02}(" + p_str("empty") + p_tensor("0", "Float", 0, 0, [0, 3], [3, 1]) + b"u."
    yield "valid_bare_empty.ckpt", zip_archive([Record("data.pkl", bare), Record("data/0", b"")])


def one_tensor(tensor_pickle, storage):
    return zip_archive([Record("data.pkl", p_checkpoint([("w", tensor_pickle)])),
                        Record("data/0", storage)])


def regression_files():
    # Nesting: 300000 tuples, each holding the previous one.
    deep = b"\x80\x02)" + b"\x85" * 300000 + b"."
    yield "deep_tuples.ckpt", zip_archive([Record("data.pkl", deep, method=8)])
    # 200000 MARKs, closed into 200000 nested tuples.
    marks = b"\x80\x02" + b"(" * 200000 + b"t" * 200000 + b"."
    yield "deep_marks.ckpt", zip_archive([Record("data.pkl", marks, method=8)])
    # 100000 nested _rebuild_from_type_v2(func, Tensor, args, {}), each level's args holding the
    # next level's: memo 0 = the function, 1 = torch.Tensor, 5 = the args built so far.
    levels = 100000
    rebuild = (b"\x80\x02" + p_global("torch._tensor", "_rebuild_from_type_v2") + b"q\x00" +
               p_global("torch", "Tensor") + b"q\x01" + b"(" + p_global("torch._utils", "_rebuild_tensor_v2") +
               b"h\x01" + b"((" + p_str("storage") + p_global("torch", "FloatStorage") + p_str("0") +
               p_str("cpu") + p_int(1) + b"tQ" + p_int(0) + b"))\x89tq\x02" + b"}tq\x05" +
               b"(h\x00h\x01h\x05}tq\x05" * levels + b"h\x00h\x05R.")
    yield "deep_rebuild_from_type.ckpt", zip_archive(
        [Record("data.pkl", rebuild, method=8), Record("data/0", floats([1.0]))])
    # A storage offset near 2**63: offset + (size - 1) * stride wraps around to a negative index.
    yield "wrapped_offset.ckpt", one_tensor(
        p_tensor("0", "Float", 4, 2**63 - 1, [2], [1]), floats([1, 2, 3, 4]))
    # Strides whose product overflows.
    yield "wrapped_stride.ckpt", one_tensor(
        p_tensor("0", "Float", 4, 0, [3, 2], [2**62, 2**62]), floats([1, 2, 3, 4]))
    # One byte of a tensor record flipped, its CRC-32 left as it was.
    good = floats([1.0, 2.0, 3.0, 4.0])
    bad = bytearray(good)
    bad[5] ^= 0xFF
    yield "flipped_crc.ckpt", zip_archive(
        [Record("data.pkl", p_checkpoint([("w", p_tensor("0", "Float", 4, 0, [4], [1]))])),
         Record("data/0", bytes(bad), crc=zlib.crc32(good))])
    # Deflate bombs: 32 MiB of zeros in 32 KiB, and a record that declares 2 GiB (its stream cut
    # short after 64 KiB), both with a pickle asking for exactly that many floats.
    zeros = bytes(32 << 20)
    yield "deflate_bomb.ckpt", zip_archive(
        [Record("data.pkl", p_checkpoint([("w", p_tensor("0", "Float", len(zeros) // 4, 0, [1], [1]))])),
         Record("data/0", zeros, method=8)])
    huge = 2**31
    crc = 0
    chunk = bytes(64 << 20)
    for _ in range(huge // len(chunk)):
        crc = zlib.crc32(chunk, crc)
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    stream = c.compress(chunk) + c.flush(zlib.Z_SYNC_FLUSH)
    yield "deflate_bomb_2g.ckpt", zip_archive(
        [Record("data.pkl", p_checkpoint([("w", p_tensor("0", "Float", huge // 4, 0, [1], [1]))])),
         Record("data/0", b"", method=8, declared_size=huge, compressed=stream, crc=crc)])
    # A storage of 2**61 floats backed by a record of 4 bytes.
    yield "huge_numel.ckpt", one_tensor(p_tensor("0", "Float", 2**61, 0, [1], [1]), floats([1]))
    # A view of 2**28 elements with stride 0 over a one-element storage: 1 GiB from 1 KB.
    yield "expanded_view.ckpt", one_tensor(p_tensor("0", "Float", 1, 0, [2**28], [0]), floats([1]))
    # The central directory and the data descriptor disagree on a size.
    z = bytearray(one_tensor(p_tensor("0", "Float", 4, 0, [4], [1]), floats([1, 2, 3, 4])))
    descriptor = z.find(b"PK\x07\x08", z.find(b"archive/data/0"))
    struct.pack_into("<I", z, descriptor + 12, 20)  # uncompressed size 16 -> 20
    yield "size_mismatch.ckpt", bytes(z)
    # Two central directory entries for the same local record.
    yield "duplicate_record.ckpt", duplicate_record()
    # A storage record declared by the pickle twice, with two different types.
    yield "storage_type_clash.ckpt", zip_archive(
        [Record("data.pkl", p_checkpoint([("a", p_tensor("0", "Float", 4, 0, [4], [1])),
                                          ("b", p_tensor("0", "Long", 4, 0, [4], [1]))])),
         Record("data/0", floats([1, 2, 3, 4]))])
    # A list that contains itself.
    yield "self_reference.ckpt", zip_archive(
        [Record("data.pkl", b"\x80\x02]q\x00h\x00a.")])


def duplicate_record():
    z = bytearray(one_tensor(p_tensor("0", "Float", 4, 0, [4], [1]), floats([1, 2, 3, 4])))
    cd = z.find(b"PK\x01\x02")
    z64 = z.find(b"PK\x06\x06")
    entries = bytes(z[cd:z64])
    last = entries.rfind(b"PK\x01\x02")
    out = bytearray(z[:cd]) + entries + entries[last:]
    n = 4
    size = len(entries) + len(entries) - last
    out += struct.pack("<IQHHIIQQQQ", 0x06064B50, 44, 0x031E, 0x2D, 0, 0, n, n, size, cd)
    out += struct.pack("<IIQI", 0x07064B50, 0, cd + size, 1)
    out += struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, n, n, size, cd, 0)
    return bytes(out)


def torch_files():
    """Genuine torch.save files: a small model's state dict and a reference-trainer checkpoint."""
    import collections
    import io

    import torch
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Conv2d(1, 2, 3), torch.nn.BatchNorm2d(2), torch.nn.ReLU())
    opt = torch.optim.Adam(net.parameters())
    net(torch.randn(1, 1, 5, 5)).sum().backward()
    opt.step()
    for name, obj in [("torch_state_dict.pt", net.state_dict()),
                      ("torch_reference.pt", {"epoch": 3, "model": collections.OrderedDict(
                          ("module." + k, v) for k, v in net.state_dict().items()),
                          "optimizer": opt.state_dict()})]:
        buffer = io.BytesIO()
        torch.save(obj, buffer)
        yield name, buffer.getvalue()


def main():
    args = [a for a in sys.argv[1:] if a != "--torch"]
    here = os.path.dirname(os.path.abspath(__file__))
    out = args[0] if args else os.path.join(here, "corpus", "fuzz_read_checkpoint")
    os.makedirs(out, exist_ok=True)
    files = list(valid_files()) + list(regression_files())
    if "--torch" in sys.argv[1:]:
        files += list(torch_files())
    for name, data in files:
        with open(os.path.join(out, name), "wb") as f:
            f.write(data)
        print("%-32s %8d bytes" % (name, len(data)))


if __name__ == "__main__":
    main()
