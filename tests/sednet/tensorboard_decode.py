#!/usr/bin/python3
"""Decodes a sednet TensorBoard event file with python3-protobuf (side of test_cli.cpp).

usage: tensorboard_decode.py EVENTS SCALARS_CSV
  Checks every TFRecord's masked CRC-32C, parses each record as tensorflow.Event (declared here
  with the published field numbers of tensorflow/core/util/event.proto and
  tensorflow/core/framework/summary.proto), requires the first event to carry file_version
  "brain.Event:2", and every train/<name> scalar to equal the <name> column of SCALARS_CSV at
  that step (to float32 precision). Prints the tags it saw.
"""
import csv
import struct
import sys

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory


def crc32c(data):
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x82F63B78 if crc & 1 else crc >> 1
    return crc ^ 0xFFFFFFFF


def masked(data):
    c = crc32c(data)
    return (((c >> 15) | (c << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def event_class():
    f = descriptor_pb2.FileDescriptorProto(name="event_test.proto", package="tensorflow")
    T = descriptor_pb2.FieldDescriptorProto
    value = f.message_type.add(name="Value")
    value.field.add(name="tag", number=1, type=T.TYPE_STRING, label=T.LABEL_OPTIONAL)
    value.field.add(name="simple_value", number=2, type=T.TYPE_FLOAT, label=T.LABEL_OPTIONAL)
    summary = f.message_type.add(name="Summary")
    summary.field.add(name="value", number=1, type=T.TYPE_MESSAGE, label=T.LABEL_REPEATED,
                      type_name=".tensorflow.Value")
    event = f.message_type.add(name="Event")
    event.field.add(name="wall_time", number=1, type=T.TYPE_DOUBLE, label=T.LABEL_OPTIONAL)
    event.field.add(name="step", number=2, type=T.TYPE_INT64, label=T.LABEL_OPTIONAL)
    event.field.add(name="file_version", number=3, type=T.TYPE_STRING, label=T.LABEL_OPTIONAL)
    event.field.add(name="summary", number=5, type=T.TYPE_MESSAGE, label=T.LABEL_OPTIONAL,
                    type_name=".tensorflow.Summary")
    pool = descriptor_pool.DescriptorPool()
    pool.Add(f)
    descriptor = pool.FindMessageTypeByName("tensorflow.Event")
    if hasattr(message_factory, "GetMessageClass"):
        return message_factory.GetMessageClass(descriptor)
    return message_factory.MessageFactory(pool).GetPrototype(descriptor)


def main(events_path, csv_path):
    Event = event_class()
    data = open(events_path, "rb").read()
    events, pos = [], 0
    while pos < len(data):
        header = data[pos:pos + 8]
        (length,) = struct.unpack("<Q", header)
        (length_crc,) = struct.unpack("<I", data[pos + 8:pos + 12])
        assert length_crc == masked(header), f"length CRC at {pos}"
        payload = data[pos + 12:pos + 12 + length]
        (payload_crc,) = struct.unpack("<I", data[pos + 12 + length:pos + 16 + length])
        assert payload_crc == masked(payload), f"data CRC at {pos}"
        e = Event()
        e.ParseFromString(payload)
        events.append(e)
        pos += 16 + length
    assert pos == len(data), "trailing bytes"
    assert events and events[0].file_version == "brain.Event:2", "no file_version event"
    rows = {int(r["step"]): r for r in csv.DictReader(open(csv_path))}
    tags, checked = set(), 0
    for e in events[1:]:
        assert e.wall_time > 1e9, e.wall_time
        for v in e.summary.value:
            tags.add(v.tag)
            if v.tag.startswith("train/"):
                expected = float(rows[e.step][v.tag[len("train/"):]])
                assert abs(v.simple_value - expected) <= 1e-6 * max(1.0, abs(expected)), (
                    v.tag, e.step, v.simple_value, expected)
                checked += 1
    assert checked >= len(rows), (checked, len(rows))
    print(" ".join(sorted(tags)))


if __name__ == "__main__":
    main(*sys.argv[1:])
