"""Writes the DataFlash fixtures of tests/data/dataflash: small ArduPilot logs of both compass
layouts, written here from the format's own description (FMT messages), so that the repo holds
DataFlash logs it may hold (the real ones in ../shared are GPL or LGPL, read from there only).

    pip install numpy pymavlink==2.4.50
    python tests/data/dataflash/make_fixtures.py

- separate.bin: MAG and MAG2 as their own message types (ArduPilot before 4.1), with
  COMPASS_OFS*, DIA*, ODI*, SCALE and motor compensation on compass 0, offsets on compass 1.
- instance.bin: one MAG type with an instance field I (ArduPilot 4.1 and later), the same.

The readings tumble through the whole sphere (a sphere of radius 450 mG moved by the compass's
own soft and hard iron), so each compass calibrates.
"""

import pathlib
import struct

import numpy as np
from pymavlink import DFReader

HERE = pathlib.Path(__file__).resolve().parent

PARAMS = {
    "COMPASS_OFS_X": -120.25, "COMPASS_OFS_Y": 33.5, "COMPASS_OFS_Z": 210.75,
    "COMPASS_DIA_X": 1.03, "COMPASS_DIA_Y": 0.97, "COMPASS_DIA_Z": 1.01,
    "COMPASS_ODI_X": 0.02, "COMPASS_ODI_Y": -0.015, "COMPASS_ODI_Z": 0.01,
    "COMPASS_SCALE": 1.1, "COMPASS_DEV_ID": 97539.0,
    "COMPASS_OFS2_X": 5.0, "COMPASS_OFS2_Y": -7.0, "COMPASS_OFS2_Z": 12.0, "COMPASS_DEV_ID2": 131594.0,
}


def message(kind, payload):
    return b"\xa3\x95" + bytes([kind]) + payload


def fmt(kind, name, types, columns):
    length = 3 + struct.calcsize("<" + "".join(DFReader.FORMAT_TO_STRUCT[c][0] for c in types))
    return message(128, struct.pack("<BB4s16s64s", kind, length, name.encode(), types.encode(), columns.encode()))


def applied(raw, i):
    """ArduPilot's correction A (s (r + o)) of compass i, from PARAMS."""
    s = "" if i == 0 else str(i + 1)
    get = lambda k, d=0.0: PARAMS.get(f"COMPASS_{k}", d)
    dia = [get(f"DIA{s}_{a}") for a in "XYZ"]
    odi = [get(f"ODI{s}_{a}") for a in "XYZ"]
    a = np.eye(3) if not any(dia) else np.array(
        [[dia[0], odi[0], odi[1]], [odi[0], dia[1], odi[2]], [odi[1], odi[2], dia[2]]])
    scale = get(f"SCALE{s}") or 1.0
    return a @ (scale * (raw + np.array([get(f"OFS{s}_{a}") for a in "XYZ"])))


def write(path, separate, samples=600):
    rng = np.random.default_rng(5)
    out = bytearray(fmt(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns"))
    out += fmt(64, "PARM", "QNf", "TimeUS,Name,Value")
    if separate:
        for kind, name in ((65, "MAG"), (66, "MAG2")):
            out += fmt(kind, name, "QhhhhhhhhhBI", "TimeUS,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOfsX,MOfsY,MOfsZ,Health,S")
    else:
        out += fmt(65, "MAG", "QBhhhhhhhhhBI", "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S")
    for k, v in PARAMS.items():
        out += message(64, struct.pack("<Q16sf", 1000, k.encode(), v))
    hard = [np.array([150.0, -60.0, 90.0]), np.array([-20.0, 40.0, -10.0])]
    for n in range(samples):
        t = 2_000_000 + 100_000 * n
        u = rng.normal(size=3)
        field = 450.0 * u / np.linalg.norm(u)
        for i in (0, 1):
            raw = field + hard[i]
            mot = rng.integers(-3, 4, 3) if i == 0 else np.zeros(3, dtype=int)
            c = np.round(applied(raw, i) + mot).astype(int)
            s = "" if i == 0 else "2"
            ofs = [int(PARAMS[f"COMPASS_OFS{s}_{a}"]) for a in "XYZ"]
            fields = [*c, *ofs, *mot, 1, t]
            out += message(65 + i, struct.pack("<Q9hBI", t, *fields)) if separate else \
                message(65, struct.pack("<QB9hBI", t, i, *fields))
    path.write_bytes(bytes(out))


if __name__ == "__main__":
    write(HERE / "separate.bin", separate=True)
    write(HERE / "instance.bin", separate=False)
