"""Writes the vehicle-log seeds of the fuzz corpora whose shapes real logs showed (each under
2 KiB, the corpus's bound), from the formats' own descriptions:

- corpus/dataflash_log/seed-fmt-length: an FMT declaring MAG shorter than its fields, and an odd
  FMT of another message (field types and names that disagree).
- corpus/dataflash_log/seed-parameter-change: COMPASS_OFS_X changed between readings.
- corpus/dataflash_log/seed-device-change: COMPASS_DEV_ID changed between readings.
- corpus/dataflash_log/seed-timems-health: MAG of firmware before ArduCopter 3.3 (TimeMS), and
  a modern MAG with readings flagged unhealthy.
- corpus/ulog_log/seed-parameter-change: CAL_MAG0_XOFF logged again in the data.
- corpus/ulog_log/seed-device-change: one vehicle_magnetometer instance whose device_id changes.

    python fuzz/make_seeds.py
"""

import math
import pathlib
import struct

HERE = pathlib.Path(__file__).resolve().parent
SIZES = {"B": 1, "h": 2, "I": 4, "f": 4, "Q": 8, "N": 16, "Z": 64, "n": 4}


def df_message(kind, payload):
    return b"\xa3\x95" + bytes([kind]) + payload


def df_fmt(kind, name, types, columns, length=None):
    length = length if length is not None else 3 + sum(SIZES[c] for c in types)
    return df_message(128, struct.pack("<BB4s16s64s", kind, length, name.encode(), types.encode(), columns.encode()))


def df_head():
    return df_fmt(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns") + df_fmt(64, "PARM", "QNf", "TimeUS,Name,Value")


def df_parm(name, value):
    return df_message(64, struct.pack("<Q16sf", 1000, name.encode(), value))


def direction(k, n):
    z = 1 - 2 * (k + 0.5) / n
    r = math.sqrt(1 - z * z)
    phi = 2.399963229728653 * k
    return r * math.cos(phi), r * math.sin(phi), z


MAG = ("QBhhhhhhhhhBI", "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S")


def df_mag(t, i, v, health=1):
    return df_message(65, struct.pack("<QB9hBI", t, i, *(round(x) for x in v), 0, 0, 0, 0, 0, 0, health, 0))


def dataflash_seeds():
    n = 12
    tumble = [[450 * c + o for c, o in zip(direction(k, n), (100, -50, 20))] for k in range(n)]
    out = HERE / "corpus" / "dataflash_log"
    seed = df_head() + df_fmt(65, "MAG", *MAG, length=30) + df_fmt(70, "XKF1", "QBh", "TimeUS,C")
    seed += b"".join(df_mag(100_000 * k, 0, v) for k, v in enumerate(tumble))
    (out / "seed-fmt-length").write_bytes(seed)

    for name, parameter, values in (("parameter-change", "COMPASS_OFS_X", (-20.0, 35.0)),
                                    ("device-change", "COMPASS_DEV_ID", (1111.0, 2222.0))):
        seed = df_head() + df_fmt(65, "MAG", *MAG) + df_parm(parameter, values[0])
        seed += b"".join(df_mag(100_000 * k, 0, v) for k, v in enumerate(tumble[: n // 2]))
        seed += df_parm(parameter, values[1])
        seed += b"".join(df_mag(100_000 * (k + n), 0, v) for k, v in enumerate(tumble[n // 2:]))
        (out / f"seed-{name}").write_bytes(seed)

    seed = df_head() + df_fmt(66, "MAG2", "Ihhhhhhhhh", "TimeMS,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOfsX,MOfsY,MOfsZ")
    seed += df_fmt(65, "MAG", *MAG)
    for k, v in enumerate(tumble):
        seed += df_message(66, struct.pack("<I9h", 100 * k, *(round(x) for x in v), 0, 0, 0, 0, 0, 0))
        seed += df_mag(100_000 * k, 0, v if k % 3 else (0, 0, 0), health=1 if k % 3 else 0)
    (out / "seed-timems-health").write_bytes(seed)


def ulog_message(kind, payload):
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def ulog_parameter(name, value):
    key = f"float {name}".encode()
    return ulog_message("P", bytes([len(key)]) + key + struct.pack("<f", value))


def ulog_head():
    head = b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0)
    head += ulog_message("F", b"vehicle_magnetometer:uint64_t timestamp;uint32_t device_id;float[3] magnetometer_ga")
    return head


def ulog_reading(t, device, v):
    return ulog_message("D", struct.pack("<HQI3f", 0, t, device, *v))


def ulog_seeds():
    n = 12
    tumble = [[0.45 * c + o for c, o in zip(direction(k, n), (0.12, -0.05, 0.08))] for k in range(n)]
    out = HERE / "corpus" / "ulog_log"
    slot = lambda s, i, o: ulog_parameter(f"CAL_MAG{s}_ID", i) + b"".join(
        ulog_parameter(f"CAL_MAG{s}_{a}OFF", v) + ulog_parameter(f"CAL_MAG{s}_{a}SCALE", 1.0) for a, v in zip("XYZ", o))
    subscribe = ulog_message("A", b"\x00\x00\x00vehicle_magnetometer")

    seed = ulog_head() + slot(0, 4242, (0.05, 0, 0)) + subscribe
    seed += b"".join(ulog_reading(100_000 * k, 4242, v) for k, v in enumerate(tumble[: n // 2]))
    seed += ulog_parameter("CAL_MAG0_XOFF", 0.10)
    seed += b"".join(ulog_reading(100_000 * (k + n), 4242, v) for k, v in enumerate(tumble[n // 2:]))
    (out / "seed-parameter-change").write_bytes(seed)

    seed = ulog_head() + slot(0, 1111, (0, 0, 0)) + slot(1, 2222, (0, 0, 0)) + subscribe
    seed += b"".join(ulog_reading(100_000 * k, 1111 if k < n // 2 else 2222, v) for k, v in enumerate(tumble))
    (out / "seed-device-change").write_bytes(seed)


if __name__ == "__main__":
    dataflash_seeds()
    ulog_seeds()
    for p in sorted((HERE / "corpus").glob("*/seed-*-change")) + sorted((HERE / "corpus").glob("*/seed-fmt-*")):
        assert p.stat().st_size <= 2048, p
