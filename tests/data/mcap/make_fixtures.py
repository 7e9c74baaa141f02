"""Writes the MCAP fixtures of tests/data/mcap and the sample data/sample.mcap with the official
Python writers (mcap 1.6.0, mcap-ros2-support 0.6.0).

    pip install mcap==1.6.0 mcap-ros2-support==0.6.0
    python tests/data/mcap/make_fixtures.py

The sample is the BROAD slow rotation (tests/data/real/broad-03, CC BY 4.0, Laidig et al.,
Data 6(7), 2021) as ROS 2 sensor_msgs/msg/MagneticField on /imu/mag, converted from µT to tesla
(the ROS unit), with its own time stamps.
"""

import csv
import json
import math
import os
import struct

from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as RawWriter
from mcap_ros2.writer import Writer as Ros2Writer

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(HERE)))

MAGFIELD = """std_msgs/Header header
geometry_msgs/Vector3 magnetic_field
float64[9] magnetic_field_covariance
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""

IMU_STUB = """std_msgs/Header header
float64 orientation_w
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""


def sphere(n, centre=(20e-6, -5e-6, 8e-6), radius=48e-6):
    """n readings (tesla) of an ellipsoid on a Fibonacci spiral, 100 Hz."""
    golden = math.pi * (3 - math.sqrt(5))
    out = []
    for i in range(n):
        z = 1 - (2 * i + 1) / n
        r = math.sqrt(1 - z * z)
        v = (r * math.cos(golden * i), r * math.sin(golden * i), z)
        out.append((i * 10_000_000, (centre[0] + 1.1 * radius * v[0], centre[1] + 0.9 * radius * v[1] + 0.05 * radius * v[0], centre[2] + radius * v[2])))
    return out


def magfield(stamp_ns, v, frame="imu_link"):
    return {
        "header": {"stamp": {"sec": stamp_ns // 1_000_000_000, "nanosec": stamp_ns % 1_000_000_000}, "frame_id": frame},
        "magnetic_field": {"x": v[0], "y": v[1], "z": v[2]},
        "magnetic_field_covariance": [0.0] * 9,
    }


def ros2_file(path, topics, compression=CompressionType.ZSTD):
    """topics: {topic: [(log_time_ns, (x, y, z))]}"""
    with open(path, "wb") as f:
        w = Ros2Writer(f, compression=compression)
        schema = w.register_msgdef("sensor_msgs/msg/MagneticField", MAGFIELD)
        rows = sorted((t, topic, v) for topic, data in topics.items() for t, v in data)
        for t, topic, v in rows:
            w.write_message(topic, schema, magfield(t, v), log_time=t, publish_time=t)
        w.finish()


def cdr_big_endian(stamp_ns, v, frame=b"imu_link"):
    """sensor_msgs/MagneticField in CDR big-endian (encapsulation 00 00), written by hand."""
    body = struct.pack(">iI", stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
    body += struct.pack(">I", len(frame) + 1) + frame + b"\0"
    body += b"\0" * (-len(body) % 8)
    body += struct.pack(">3d", *v) + struct.pack(">9d", *([0.0] * 9))
    return b"\x00\x00\x00\x00" + body


def raw_file(path, channels, **writer_options):
    """channels: [(topic, schema_name, schema_encoding, schema_data, message_encoding, [(t, bytes)])]"""
    with open(path, "wb") as f:
        w = RawWriter(f, **writer_options)
        w.start(profile="ros2", library="magcal fixtures")
        ids = []
        for topic, sname, senc, sdata, menc, _ in channels:
            sid = w.register_schema(sname, senc, sdata) if sname else 0
            ids.append(w.register_channel(topic, menc, sid))
        rows = sorted((t, k, data) for k, ch in enumerate(channels) for t, data in ch[5])
        for t, k, data in rows:
            w.add_message(ids[k], log_time=t, data=data, publish_time=t)
        w.finish()


def channel_kinds(data):
    """JSON x, y, z channels whose names say what they carry, or do not."""
    vector = ("Vector3", "jsonschema", b"{}")
    xyz = [(t, json.dumps({"x": v[0], "y": v[1], "z": v[2]}).encode()) for t, v in data]
    # An accelerometer alone: not a magnetometer, whatever its x, y, z.
    raw_file(os.path.join(HERE, "accel_json.mcap"), [("/imu/accel", *vector, "json", xyz)])
    # A magnetometer in an encoding the reader does not decode, beside a JSON accelerometer.
    magschema = ("sensor_msgs/msg/MagneticField", "protobuf", b"")
    raw_file(os.path.join(HERE, "accel_beside_mag.mcap"), [
        ("/imu/mag", *magschema, "protobuf", [(t, b"\x0a\x00") for t, _ in data]),
        ("/imu/accel", *vector, "json", xyz),
    ])
    # x, y, z on a channel whose names say nothing: read as the magnetometer, and said so.
    raw_file(os.path.join(HERE, "unsaid_json.mcap"), [("/sensor/vector", *vector, "json", xyz)])


def main():
    # The sample: a real rotation.
    rows = []
    with open(os.path.join(ROOT, "tests/data/real/broad-03/slow_rotation_C.csv")) as f:
        for r in csv.DictReader(f):
            t = round(float(r["t_s"]) * 1e9)
            rows.append((t, tuple(float(r[k]) * 1e-6 for k in ("mx_uT", "my_uT", "mz_uT"))))
    ros2_file(os.path.join(ROOT, "data/sample.mcap"), {"/imu/mag": rows})

    data = sphere(400)
    ros2_file(os.path.join(HERE, "zstd.mcap"), {"/imu/mag": data})
    ros2_file(os.path.join(HERE, "lz4.mcap"), {"/imu/mag": data}, CompressionType.LZ4)
    ros2_file(os.path.join(HERE, "uncompressed.mcap"), {"/imu/mag": data}, CompressionType.NONE)
    ros2_file(os.path.join(HERE, "two_topics.mcap"), {"/imu/mag": data, "/compass/mag": data})
    magschema = ("sensor_msgs/msg/MagneticField", "ros2msg", MAGFIELD.encode())
    raw_file(os.path.join(HERE, "big_endian.mcap"), [("/imu/mag", *magschema, "cdr", [(t, cdr_big_endian(t, v)) for t, v in data])])
    jschema = ("Mag", "jsonschema", b"{}")
    raw_file(os.path.join(HERE, "json.mcap"), [
        ("/mag_nested", *jschema, "json", [(t, json.dumps({"magnetic_field": {"x": v[0], "y": v[1], "z": v[2]}}).encode()) for t, v in data]),
        ("/status", *jschema, "json", [(t, json.dumps({"ok": True}).encode()) for t, _ in data[:5]]),
    ])
    raw_file(os.path.join(HERE, "json_flat.mcap"), [("/mag", *jschema, "json", [(t, json.dumps({"x": v[0], "y": v[1], "z": v[2]}).encode()) for t, v in data])])
    raw_file(os.path.join(HERE, "no_summary.mcap"), [("/imu/mag", *magschema, "cdr", [(t, cdr_big_endian(t, v)) for t, v in data])],
             index_types=IndexType.NONE, repeat_channels=False, repeat_schemas=False, use_statistics=False, use_summary_offsets=False)
    raw_file(os.path.join(HERE, "imu_only.mcap"), [("/imu/data", "sensor_msgs/msg/Imu", "ros2msg", IMU_STUB.encode(), "cdr", [(0, b"\x00\x01\x00\x00" + bytes(24))])])
    channel_kinds(data)
    xcdr2 = [(t, b"\x00\x07\x00\x00" + cdr_big_endian(t, v)[4:]) for t, v in data[:20]]
    raw_file(os.path.join(HERE, "xcdr2.mcap"), [("/imu/mag", *magschema, "cdr", xcdr2)])

    # A crashed recording: everything up to the data end record, no summary, no footer.
    whole = open(os.path.join(HERE, "zstd.mcap"), "rb").read()
    summary_start = struct.unpack("<Q", whole[-8 - 20: -8 - 12])[0]
    open(os.path.join(HERE, "crashed.mcap"), "wb").write(whole[: summary_start - 13])
    # A truncated file: cut in the middle of its chunk.
    open(os.path.join(HERE, "truncated.mcap"), "wb").write(whole[: len(whole) // 2])
    # A corrupt chunk: bytes in the compressed data overwritten.
    bad = bytearray(whole)
    bad[200:260] = b"\xff" * 60
    open(os.path.join(HERE, "corrupt.mcap"), "wb").write(bytes(bad))


if __name__ == "__main__":
    main()
